/** Keeps the planner's jobs fresh while any is accepted or running; reloads the policies when
 * a job succeeds. */
import { newlySucceeded, pollDelay } from "./jobs";
import type { PlannerData } from "./store";

export function jobPoller(data: PlannerData, visible: () => boolean, signal: AbortSignal): { kick(): void; stop(): void } {
  let timer: number | undefined;
  let stopped = false;
  const tick = async () => {
    timer = undefined;
    if (stopped || signal.aborted) return;
    const before = data.get("jobs") ?? [];
    try {
      const after = await data.load("jobs");
      if (newlySucceeded(before, after).length) await data.load("policies");
    } catch {
      /* transient: try again on the next tick */
    }
    schedule();
  };
  const schedule = () => {
    if (stopped || timer !== undefined) return;
    const delay = pollDelay(data.get("jobs") ?? [], visible());
    if (delay !== null) timer = window.setTimeout(() => void tick(), delay);
  };
  const off = data.watch("jobs", () => schedule());
  signal.addEventListener("abort", () => api.stop());
  const api = {
    kick() {
      if (timer !== undefined) window.clearTimeout(timer);
      timer = undefined;
      void tick();
    },
    stop() {
      stopped = true;
      if (timer !== undefined) window.clearTimeout(timer);
      off();
    },
  };
  return api;
}
