import { describe, expect, it } from "vitest";
import { inDailyWindow, parseManifest, policyInUse } from "./policy";

const manifest = {
  drifter: "e-001",
  mission: "demo",
  path_choice: "side",
  policies: [
    { window: "ebb", validity: { kind: "time_of_day", start: 0, end: 21600 }, policy_id: 4, sha256: "AAAA1111", size: 1, url: "/x", created_at: "t" },
    { window: "night", validity: { kind: "time_of_day", start: 79200, end: 3600 }, policy_id: 5, sha256: "bbbb2222", size: 1, url: "/x", created_at: "t" },
    { window: "flood", validity: { kind: "time_of_day", start: 21600, end: 43200 }, policy_id: 6, sha256: "cccc3333", size: 1, url: "/x", created_at: "t" },
    { window: "broken", validity: null, policy_id: 7, sha256: "dd" },
  ],
  missing: [],
};

describe("policy in use", () => {
  const policies = parseManifest(manifest);
  it("reads the manifest", () => {
    expect(policies.map((p) => [p.window, p.policyId, p.sha256])).toEqual([["ebb", 4, "aaaa1111"], ["night", 5, "bbbb2222"], ["flood", 6, "cccc3333"]]);
    expect(parseManifest(null)).toEqual([]);
  });
  it("follows the fix's hash prefix, else the window in force at the fix time", () => {
    const at = (hhmm: string, policySha: string | null) => ({ tMs: Date.parse(`2026-12-16T${hhmm}:00Z`), policySha });
    expect(policyInUse(policies, at("03:00", "CCCC"))?.policyId).toBe(6);
    expect(policyInUse(policies, at("03:00", "ffff"))).toBeNull(); // a file the manifest does not serve
    expect(policyInUse(policies, at("03:00", null))?.policyId).toBe(4);
    expect(policyInUse(policies, at("07:00", null))?.policyId).toBe(6);
    expect(policyInUse(policies, at("23:30", null))?.policyId).toBe(5);
    expect(policyInUse(policies, at("15:00", null))).toBeNull();
    expect(policyInUse(policies, null)).toBeNull();
  });
  it("handles windows across midnight", () => {
    expect([79199, 79200, 86399, 0, 3599, 3600].map((s) => inDailyWindow(s, 79200, 3600))).toEqual([false, true, true, true, true, false]);
    expect(inDailyWindow(5, 0, 86400)).toBe(true);
  });
});
