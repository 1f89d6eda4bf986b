/** The alerts panel's rules: which fleet events are alerts, their order and their wording. */
import { formatAge, shortSha } from "./format";
import type { FleetEvent } from "./model";

/** Event kinds shown as alerts, most urgent first (danger and target are not alerts: they are
 * the controller doing its job). */
export const ALERT_KINDS = ["beached", "wrong_branch", "mode_disagreement", "policy_mismatch", "stale"] as const;
export type AlertKind = (typeof ALERT_KINDS)[number];

export const ALERT_LABELS: Record<AlertKind, string> = {
  beached: "Beached",
  wrong_branch: "Wrong branch",
  mode_disagreement: "Mode disagreement",
  policy_mismatch: "Policy mismatch",
  stale: "Stale",
};

export function isAlertKind(kind: string): kind is AlertKind {
  return (ALERT_KINDS as readonly string[]).includes(kind);
}

/** Open (unacknowledged) alerts, most urgent kind first, newest first within a kind. */
export function openAlerts(events: readonly FleetEvent[]): FleetEvent[] {
  const rank = (k: string) => ALERT_KINDS.indexOf(k as AlertKind);
  return events
    .filter((e) => e.acknowledgedAt === null && isAlertKind(e.kind))
    .sort((a, b) => rank(a.kind) - rank(b.kind) || Date.parse(b.t) - Date.parse(a.t) || b.id - a.id);
}

const text = (x: unknown): string | null => (typeof x === "string" && x ? x : null);

/** One sentence saying what the alert means for the boat team. */
export function describeAlert(event: FleetEvent): string {
  const d = event.detail;
  const window = text(d.window);
  const inWindow = window ? ` (window ${window})` : "";
  switch (event.kind) {
    case "beached":
      return `Ashore: retrieval needed${inWindow}.`;
    case "wrong_branch":
      return "In a branch it was not assigned to.";
    case "mode_disagreement": {
      const reported = text(d.reported) ?? "?";
      const expected = text(d.expected) ?? "?";
      return `Reports ${reported}, the reference controller says ${expected}${inWindow}.`;
    }
    case "policy_mismatch":
      return `Runs policy ${shortSha(text(d.reported))}, the manifest serves ${shortSha(text(d.served))}${inWindow}.`;
    case "stale": {
      const age = typeof d.age_s === "number" ? formatAge(d.age_s) : null;
      return age ? `No fix for ${age}.` : "No recent fix.";
    }
    default:
      return event.kind;
  }
}
