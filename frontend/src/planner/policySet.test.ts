import { describe, expect, it } from "vitest";
import type { Job, Policy } from "../api/client";
import { latestPolicies, policySet, publishBlockers } from "./policySet";

const policy = (id: number, window: string, path_choice: string) => ({ id, window, path_choice }) as Policy;
const job = (id: number, window: string, path_choice: string, status: string, policy_id: number | null = null) => ({ id, window, path_choice, status, policy_id }) as Job;

describe("policySet", () => {
  it("classifies every window × path pair", () => {
    const set = policySet(
      ["ebb", "low"],
      ["main", "side"],
      [policy(1, "ebb", "main"), policy(2, "ebb", "side"), policy(3, "low", "main")],
      [job(10, "ebb", "main", "successful", 1), job(11, "ebb", "side", "running"), job(12, "low", "main", "failed"), job(13, "low", "side", "failed")],
    );
    expect(set.map((e) => `${e.window}/${e.path_choice}:${e.state}`)).toEqual(["ebb/main:ready", "ebb/side:solving", "low/main:outdated", "low/side:failed"]);
    expect(publishBlockers(set)).toHaveLength(3);
  });
  it("is ready when every pair has its newest policy", () => {
    const set = policySet(["ebb"], ["main"], [policy(1, "ebb", "main"), policy(4, "ebb", "main")], [job(20, "ebb", "main", "successful", 4)]);
    expect(set[0]!.policy!.id).toBe(4);
    expect(publishBlockers(set)).toEqual([]);
    expect(policySet(["ebb"], ["main"], [], [])[0]!.state).toBe("missing");
  });
});

describe("latestPolicies", () => {
  it("keeps the highest id per window × path", () => {
    const m = latestPolicies([policy(3, "ebb", "main"), policy(9, "ebb", "main"), policy(4, "low", "main"), policy(2, "ebb", "side")]);
    expect([...m.values()].map((p) => p.id).sort((a, b) => a - b)).toEqual([2, 4, 9]);
  });
});
