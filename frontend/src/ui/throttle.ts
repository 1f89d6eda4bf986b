/** Call `fn` at most once per `ms`, always with the latest arguments (leading and trailing),
 * and never two calls in flight: a call that returns a promise holds the next one back. */
export function throttleLatest<A extends unknown[]>(fn: (...args: A) => unknown, ms: number, clock: { now(): number; set(f: () => void, ms: number): unknown; clear(t: unknown): void } = {
  now: () => Date.now(),
  set: (f, t) => setTimeout(f, t),
  clear: (t) => clearTimeout(t as ReturnType<typeof setTimeout>),
}): { call(...args: A): void; cancel(): void } {
  let last = -Infinity;
  let pending: A | null = null;
  let timer: unknown = null;
  let busy = false;
  const fire = () => {
    timer = null;
    if (!pending || busy) return;
    const args = pending;
    pending = null;
    last = clock.now();
    const r = fn(...args);
    if (r && typeof (r as Promise<unknown>).finally === "function") {
      busy = true;
      void (r as Promise<unknown>).catch(() => undefined).finally(() => {
        busy = false;
        if (pending) schedule();
      });
    }
  };
  const schedule = () => {
    if (timer !== null) return;
    const wait = Math.max(0, last + ms - clock.now());
    if (wait === 0 && !busy) fire();
    else timer = clock.set(fire, Math.max(wait, 0));
  };
  return {
    call(...args: A) {
      pending = args;
      if (!busy) schedule();
    },
    cancel() {
      pending = null;
      if (timer !== null) clock.clear(timer);
      timer = null;
    },
  };
}
