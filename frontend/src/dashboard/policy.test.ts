import { describe, expect, it } from "vitest";
import { inDailyWindow, manifestPolicies, policyInUse } from "./policy";
import type { Manifest, ManifestEntry } from "./types";

const entry = (window: string, start: number, end: number, policy_id: number, sha256: string): ManifestEntry => ({
  window, validity: { kind: "time_of_day", start, end }, policy_id, sha256, size: 1, url: "/x", created_at: "t", current: true, certified: true, feasible: true, overridden: false,
});
const manifest: Manifest = {
  drifter: "e-001",
  mission: "demo",
  path_choice: "side",
  tidal_reference: { constituent: "M2", epoch: "2026-12-16T00:00:00Z", epoch_unix_s: 1797379200, period_s: 44714 },
  policies: [entry("ebb", 0, 21600, 4, "AAAA1111"), entry("night", 79200, 3600, 5, "bbbb2222"), entry("flood", 21600, 43200, 6, "cccc3333")],
  missing: [],
  publication_id: 1,
};

describe("policy in use", () => {
  const policies = manifestPolicies(manifest);
  it("reads the manifest, hashes in lower case", () => {
    expect(policies.map((p) => [p.window, p.policyId, p.sha256])).toEqual([["ebb", 4, "aaaa1111"], ["night", 5, "bbbb2222"], ["flood", 6, "cccc3333"]]);
    expect(policies[0]!.validity).toEqual({ kind: "time_of_day", start: 0, end: 21600 });
    expect(manifestPolicies({ ...manifest, policies: [] })).toEqual([]);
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
