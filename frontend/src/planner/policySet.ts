/** The policy set a mission serves: for each window × path choice, the newest policy, and
 * whether it was built from the mission's current inputs (the newest successful job's hash). */
import type { Job, Policy } from "../api/client";

export interface SetEntry {
  window: string;
  path_choice: string;
  policy: Policy | null;
  /** the newest job of the pair, if any */
  job: Job | null;
  state: "ready" | "solving" | "failed" | "missing" | "outdated";
}

export function policySet(windows: readonly string[], choices: readonly string[], policies: readonly Policy[], jobs: readonly Job[]): SetEntry[] {
  const out: SetEntry[] = [];
  for (const w of windows) {
    for (const c of choices) {
      const ps = policies.filter((p) => p.window === w && p.path_choice === c).sort((a, b) => b.id - a.id);
      const js = jobs.filter((j) => j.window === w && j.path_choice === c).sort((a, b) => b.id - a.id);
      const policy = ps[0] ?? null;
      const job = js[0] ?? null;
      let state: SetEntry["state"];
      if (job && (job.status === "accepted" || job.status === "running")) state = "solving";
      else if (job && job.status === "failed") state = policy ? "outdated" : "failed";
      else if (!policy) state = "missing";
      else if (job && job.status === "successful" && job.policy_id !== null && job.policy_id !== policy.id) state = "outdated";
      else state = "ready";
      out.push({ window: w, path_choice: c, policy, job, state });
    }
  }
  return out;
}

/** Whether the set can be published: every pair has a ready policy. Returns the blocking
 * pairs' descriptions otherwise. */
export function publishBlockers(set: readonly SetEntry[]): string[] {
  return set.filter((e) => e.state !== "ready").map((e) => `${e.window} × ${e.path_choice}: ${e.state}`);
}

/** The newest policy of each (window, path choice). */
export function latestPolicies(policies: readonly Policy[]): Map<string, Policy> {
  const out = new Map<string, Policy>();
  for (const p of policies) {
    const k = `${p.window}\u0000${p.path_choice}`;
    const cur = out.get(k);
    if (!cur || p.id > cur.id) out.set(k, p);
  }
  return out;
}
