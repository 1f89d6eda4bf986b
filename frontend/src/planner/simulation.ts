/** Helpers of the Simulate step: launch-line checks, track styles, the metrics table, and the
 * one place a simulation request is built and sent (the Simulate step and the Results step's
 * "Measure margin" both use it). */
import { unwrap, type Api, type Schemas } from "../api/client";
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

/** The Simulate step's stress options (issue 12): each seeded by the run's seed, each the
 * API's field of the same name, with the server's range. An empty wind speed means the
 * mission's design b̄. */
export interface StressField {
  name: "wind_speed_m_s" | "current_error" | "gps_sigma_m" | "control_period_s" | "actuator_response_s";
  label: string;
  unit: string;
  min: number;
  max: number;
  /** what the field starts with (the API's default) */
  initial: string;
  hint: string;
}

export const STRESS_FIELDS: readonly StressField[] = [
  { name: "wind_speed_m_s", label: "Wind speed", unit: "m/s", min: 0, max: 5, initial: "", hint: "disturbance magnitude; empty: the mission's design b̄" },
  { name: "current_error", label: "Current error", unit: "× w", min: 0, max: 1, initial: "0", hint: "true current (1 ± F)·w plus a perturbation of RMS F" },
  { name: "gps_sigma_m", label: "GPS sigma", unit: "m", min: 0, max: 1000, initial: "2", hint: "fix error per axis" },
  { name: "control_period_s", label: "Control period", unit: "s", min: 0.5, max: 600, initial: "2", hint: "seconds between fixes and controller runs" },
  { name: "actuator_response_s", label: "Actuator response", unit: "s", min: 0, max: 3600, initial: "0", hint: "heading and thrust lag; 0: at once" },
];

export type StressOptions = Partial<Record<StressField["name"], number>>;

/** Parse the stress fields' texts: numbers in range, else an error per field naming it and
 * its range. `durationS` bounds the control period. */
export function stressOptions(values: Partial<Record<StressField["name"], string>>, durationS: number | null = null): { options: StressOptions; errors: Partial<Record<StressField["name"], string>> } {
  const options: StressOptions = {};
  const errors: Partial<Record<StressField["name"], string>> = {};
  for (const f of STRESS_FIELDS) {
    const text = (values[f.name] ?? f.initial).trim();
    if (text === "") {
      if (f.name === "wind_speed_m_s") continue;
      errors[f.name] = `${f.label} is needed (${f.min} to ${f.max} ${f.unit}).`;
      continue;
    }
    const x = Number(text);
    if (!Number.isFinite(x)) errors[f.name] = `${f.label} must be a number of ${f.unit}, got ${JSON.stringify(text)}.`;
    else if (x < f.min || x > f.max) errors[f.name] = `${f.label} must be between ${f.min} and ${f.max} ${f.unit}.`;
    else if (f.name === "control_period_s" && durationS !== null && x > durationS) errors[f.name] = `${f.label} must not exceed the duration (${durationS} s).`;
    else options[f.name] = x;
  }
  return { options, errors };
}

export interface Robustness {
  margin_m_s: number;
  beached_above_m_s: number | null;
  tolerance_m_s: number;
  upper_m_s: number;
  capped: boolean;
  beached_without_wind: boolean;
  rollouts: number;
}

const ms = (x: number) => `${x.toFixed(3)} m/s`;

/** The robustness margin in words, or why there is none. */
export function marginText(robustness: Robustness | null | undefined): string {
  if (!robustness) return "Robustness margin not computed (tick “Find the robustness margin”).";
  const r = robustness;
  if (r.beached_without_wind) return "Robustness margin: 0 m/s — a drifter beaches even without wind.";
  if (r.capped) return `Robustness margin: at least ${ms(r.upper_m_s)} — no drifter beached at the strongest worst-case wind tried (${r.rollouts} rollout${r.rollouts === 1 ? "" : "s"}).`;
  const above = r.beached_above_m_s === null ? "" : `; one beached at ${ms(r.beached_above_m_s)}`;
  return `Robustness margin: ${ms(r.margin_m_s)} worst-case wind with no drifter beached${above} (${r.rollouts} rollouts, to ${r.tolerance_m_s} m/s).`;
}

export type SimulationBody = Schemas["SimulationIn"];
export type Disturbance = SimulationBody["disturbance"];

/** What the Simulate step's form starts with (the launch line has no default: the operator
 * picks it on the map). */
export const SIM_DEFAULTS = { durationS: 3600, seed: 0, disturbance: "constant" as Disturbance, comparePassive: true } as const;

/** The Simulate step's default number of drifters on the `index`-th path choice. */
export const defaultCount = (index: number): number => (index === 0 ? 6 : 4);

/** The default fleet: `defaultCount` drifters on each path choice, in the mission's order. */
export function defaultCounts(choices: readonly string[]): Record<string, number> {
  return Object.fromEntries(choices.map((c, i) => [c, defaultCount(i)]));
}

/** A simulation as the planner asks for it; `launch` has two ends (see `launchProblem`) and
 * `stress` comes from `stressOptions` (an absent wind speed means the design b̄). */
export interface FleetRequest {
  window: string;
  launch: readonly Position[];
  counts: Record<string, number>;
  seed: number;
  durationS: number;
  disturbance: Disturbance;
  comparePassive: boolean;
  stress: StressOptions;
  robustnessMargin: boolean;
  /** the current follows the tide and the drifters switch policy as windows end */
  throughTide?: boolean;
}

/** The body of `POST /missions/{id}/simulations`: path choices with no drifter left out, the
 * seed a whole number ≥ 0, the stress options' defaults where one is missing. */
export function simulationBody(r: FleetRequest): SimulationBody {
  const initial = stressOptions({}).options;
  const stress = { ...initial, ...r.stress };
  return {
    window: r.window,
    launch: [[r.launch[0]![0], r.launch[0]![1]], [r.launch[1]![0], r.launch[1]![1]]],
    counts: Object.fromEntries(Object.entries(r.counts).filter(([, n]) => n > 0)),
    seed: Math.max(0, Math.trunc(Number(r.seed) || 0)),
    duration_s: r.durationS,
    disturbance: r.disturbance,
    controlled: true,
    compare_passive: r.comparePassive,
    wind_speed_m_s: stress.wind_speed_m_s ?? null,
    current_error: stress.current_error!,
    gps_sigma_m: stress.gps_sigma_m!,
    control_period_s: stress.control_period_s!,
    actuator_response_s: stress.actuator_response_s!,
    robustness_margin: r.robustnessMargin,
    through_tide: r.throughTide ?? false,
  };
}

/** The answer's through-the-tide line: when the run started and the policy switches. */
export function tideText(t: { start_utc: string; start_phase_deg: number; start_window: string; switches: number; switch_times_s: number[]; switched: string[][] } | null | undefined): string {
  if (!t) return "";
  const pairs = t.switched.map(([a, b]) => `${a} → ${b}`).join(", ");
  const times = t.switch_times_s.map((s) => `${s} s`).join(", ");
  return `Through the tide from ${t.start_utc} (phase ${t.start_phase_deg.toFixed(1)}°, window ${t.start_window}): ${t.switches} policy switch${t.switches === 1 ? "" : "es"}${t.switches ? ` (${pairs}) at ${times}` : ""}.`;
}

/** The request's fields a server sentence may name (its message then lands next to them). */
export const SIMULATION_FIELDS: readonly string[] = ["launch", "counts", "duration_s", "window", ...STRESS_FIELDS.map((f) => f.name)];

/** Run a simulation on the server; rejects with an ApiError in the server's words. */
export function postSimulation(api: Api, missionId: number, body: SimulationBody, signal?: AbortSignal) {
  return unwrap(api.POST("/api/v1/missions/{mission_id}/simulations", { params: { path: { mission_id: missionId } }, body, signal }), SIMULATION_FIELDS);
}

export type SimulationResult = Awaited<ReturnType<typeof postSimulation>>;
