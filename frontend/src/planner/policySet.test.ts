import { describe, expect, it } from "vitest";
import type { Api, Job, Mission, Policy } from "../api/client";
import type { ViewContext } from "../context";
import { entryFlags, isOutdated, keepReadiness, latestPolicies, policySet, type Check, type CheckedEntry } from "./policySet";
import { PlannerData } from "./store";

const policy = (id: number, window: string, path_choice: string, inputs_hash = `h${id}`) => ({ id, window, path_choice, inputs_hash }) as Policy;
const job = (id: number, window: string, path_choice: string, status: string, policy_id: number | null = null) => ({ id, window, path_choice, status, policy_id }) as Job;
const entry = (window: string, path_choice: string, policy_id: number | null, o: Partial<CheckedEntry> = {}): CheckedEntry => ({
  window, path_choice, policy_id, current_inputs: [`h${policy_id}`, "other-method"], sha256: null, current: policy_id === null ? null : true,
  certified: policy_id === null ? null : true, feasible: policy_id === null ? null : true, ...o,
});
const check = (...entries: CheckedEntry[]): Check => ({ mission_id: 1, ready: false, blocked: false, refusal: "no", entries, uncovered: [], problems: [] });

describe("policySet", () => {
  it("classifies every window × path pair", () => {
    const set = policySet(
      ["ebb", "low"],
      ["main", "side"],
      [policy(1, "ebb", "main"), policy(2, "ebb", "side"), policy(3, "low", "main")],
      [job(10, "ebb", "main", "successful", 1), job(11, "ebb", "side", "running"), job(12, "low", "main", "failed"), job(13, "low", "side", "failed")],
      check(entry("ebb", "main", 1), entry("ebb", "side", 2), entry("low", "main", 3, { current: false }), entry("low", "side", null)),
    );
    expect(set.map((e) => `${e.window}/${e.path_choice}:${e.state}`)).toEqual(["ebb/main:ready", "ebb/side:solving", "low/main:outdated", "low/side:failed"]);
    expect(set.map((e) => e.flags)).toEqual([[], [], ["outdated"], []]);
  });
  it("marks an edited window's policy outdated although its newest job succeeded", () => {
    // the window was saved after the solve: no new job, only the check knows
    const policies = [policy(4, "ebb", "main")];
    const jobs = [job(20, "ebb", "main", "successful", 4)];
    expect(policySet(["ebb"], ["main"], policies, jobs, check(entry("ebb", "main", 4)))[0]!.state).toBe("ready");
    const [edited] = policySet(["ebb"], ["main"], policies, jobs, check(entry("ebb", "main", 4, { current: false, current_inputs: ["new-fast", "new-levelset"] })));
    expect([edited!.state, edited!.flags]).toEqual(["outdated", ["outdated"]]);
  });
  it("flags uncertified and failing policies, the first problem naming the state", () => {
    const [e] = policySet(["ebb"], ["main"], [policy(4, "ebb", "main")], [], check(entry("ebb", "main", 4, { certified: false, feasible: false })));
    expect([e!.state, e!.flags]).toEqual(["uncertified", ["uncertified", "failing"]]);
    expect(entryFlags(entry("ebb", "main", 4, { current: false, certified: false, feasible: false }))).toEqual(["outdated", "uncertified", "failing"]);
    expect(entryFlags(entry("ebb", "main", null))).toEqual([]);
  });
  it("shows the policy a publication would freeze, not a newer one of older inputs", () => {
    const [e] = policySet(["ebb"], ["main"], [policy(4, "ebb", "main"), policy(9, "ebb", "main")], [], check(entry("ebb", "main", 4)));
    expect(e!.policy!.id).toBe(4);
    // before the check has loaded: the newest, unflagged
    const [early] = policySet(["ebb"], ["main"], [policy(4, "ebb", "main"), policy(9, "ebb", "main")], []);
    expect([early!.policy!.id, early!.state, early!.flags]).toEqual([9, "ready", []]);
    expect(policySet(["ebb"], ["main"], [], [])[0]!.state).toBe("missing");
  });
});

describe("isOutdated", () => {
  it("compares an inputs hash with the ones a solve of the pair would have now", () => {
    const c = check(entry("ebb", "main", 4));
    expect(isOutdated(c, "ebb", "main", "h4")).toBe(false);
    expect(isOutdated(c, "ebb", "main", "other-method")).toBe(false);
    expect(isOutdated(c, "ebb", "main", "h3")).toBe(true);
    expect(isOutdated(c, "low", "main", "h3")).toBe(false); // a pair the check does not know
    expect(isOutdated(undefined, "ebb", "main", "h3")).toBe(false);
  });
});

describe("latestPolicies", () => {
  it("keeps the highest id per window × path", () => {
    const m = latestPolicies([policy(3, "ebb", "main"), policy(9, "ebb", "main"), policy(4, "low", "main"), policy(2, "ebb", "side")]);
    expect([...m.values()].map((p) => p.id).sort((a, b) => a - b)).toEqual([2, 4, 9]);
  });
});

describe("keepReadiness", () => {
  /** A PlannerData whose publication-check requests the test answers one by one. */
  const planner = () => {
    const answers: ((v: Check) => void)[] = [];
    const api = {
      GET: (path: string) => {
        expect(path).toBe("/api/v1/missions/{mission_id}/publication-check");
        return new Promise((resolve) => answers.push((data) => resolve({ data, response: { ok: true } })));
      },
    } as unknown as Api;
    const ctx = { api, missionId: 1, mission: { id: 1 } as Mission, signal: new AbortController().signal } as ViewContext;
    return { data: new PlannerData(ctx), answers };
  };
  const settle = () => new Promise((r) => setTimeout(r, 0));

  it("reloads after every change of its inputs, once more for changes during a load", async () => {
    const { data, answers } = planner();
    const seen: boolean[] = [];
    data.watch("readiness", (c) => seen.push(c.ready));
    const off = keepReadiness(data, (err) => { throw err; });
    expect(answers).toHaveLength(1); // the mission is there from the start
    data.set("windows", []); // saved while the first check is under way
    data.set("policies", []);
    answers[0]!({ ...check(), ready: true }); // answered from the inputs before the save
    await settle();
    expect(answers).toHaveLength(2); // so it asks again, once
    answers[1]!({ ...check(), ready: false });
    await settle();
    expect(seen).toEqual([true, false]);
    data.set("regions", { type: "FeatureCollection", features: [] });
    expect(answers).toHaveLength(3);
    off();
    data.set("choices", []);
    expect(answers).toHaveLength(3);
  });
});
