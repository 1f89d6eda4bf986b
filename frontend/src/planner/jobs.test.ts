import { describe, expect, it } from "vitest";
import type { Job } from "../api/client";
import { jobSeconds, latestJobs, mergeJobs, newlySucceeded, pollDelay, summarize } from "./jobs";

let next = 1;
const job = (o: Partial<Job>): Job => ({
  id: next++, mission_id: 1, window: "ebb", path_choice: "main", method: "fast", inputs_hash: "h", status: "accepted", progress: 0,
  attempts: 0, max_attempts: 3, reused: false, error: null, worker: null, created_at: "2026-01-01T00:00:00Z", started_at: null,
  finished_at: null, timings: null, policy_id: null, ...o,
});

describe("latestJobs", () => {
  it("keeps the newest per window × path, in the mission's order", () => {
    const old = job({ window: "ebb", path_choice: "main", status: "failed" });
    const a = job({ window: "low", path_choice: "side" });
    const b = job({ window: "ebb", path_choice: "main", status: "running", progress: 40 });
    const c = job({ window: "ebb", path_choice: "side" });
    const out = latestJobs([old, a, b, c], { windows: ["ebb", "low"], choices: ["main", "side"] });
    expect(out.map((j) => j.id)).toEqual([b.id, c.id, a.id]);
  });
});

describe("summarize", () => {
  it("averages progress, counting finished jobs as complete", () => {
    const s = summarize([job({ status: "running", progress: 50 }), job({ status: "successful", progress: 100 }), job({ status: "failed", progress: 30 }), job({ status: "accepted" })]);
    expect(s).toEqual({ total: 4, successful: 1, failed: 1, active: 2, dismissed: 0, percent: 62 });
    expect(summarize([]).percent).toBe(0);
  });
  it("clamps odd progress values", () => {
    expect(summarize([job({ status: "running", progress: 140 })]).percent).toBe(100);
    expect(summarize([job({ status: "running", progress: Number.NaN })]).percent).toBe(0);
  });
});

describe("polling", () => {
  it("polls only while a job is accepted or running", () => {
    expect(pollDelay([job({ status: "successful" })], true)).toBeNull();
    expect(pollDelay([job({ status: "running" })], true)).toBe(1000);
    expect(pollDelay([job({ status: "accepted" })], false)).toBe(4000);
  });
  it("merges fresh rows by id and reports new successes once", () => {
    const a = job({ status: "running" });
    const done = { ...a, status: "successful", progress: 100 };
    const merged = mergeJobs([a], [done]);
    expect(merged).toHaveLength(1);
    expect(merged[0]!.status).toBe("successful");
    expect(newlySucceeded([a], merged)).toEqual([a.id]);
    expect(newlySucceeded(merged, merged)).toEqual([]);
  });
  it("times a job", () => {
    expect(jobSeconds({ started_at: "2026-01-01T00:00:00Z", finished_at: "2026-01-01T00:00:42Z" })).toBe(42);
    expect(jobSeconds({ started_at: null, finished_at: null })).toBeNull();
    expect(jobSeconds({ started_at: "2026-01-01T00:00:00Z", finished_at: null }, Date.parse("2026-01-01T00:00:05Z"))).toBe(5);
  });
});
