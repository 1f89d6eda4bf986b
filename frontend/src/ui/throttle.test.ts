import { describe, expect, it } from "vitest";
import { throttleLatest } from "./throttle";

function fakeClock() {
  let t = 0;
  const timers: { at: number; f: () => void; id: number }[] = [];
  let id = 0;
  return {
    now: () => t,
    set: (f: () => void, ms: number) => { timers.push({ at: t + ms, f, id: ++id }); return id; },
    clear: (x: unknown) => { const i = timers.findIndex((k) => k.id === x); if (i >= 0) timers.splice(i, 1); },
    advance(ms: number) {
      t += ms;
      for (;;) {
        timers.sort((a, b) => a.at - b.at);
        const due = timers[0];
        if (!due || due.at > t) break;
        timers.shift();
        due.f();
      }
    },
  };
}

describe("throttleLatest", () => {
  it("fires at once, then at most once per interval with the latest arguments", () => {
    const clock = fakeClock();
    const calls: number[] = [];
    const th = throttleLatest((n: number) => { calls.push(n); }, 100, clock);
    th.call(1);
    th.call(2);
    th.call(3);
    expect(calls).toEqual([1]);
    clock.advance(99);
    expect(calls).toEqual([1]);
    clock.advance(1);
    expect(calls).toEqual([1, 3]);
    clock.advance(500);
    expect(calls).toEqual([1, 3]);
  });
  it("holds calls back while a promise is pending", async () => {
    const clock = fakeClock();
    const calls: number[] = [];
    let resolve!: () => void;
    const th = throttleLatest((n: number) => { calls.push(n); return new Promise<void>((r) => { resolve = r; }); }, 10, clock);
    th.call(1);
    clock.advance(50);
    th.call(2);
    clock.advance(50);
    expect(calls).toEqual([1]);
    resolve();
    await new Promise((r) => setTimeout(r, 0));
    clock.advance(10);
    expect(calls).toEqual([1, 2]);
  });
  it("cancel drops the pending call", () => {
    const clock = fakeClock();
    const calls: number[] = [];
    const th = throttleLatest((n: number) => { calls.push(n); }, 100, clock);
    th.call(1);
    th.call(2);
    th.cancel();
    clock.advance(1000);
    expect(calls).toEqual([1]);
  });
});
