/** Pure helpers of the Simulate step: launch-line checks, track styles, the metrics table. */
import { COLORS } from "../map/colors";
import { distanceM, type Position } from "../map/geo";

export type TrackMode = "drift" | "actuate";

/** Actuated segments solid, thick and orange; drifting ones thin, dashed and blue. */
export function trackStyle(mode: TrackMode): { color: string; weight: number; dashArray?: string; opacity: number } {
  return mode === "actuate" ? { color: COLORS.actuate, weight: 4, opacity: 0.95 } : { color: COLORS.drift, weight: 1.6, dashArray: "5 5", opacity: 0.9 };
}

export const OUTCOME_COLORS: Record<string, string> = { reached: "#2a9d3f", beached: "#d62828", exited: "#6b7280", timeout: "#a35c00" };

/** A launch line must have two distinct ends, at least `minM` apart. */
export function launchProblem(points: readonly Position[], minM = 5): string | null {
  if (points.length < 2) return "Pick the launch line: click its two ends on the map.";
  const d = distanceM(points[0]!, points[1]!);
  if (!(d >= minM)) return `The launch line is only ${d.toFixed(1)} m long; make it at least ${minM} m.`;
  return null;
}

/** Check per-path counts: whole numbers ≥ 0, at least one drifter, at most `max` in all. */
export function countsProblem(counts: Record<string, number>, max: number | null): string | null {
  const values = Object.values(counts);
  if (values.some((n) => !Number.isInteger(n) || n < 0)) return "Counts are whole numbers, 0 or more.";
  const total = values.reduce((a, b) => a + b, 0);
  if (total === 0) return "Launch at least one drifter.";
  if (max !== null && total > max) return `At most ${max} drifters per simulation (asked ${total}).`;
  return null;
}

type Metrics = Record<string, unknown> & { per_path?: Record<string, Record<string, number>> };

export interface MetricRow {
  label: string;
  controlled: string;
  passive: string | null;
}

const pct = (a: number, b: number) => (b ? `${Math.round((100 * a) / b)} %` : "—");

/** Rows of the metrics table: reached / beached / entered shore / motors off, overall and per
 * path choice, next to the passive baseline when there is one. */
export function metricsRows(m: Metrics, passive: Metrics | null): MetricRow[] {
  const n = (x: Metrics | null, k: string) => (x && typeof x[k] === "number" ? (x[k] as number) : null);
  const rows: MetricRow[] = [];
  const total = n(m, "drifters") ?? 0;
  const fmt = (x: Metrics | null, k: string) => {
    const v = n(x, k);
    const of = n(x, "drifters") ?? 0;
    return v === null ? "—" : `${v} of ${of} (${pct(v, of)})`;
  };
  rows.push({ label: "Drifters", controlled: String(total), passive: passive ? String(n(passive, "drifters") ?? "—") : null });
  rows.push({ label: "Reached their branch", controlled: fmt(m, "reached_assigned"), passive: passive ? fmt(passive, "reached_assigned") : null });
  rows.push({ label: "Beached", controlled: fmt(m, "beached"), passive: passive ? fmt(passive, "beached") : null });
  rows.push({ label: "Entered the shore zone", controlled: fmt(m, "entered_shore"), passive: passive ? fmt(passive, "entered_shore") : null });
  const off = (x: Metrics | null) => (n(x, "motors_off_fraction") === null ? "—" : `${Math.round(100 * n(x, "motors_off_fraction")!)} %`);
  rows.push({ label: "Time with motors off", controlled: off(m), passive: passive ? off(passive) : null });
  for (const [path, pm] of Object.entries(m.per_path ?? {})) {
    const pp = passive?.per_path?.[path] ?? null;
    const cell = (x: Record<string, number> | null) => (x ? `${x.reached_assigned ?? 0} of ${x.drifters ?? 0} reached, ${x.beached ?? 0} beached` : "—");
    rows.push({ label: `Path ${path}`, controlled: cell(pm), passive: passive ? cell(pp) : null });
  }
  return rows;
}
