/** Which of a drifter's manifest policies it is running, for drawing that policy's contours. */

export interface ManifestPolicy {
  window: string;
  validity: { kind: string; start: number; end: number };
  policyId: number;
  sha256: string;
}

const isRecord = (x: unknown): x is Record<string, unknown> => typeof x === "object" && x !== null && !Array.isArray(x);

/** The manifest's policy entries (`GET /drifters/{id}/manifest`), malformed ones skipped. */
export function parseManifest(body: unknown): ManifestPolicy[] {
  if (!isRecord(body) || !Array.isArray(body.policies)) return [];
  const out: ManifestPolicy[] = [];
  for (const p of body.policies) {
    if (!isRecord(p) || !isRecord(p.validity)) continue;
    const { kind, start, end } = p.validity;
    if (typeof p.window !== "string" || typeof p.policy_id !== "number" || typeof p.sha256 !== "string") continue;
    if (typeof kind !== "string" || typeof start !== "number" || typeof end !== "number") continue;
    out.push({ window: p.window, validity: { kind, start, end }, policyId: p.policy_id, sha256: p.sha256.toLowerCase() });
  }
  return out;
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
