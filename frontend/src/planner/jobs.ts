/** Solve jobs as the planner shows them: the newest job per (window, path choice), overall
 * progress, and when to keep polling. Pure functions over the API's JobOut rows. */
import type { Job } from "../api/client";

export const ACTIVE = new Set(["accepted", "running"]);

export const jobKey = (j: Pick<Job, "window" | "path_choice">) => `${j.window}\u0000${j.path_choice}`;

/** The newest job (highest id) of each (window, path choice), ordered by window then path. */
export function latestJobs(jobs: readonly Job[], order?: { windows: readonly string[]; choices: readonly string[] }): Job[] {
  const best = new Map<string, Job>();
  for (const j of jobs) {
    const k = jobKey(j);
    const cur = best.get(k);
    if (!cur || j.id > cur.id) best.set(k, j);
  }
  const wi = (w: string) => (order ? (order.windows.indexOf(w) + 1 || 1e6) : 0);
  const ci = (c: string) => (order ? (order.choices.indexOf(c) + 1 || 1e6) : 0);
  return [...best.values()].sort((a, b) => wi(a.window) - wi(b.window) || a.window.localeCompare(b.window) || ci(a.path_choice) - ci(b.path_choice) || a.path_choice.localeCompare(b.path_choice));
}

/** Merge fresh rows into a list by id (a job's detail replaces its older copy). */
export function mergeJobs(current: readonly Job[], fresh: readonly Job[]): Job[] {
  const byId = new Map(current.map((j) => [j.id, j]));
  for (const j of fresh) byId.set(j.id, j);
  return [...byId.values()].sort((a, b) => b.id - a.id);
}

export interface JobSummary {
  total: number;
  successful: number;
  failed: number;
  active: number;
  dismissed: number;
  /** mean progress of the jobs, 0–100 (a finished job counts 100) */
  percent: number;
}

export function summarize(jobs: readonly Job[]): JobSummary {
  const s: JobSummary = { total: jobs.length, successful: 0, failed: 0, active: 0, dismissed: 0, percent: 0 };
  let sum = 0;
  for (const j of jobs) {
    if (j.status === "successful") s.successful += 1;
    else if (j.status === "failed") s.failed += 1;
    else if (j.status === "dismissed") s.dismissed += 1;
    else s.active += 1;
    sum += ACTIVE.has(j.status) ? clampPercent(j.progress) : 100;
  }
  s.percent = jobs.length ? Math.floor(sum / jobs.length) : 0;
  return s;
}

export function clampPercent(p: number): number {
  return Number.isFinite(p) ? Math.min(100, Math.max(0, Math.round(p))) : 0;
}

/** Milliseconds until the next poll: fast while something runs, slower when the step is not
 * shown, never when nothing is active. */
export function pollDelay(jobs: readonly Job[], visible: boolean): number | null {
  if (!jobs.some((j) => ACTIVE.has(j.status))) return null;
  return visible ? 1000 : 4000;
}

/** How long a job took or has been running, in seconds (null before it started). */
export function jobSeconds(j: Pick<Job, "started_at" | "finished_at">, now = Date.now()): number | null {
  if (!j.started_at) return null;
  const start = Date.parse(j.started_at);
  const end = j.finished_at ? Date.parse(j.finished_at) : now;
  return Number.isFinite(start) && Number.isFinite(end) ? Math.max(0, (end - start) / 1000) : null;
}

/** Newly successful job ids since `before` (so the results can be reloaded once). */
export function newlySucceeded(before: readonly Job[], after: readonly Job[]): number[] {
  const was = new Map(before.map((j) => [j.id, j.status]));
  return after.filter((j) => j.status === "successful" && was.get(j.id) !== "successful").map((j) => j.id);
}
