/** The policy set a mission serves: for each window × path choice, the policy a publication
 * would freeze, what the server's publication check says about it (built from the current
 * inputs, certified, feasible) and the pair's newest job. The rules are the server's
 * (`GET …/publication-check`); this only reads its answer. */
import type { Job, Policy, Schemas } from "../api/client";
import { h } from "../ui/dom";
import type { PlannerData, ResourceName } from "./store";

export type Check = Schemas["PublicationCheckOut"];
export type CheckedEntry = Schemas["CheckedEntryOut"];
export type Flag = "outdated" | "uncertified" | "failing";

export const FLAG_REASONS: Record<Flag, string> = {
  outdated: "inputs changed since this solve",
  uncertified: "no safety certificate that passed",
  failing: "its feasibility check did not pass",
};

/** A flag as a line: its badge (amber for outdated, red for a safety check that did not
 * pass) and why, e.g. "outdated — inputs changed since this solve". */
export function flagLine(flag: Flag): HTMLElement {
  return h("div", { class: "dn-job-meta", "data-flag": flag },
    h("span", { class: `dn-badge dn-badge--${flag === "outdated" ? "changed" : "failed"}` }, flag), ` — ${FLAG_REASONS[flag]}`);
}

export interface SetEntry {
  window: string;
  path_choice: string;
  policy: Policy | null;
  /** the newest job of the pair, if any */
  job: Job | null;
  state: "ready" | "solving" | "failed" | "missing" | Flag;
  /** what the check finds wrong with the policy (empty until the check has loaded) */
  flags: Flag[];
}

/** The check's entry for a pair, if the check has loaded and knows it. */
export function checkedEntry(check: Check | undefined, window: string, choice: string): CheckedEntry | undefined {
  return check?.entries.find((e) => e.window === window && e.path_choice === choice);
}

/** Whether a job or policy of the pair was solved from inputs the mission no longer has. */
export function isOutdated(check: Check | undefined, window: string, choice: string, inputsHash: string): boolean {
  const entry = checkedEntry(check, window, choice);
  return entry !== undefined && !entry.current_inputs.includes(inputsHash);
}

/** What the check finds wrong with the policy of its entry. */
export function entryFlags(entry: CheckedEntry | undefined): Flag[] {
  if (!entry || entry.policy_id === null) return [];
  const flags: Flag[] = [];
  if (entry.current === false) flags.push("outdated");
  if (entry.certified === false) flags.push("uncertified");
  if (entry.feasible === false) flags.push("failing");
  return flags;
}

export function policySet(windows: readonly string[], choices: readonly string[], policies: readonly Policy[], jobs: readonly Job[], check?: Check): SetEntry[] {
  const out: SetEntry[] = [];
  for (const w of windows) {
    for (const c of choices) {
      const ps = policies.filter((p) => p.window === w && p.path_choice === c).sort((a, b) => b.id - a.id);
      const js = jobs.filter((j) => j.window === w && j.path_choice === c).sort((a, b) => b.id - a.id);
      const entry = checkedEntry(check, w, c);
      const policy = ps.find((p) => p.id === entry?.policy_id) ?? ps[0] ?? null;
      const job = js[0] ?? null;
      const flags = policy && policy.id === entry?.policy_id ? entryFlags(entry) : [];
      let state: SetEntry["state"];
      if (job && (job.status === "accepted" || job.status === "running")) state = "solving";
      else if (!policy) state = job && job.status === "failed" ? "failed" : "missing";
      else state = flags[0] ?? "ready";
      out.push({ window: w, path_choice: c, policy, job, state, flags });
    }
  }
  return out;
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

/** What the publication check depends on: a change to any of them reloads it. */
export const CHECK_INPUTS: readonly ResourceName[] = ["mission", "regions", "choices", "windows", "flowFiles", "policies"];

/** Keep `readiness` (the publication check) loaded after every change of its inputs; a change
 * during a load loads it once more, so the last answer is never older than the last change.
 * Returns the unsubscribe function. */
export function keepReadiness(data: PlannerData, onError: (err: unknown) => void): () => void {
  let loading = false;
  let again = false;
  const reload = async () => {
    if (loading) {
      again = true;
      return;
    }
    loading = true;
    try {
      do {
        again = false;
        await data.load("readiness");
      } while (again);
    } catch (err) {
      onError(err);
    } finally {
      loading = false;
    }
  };
  const offs = CHECK_INPUTS.map((r) => data.watch(r, () => void reload()));
  return () => offs.forEach((f) => f());
}
