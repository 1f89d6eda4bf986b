/** Which of a drifter's manifest policies it is running, for drawing that policy's contours. */
import type { Manifest } from "./types";

export interface ManifestPolicy {
  window: string;
  validity: { kind: string; start: number; end: number };
  policyId: number;
  sha256: string;
}

/** The manifest's policy entries (`GET /drifters/{id}/manifest`), hashes in lower case. */
export function manifestPolicies(manifest: Manifest): ManifestPolicy[] {
  return manifest.policies.map((p) => ({ window: p.window, validity: { ...p.validity }, policyId: p.policy_id, sha256: p.sha256.toLowerCase() }));
}

/** Whether UTC second of day `s` is in [start, end) of a daily window (which may wrap
 * past midnight). */
export function inDailyWindow(s: number, start: number, end: number): boolean {
  const day = 86_400;
  const x = ((s % day) + day) % day;
  const a = ((start % day) + day) % day;
  const b = ((end % day) + day) % day;
  if (end - start >= day) return true;
  return a <= b ? x >= a && x < b : x >= a || x < b;
}

/** The policy a fix says it runs (its `policy_sha`, a prefix of the file's SHA-256; null when
 * the manifest has no such file), or for a fix without a hash the one whose time-of-day
 * window holds the fix time. */
export function policyInUse(policies: readonly ManifestPolicy[], fix: { tMs: number; policySha: string | null } | null): ManifestPolicy | null {
  if (!fix) return null;
  const sha = fix.policySha?.toLowerCase();
  if (sha) {
    const match = policies.find((p) => p.sha256.startsWith(sha));
    return match ?? null;
  }
  const s = (fix.tMs / 1000) % 86_400;
  return policies.find((p) => p.validity.kind === "time_of_day" && inDailyWindow(s, p.validity.start, p.validity.end)) ?? null;
}
