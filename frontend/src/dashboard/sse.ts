/** Server-sent events over `fetch`, so the request can carry the bearer token (EventSource
 * cannot set headers). `SseParser` is the text/event-stream grammar of the HTML standard, fed
 * chunk by chunk; `openSseStream` connects, parses and reconnects with backoff. */

export interface SseMessage {
  /** the `event:` field, "message" when absent */
  event: string;
  /** `data:` lines joined with "\n" */
  data: string;
  /** the last `id:` seen (it carries over to later messages, as in EventSource) */
  id: string;
}

/** Incremental parser: `push` chunks of text as they arrive (split anywhere, even inside a
 * CR LF pair), get back every message completed by them. Comments (`: …`) and messages with
 * no data are dropped, as EventSource does. */
export class SseParser {
  private buffer = "";
  private pendingCr = false;
  private event = "";
  private data: string[] = [];
  private hasData = false;
  private lastId = "";
  /** the reconnection time the server asked for with `retry:`, ms */
  retryMs: number | null = null;

  push(chunk: string): SseMessage[] {
    const out: SseMessage[] = [];
    let text = chunk;
    if (this.pendingCr) {
      this.pendingCr = false;
      if (text.startsWith("\n")) text = text.slice(1); // the LF of a CR LF split across chunks
    }
    this.buffer += text;
    let start = 0;
    for (let i = 0; i < this.buffer.length; i++) {
      const c = this.buffer[i];
      if (c !== "\n" && c !== "\r") continue;
      const line = this.buffer.slice(start, i);
      if (c === "\r") {
        if (i + 1 === this.buffer.length) this.pendingCr = true;
        else if (this.buffer[i + 1] === "\n") i++;
      }
      start = i + 1;
      const message = this.line(line);
      if (message) out.push(message);
    }
    this.buffer = this.buffer.slice(start);
    return out;
  }

  /** Forget a half-received message (the connection dropped). */
  reset(): void {
    this.buffer = "";
    this.pendingCr = false;
    this.event = "";
    this.data = [];
    this.hasData = false;
  }

  private line(line: string): SseMessage | null {
    if (line === "") return this.dispatch();
    if (line.startsWith(":")) return null;
    const colon = line.indexOf(":");
    const field = colon < 0 ? line : line.slice(0, colon);
    let value = colon < 0 ? "" : line.slice(colon + 1);
    if (value.startsWith(" ")) value = value.slice(1);
    switch (field) {
      case "event":
        this.event = value;
        break;
      case "data":
        this.data.push(value);
        this.hasData = true;
        break;
      case "id":
        if (!value.includes("\0")) this.lastId = value;
        break;
      case "retry":
        if (/^\d+$/.test(value)) this.retryMs = Number(value);
        break;
      default:
        break; // unknown fields are ignored
    }
    return null;
  }

  private dispatch(): SseMessage | null {
    const message = this.hasData ? { event: this.event || "message", data: this.data.join("\n"), id: this.lastId } : null;
    this.event = "";
    this.data = [];
    this.hasData = false;
    return message;
  }
}

/** Milliseconds to wait before reconnect attempt `attempt` (0 = the first retry): doubling
 * from `baseMs` up to `maxMs`, with up to `jitter` of it removed at random (`random` in [0, 1)). */
export function reconnectDelay(attempt: number, baseMs = 500, maxMs = 15_000, jitter = 0.25, random: () => number = Math.random): number {
  const n = Math.max(0, Math.floor(Number.isFinite(attempt) ? attempt : 0));
  const full = Math.min(maxMs, baseMs * 2 ** Math.min(n, 30));
  return Math.round(full * (1 - jitter * random()));
}

export type StreamState = "connecting" | "live" | "reconnecting" | "closed" | "refused";

export interface SseStreamOptions {
  url: string;
  /** read for every (re)connection, so a changed token is used */
  token: () => string | null;
  onMessage: (message: SseMessage) => void;
  /** state changes; `detail` says why for "reconnecting" and "refused" */
  onState?: (state: StreamState, detail?: string) => void;
  fetch?: typeof globalThis.fetch;
  /** timer used between attempts (tests pass a fast one) */
  sleep?: (ms: number, signal: AbortSignal) => Promise<void>;
  delay?: (attempt: number) => number;
}

export interface SseStream {
  close(): void;
  /** resolves when the stream is closed for good */
  done: Promise<void>;
}

function abortableSleep(ms: number, signal: AbortSignal): Promise<void> {
  return new Promise((resolve) => {
    if (signal.aborted) return resolve();
    const timer = setTimeout(resolve, ms);
    signal.addEventListener("abort", () => {
      clearTimeout(timer);
      resolve();
    }, { once: true });
  });
}

/** Connect to `url` with the bearer token and deliver its messages until `close()`. A dropped
 * or failed connection is retried with `reconnectDelay` backoff (reset once a connection
 * delivers data); 401/403 stop it ("refused"): retrying cannot help. */
export function openSseStream(options: SseStreamOptions): SseStream {
  const controller = new AbortController();
  const fetchImpl = options.fetch ?? ((input: RequestInfo | URL, init?: RequestInit) => globalThis.fetch(input, init));
  const sleep = options.sleep ?? abortableSleep;
  const delay = options.delay ?? ((attempt: number) => reconnectDelay(attempt));
  const state = (s: StreamState, detail?: string) => options.onState?.(s, detail);

  const run = async (): Promise<void> => {
    let attempt = 0;
    const parser = new SseParser();
    while (!controller.signal.aborted) {
      state(attempt === 0 ? "connecting" : "reconnecting");
      let why = "the stream ended";
      try {
        const headers: Record<string, string> = { Accept: "text/event-stream" };
        const token = options.token();
        if (token) headers.Authorization = `Bearer ${token}`;
        const response = await fetchImpl(options.url, { headers, signal: controller.signal, cache: "no-store" });
        if (response.status === 401 || response.status === 403) {
          state("refused", `the server answered ${response.status}`);
          return;
        }
        if (!response.ok || !response.body) {
          why = `the server answered ${response.status}`;
        } else {
          const reader = response.body.pipeThrough(new TextDecoderStream()).getReader();
          let delivered = false;
          for (;;) {
            const { value, done } = await reader.read();
            if (done) break;
            if (!delivered) {
              delivered = true;
              attempt = 0;
              state("live");
            }
            for (const message of parser.push(value)) options.onMessage(message);
          }
        }
      } catch (err) {
        if (controller.signal.aborted) break;
        why = err instanceof Error ? err.message : String(err);
      }
      parser.reset();
      if (controller.signal.aborted) break;
      state("reconnecting", why);
      await sleep(parser.retryMs ?? delay(attempt), controller.signal);
      attempt += 1;
    }
  };
  const done = run().finally(() => state("closed"));
  return { close: () => controller.abort(), done };
}
