/** A stored policy's report (`policy.feasibility`: the feasibility summary with the safety
 * certificate under `certificate`, app/core/policy.py `Policy.report()`) in the planner's words.
 * Pure functions over the JSON, which may come from an older solver (no certificate, fewer
 * counts) or be damaged: what is missing is said, never shown as "undefined". */
import { formatDuration } from "../map/colors";

/** One labelled value of a card; `key` names it for tests (`data-testid`). */
export interface Fact {
  key: string;
  label: string;
  value: string;
}

export interface CertificateView {
  state: "passed" | "failed" | "none" | "unreadable";
  /** what the check did and found, in one or two sentences */
  text: string;
  facts: Fact[];
}

export interface Place {
  cells: number;
  unreachable_cells: number;
  /** finite deficit of the group's worst cell, or null when none of its cells can reach L */
  worst_deficit_s: number | null;
  lon: number;
  lat: number;
  /** label of the mission region nearest to it */
  region: string | null;
}

export interface FeasibilityView {
  /** the verdict as the planner has always written it: "20 of 809 entry cells fail (2.5 %)" */
  text: string;
  facts: Fact[];
  places: Place[];
}

type Json = Record<string, unknown>;

const isObject = (x: unknown): x is Json => typeof x === "object" && x !== null && !Array.isArray(x);
const countOf = (x: unknown): number | null => (typeof x === "number" && Number.isInteger(x) && x >= 0 ? x : null);
const finite = (x: unknown): number | null => (typeof x === "number" && Number.isFinite(x) ? x : null);

/** A count of cells as the planner writes it: 17,750. */
export const cells = (n: number): string => n.toLocaleString("en-GB");
/** Seconds to a tenth: 11.3 s. */
const tenths = (s: number): string => `${s.toFixed(1)} s`;
const plural = (n: number, one: string, many: string) => `${cells(n)} ${n === 1 ? one : many}`;

/** The certificate's fields the card needs (app/core/certificate.py `Certificate.summary()`). */
interface Certificate {
  ok: boolean;
  cells_checked: number;
  violations_before_repair: number;
  repaired_cells: number;
  worst_excess_s: number;
  beachable_outside_danger: number;
  strategies: number;
}

const CERTIFICATE_COUNTS = ["cells_checked", "violations_before_repair", "repaired_cells", "beachable_outside_danger", "strategies"] as const;

/** The certificate, or why it cannot be read. */
function readCertificate(cert: unknown): Certificate | string {
  if (!isObject(cert)) return "not an object";
  const bad = [
    ...(typeof cert.ok === "boolean" ? [] : ["ok"]),
    ...CERTIFICATE_COUNTS.filter((k) => countOf(cert[k]) === null),
    ...(finite(cert.worst_excess_s) === null ? ["worst_excess_s"] : []),
  ];
  return bad.length ? `no valid ${bad.join(", ")}` : (cert as unknown as Certificate);
}

/** The safety certificate of a report: passed or failed, and what it found. */
export function certificateView(report: unknown): CertificateView {
  const stored = isObject(report) ? report.certificate : undefined;
  if (stored === undefined || stored === null) return { state: "none", text: "not certified (built before the certificate; solve again)", facts: [] };
  const c = readCertificate(stored);
  if (typeof c === "string") return { state: "unreadable", text: `the stored certificate cannot be read (${c}); solve again`, facts: [] };
  const { violations_before_repair: violations, repaired_cells: repaired, beachable_outside_danger: beachable } = c;
  const lowered = repaired === violations ? "those values were" : `${plural(repaired, "value", "values")} (${cells(repaired - violations)} within the slack) were`;
  const found = violations
    ? `the solver's value was above an achieved beaching time on ${plural(violations, "cell", "cells")}, by up to ${tenths(c.worst_excess_s)}: ${lowered} lowered to the achieved times.`
    : repaired
      ? `the solver's value was never above an achieved beaching time by more than the slack; ${plural(repaired, "value", "values")} within it ${repaired === 1 ? "was" : "were"} lowered to the achieved times.`
      : "the solver's value was never above an achieved beaching time.";
  // Reports stored before the model error was folded in have no push speed.
  const push = finite(isObject(stored) ? stored.push_m_s : undefined);
  const pushing = push === null ? "" : ` pushing at ${push.toFixed(2)} m/s`;
  const missed = beachable ? ` ${plural(beachable, "cell", "cells")} could be beached within shore_s but ${beachable === 1 ? "was" : "were"} outside D: the motors would not have switched on there.` : "";
  return {
    state: c.ok ? "passed" : "failed",
    text: `V_shore was checked against ${plural(c.strategies, "push strategy", "push strategies")}${pushing} integrated in the current from ${plural(c.cells_checked, "cell", "cells")}: ${found}${missed}`,
    facts: [
      { key: "cells-checked", label: "Cells checked", value: cells(c.cells_checked) },
      { key: "violations", label: "Violations before repair", value: cells(violations) },
      { key: "worst-excess", label: "Worst excess", value: tenths(c.worst_excess_s) },
      { key: "repaired", label: "Cells repaired", value: cells(repaired) },
      { key: "beachable", label: "Beachable outside D", value: cells(beachable) },
    ],
  };
}

/** The slack under which an excess is not a violation, e.g. "0.5 % + 1 s", if the report has it. */
export function slackOf(report: unknown): string | null {
  const slack = isObject(report) && isObject(report.certificate) ? report.certificate.slack : undefined;
  if (!isObject(slack)) return null;
  const relative = finite(slack.relative), seconds = finite(slack.seconds);
  return relative === null || seconds === null ? null : `${+(100 * relative).toFixed(3)} % + ${+seconds.toFixed(3)} s`;
}

function placeOf(x: unknown): Place | null {
  if (!isObject(x)) return null;
  const n = countOf(x.cells), lon = finite(x.lon), lat = finite(x.lat);
  if (n === null || lon === null || lat === null) return null;
  return {
    cells: n,
    unreachable_cells: countOf(x.unreachable_cells) ?? 0,
    worst_deficit_s: finite(x.worst_deficit_s),
    lon,
    lat,
    region: typeof x.region === "string" ? x.region : null,
  };
}

/** The feasibility part of a report: the verdict, the worst deficit, the failing cells that
 * cannot reach L at all, the cut-off water, and the failing places. */
export function feasibilityView(report: unknown): FeasibilityView {
  const f = isObject(report) ? report : {};
  const failing = countOf(f.failing_cells), entry = countOf(f.entry_cells), fraction = finite(f.failing_fraction);
  const text = f.ok === true
    ? "every entry cell can reach the centre in time"
    : failing !== null && entry !== null
      ? `${cells(failing)} of ${cells(entry)} entry cells fail${fraction === null ? "" : ` (${(100 * fraction).toFixed(1)} %)`}`
      : "no feasibility report";
  const facts: Fact[] = [];
  const deficit = finite(f.worst_deficit_s);
  if (f.ok !== true && deficit !== null) facts.push({ key: "worst-deficit", label: "Worst deficit", value: formatDuration(deficit) });
  const unreachable = countOf(f.unreachable_cells);
  if (f.ok !== true && unreachable !== null) facts.push({ key: "unreachable", label: "Cannot reach L at all", value: plural(unreachable, "failing cell", "failing cells") });
  const cutOff = countOf(f.cut_off_cells);
  if (cutOff !== null) facts.push({ key: "cut-off", label: "Cut off", value: cutOff ? `${plural(cutOff, "cell", "cells")} of safe water with no path to the centre target` : "none: all safe water has a path to the centre target" });
  const places = Array.isArray(f.places) ? f.places.map(placeOf).filter((p): p is Place => p !== null) : [];
  return { text, facts, places };
}

/** How short a failing place falls: its worst finite deficit, and how many of its cells
 * cannot reach L at all. */
export function placeShortfall(p: Place): string {
  const unreachable = p.unreachable_cells ? `${cells(p.unreachable_cells)} cannot reach L` : "";
  if (p.worst_deficit_s === null) return unreachable || "—";
  return `${formatDuration(p.worst_deficit_s)}${unreachable ? `; ${unreachable}` : ""}`;
}
