import { describe, expect, it } from "vitest";
import { openSseStream, reconnectDelay, SseParser, type SseMessage, type StreamState } from "./sse";

describe("SseParser", () => {
  it("parses the server's fix and event messages and skips comments", () => {
    const p = new SseParser();
    const text = ': connected\n\nevent: fix\ndata: {"drifter_id":1}\n\n: heartbeat\n\nevent: event\ndata: {"kind":"stale"}\n\n';
    expect(p.push(text)).toEqual([
      { event: "fix", data: '{"drifter_id":1}', id: "" },
      { event: "event", data: '{"kind":"stale"}', id: "" },
    ]);
  });

  it("gives the same messages however the text is split, CR LF pairs included", () => {
    const text = "event: fix\r\ndata: a\r\ndata:  b\r\n\r\nid: 7\rdata:c\r\rdata\n\n";
    const whole = new SseParser().push(text);
    expect(whole).toEqual([
      { event: "fix", data: "a\n b", id: "" },
      { event: "message", data: "c", id: "7" },
      { event: "message", data: "", id: "7" },
    ]);
    for (let cut = 0; cut <= text.length; cut++) {
      const p = new SseParser();
      expect([...p.push(text.slice(0, cut)), ...p.push(text.slice(cut))]).toEqual(whole);
    }
    const p = new SseParser();
    expect([...text].flatMap((c) => p.push(c))).toEqual(whole);
  });

  it("keeps a message unfinished until its blank line, drops it on reset", () => {
    const p = new SseParser();
    expect(p.push("event: fix\ndata: 1\n")).toEqual([]);
    p.reset();
    expect(p.push("data: 2\n\n")).toEqual([{ event: "message", data: "2", id: "" }]);
  });

  it("ignores unknown fields and messages without data; reads retry", () => {
    const p = new SseParser();
    expect(p.push("event: fix\n\nfoo: bar\nretry: 1200\nretry: x\n\n")).toEqual([]);
    expect(p.retryMs).toBe(1200);
  });
});

describe("reconnectDelay", () => {
  it("doubles from the base up to the cap, jitter taking off at most its share", () => {
    const none = () => 0;
    expect([0, 1, 2, 3, 10, 1000].map((n) => reconnectDelay(n, 500, 15_000, 0.25, none))).toEqual([500, 1000, 2000, 4000, 15_000, 15_000]);
    expect(reconnectDelay(2, 500, 15_000, 0.25, () => 0.5)).toBe(1750);
    expect(reconnectDelay(2, 500, 15_000, 0.25, () => 0.9999)).toBeGreaterThanOrEqual(1500);
    expect(reconnectDelay(-3, 500, 15_000, 0, none)).toBe(500);
    expect(reconnectDelay(Number.NaN, 500, 15_000, 0, none)).toBe(500);
  });
});

function sseResponse(chunks: string[], status = 200): Response {
  const body = new ReadableStream<Uint8Array>({
    start(controller) {
      for (const c of chunks) controller.enqueue(new TextEncoder().encode(c));
      controller.close();
    },
  });
  return new Response(body, { status, headers: { "Content-Type": "text/event-stream" } });
}

describe("openSseStream", () => {
  it("sends the token, delivers messages and reconnects after a drop", async () => {
    const seen: SseMessage[] = [];
    const states: StreamState[] = [];
    const auth: (string | null)[] = [];
    const replies = [
      () => sseResponse(["event: fix\nda", "ta: 1\n\nevent: fix\ndata: half"]),
      () => Promise.reject(new TypeError("network down")),
      () => sseResponse([], 503),
      () => sseResponse(["event: event\ndata: 2\n\n"]),
    ];
    const waits: number[] = [];
    let stream: ReturnType<typeof openSseStream> | null = null;
    stream = openSseStream({
      url: "/api/v1/stream",
      token: () => "dn_x",
      onMessage: (m) => {
        seen.push(m);
        if (seen.length === 2) stream?.close();
      },
      onState: (s) => states.push(s),
      fetch: (async (_url: RequestInfo | URL, init?: RequestInit) => {
        auth.push(new Headers(init?.headers).get("Authorization"));
        const next = replies.shift();
        if (!next) return new Promise<Response>(() => undefined);
        return next();
      }) as typeof fetch,
      sleep: async (ms) => {
        waits.push(ms);
      },
      delay: (attempt) => 100 * (attempt + 1),
    });
    await stream.done;
    expect(seen.map((m) => [m.event, m.data])).toEqual([["fix", "1"], ["event", "2"]]);
    expect(auth).toEqual(["Bearer dn_x", "Bearer dn_x", "Bearer dn_x", "Bearer dn_x"]);
    // after data arrived the backoff starts again from the first step
    expect(waits).toEqual([100, 200, 300]);
    expect(states[0]).toBe("connecting");
    expect(states).toContain("live");
    expect(states.at(-1)).toBe("closed");
  });

  it("stops on 401: a refused token is not retried", async () => {
    const states: string[] = [];
    let calls = 0;
    const stream = openSseStream({
      url: "/s",
      token: () => null,
      onMessage: () => undefined,
      onState: (s, d) => states.push(d ? `${s}: ${d}` : s),
      fetch: (async () => {
        calls += 1;
        return new Response("{}", { status: 401 });
      }) as typeof fetch,
      sleep: async () => undefined,
    });
    await stream.done;
    expect(calls).toBe(1);
    expect(states).toEqual(["connecting", "refused: the server answered 401", "closed"]);
  });
});
