/** Client-side checks that mirror the server's rules (app/core/spec.py, onboard.check_speeds,
 * the pydantic schemas), so a form can say what is wrong before it is sent. The server stays
 * the judge: its 422s are shown next to the same fields. */

export type Errors = Record<string, string>;

const CONTROL = /[\x00-\x1f\x7f]/;

export function parseNumber(text: string): number | null {
  const t = text.trim().replace(",", ".");
  if (t === "") return null;
  const n = Number(t);
  return Number.isFinite(n) ? n : NaN;
}

export function checkName(name: string, max: number, what = "name"): string | null {
  if (!name.trim()) return `Give a ${what}.`;
  if (name.length > max) return `At most ${max} characters.`;
  if (CONTROL.test(name)) return "No control characters (tabs, line breaks).";
  return null;
}

export interface MissionFields {
  name: string;
  title: string;
  resolution_m: string;
  padding_m: string;
  a_max: string;
  b_max: string;
  a_push: string;
  model_error: string;
  center_s: string;
  shore_s: string;
  /** ISO-8601 UTC instant of tidal phase 0° (peak ebb); absent: the UNIX epoch */
  tidal_epoch?: string;
}

export interface MissionValues {
  name: string;
  title: string;
  resolution_m: number;
  padding_m: number;
  a_max: number;
  b_max: number;
  a_push: number;
  model_error: number;
  center_s: number;
  shore_s: number;
  tidal_epoch: string;
}

export const EPOCH_ZERO = "1970-01-01T00:00:00Z";
const ISO_INSTANT = /^\d{4}-\d{2}-\d{2}T\d{2}:\d{2}(:\d{2}(\.\d+)?)?(Z|[+-]\d{2}:\d{2})$/;

/** The mission's tidal reference (schema TidalEpoch): an ISO-8601 instant with a UTC offset
 * ("Z" or ±hh:mm), as the server requires; null when it is one. */
export function checkEpoch(text: string): string | null {
  const t = text.trim();
  if (!t) return "Required: the UTC instant of tidal phase 0° (peak ebb), e.g. 2026-12-01T00:00:00Z.";
  if (t.length > 40) return "At most 40 characters.";
  if (!ISO_INSTANT.test(t) || Number.isNaN(Date.parse(t))) return "An ISO-8601 instant with its UTC offset, e.g. 2026-12-01T04:30:00Z or 2026-12-01T05:30:00+01:00.";
  return null;
}

/** Check a mission form; returns the values when valid, the per-field messages otherwise. */
export interface GridLimit {
  /** extent of the modelled reach, metres (the grid without its padding) */
  widthM: number;
  heightM: number;
  maxCells: number;
}

export function checkMission(f: MissionFields, { creating = true, limit = null as GridLimit | null } = {}): { values: MissionValues | null; errors: Errors } {
  const errors: Errors = {};
  if (creating) {
    const e = checkName(f.name, 64, "mission name");
    if (e) errors.name = e;
  }
  if (f.title.length > 200) errors.title = "At most 200 characters.";
  else if (CONTROL.test(f.title)) errors.title = "No control characters (tabs, line breaks).";
  const num = (key: Exclude<keyof MissionFields, "tidal_epoch">, rule: (n: number) => string | null): number => {
    const n = parseNumber(f[key]);
    if (n === null) errors[key] = "Required.";
    else if (Number.isNaN(n)) errors[key] = "Enter a number.";
    else {
      const e = rule(n);
      if (e) errors[key] = e;
    }
    return n ?? NaN;
  };
  const positive = (unit: string) => (n: number) => (n > 0 ? null : `Must be above 0 ${unit}.`);
  const resolution = num("resolution_m", (n) => (n > 0 ? (n < 0.5 ? "Below 0.5 m the grid would be enormous; use 0.5 m or more." : null) : "Must be above 0 m."));
  const padding = num("padding_m", (n) => (n >= 0 ? null : "Cannot be negative."));
  const a = num("a_max", positive("m/s"));
  const b = num("b_max", (n) => (n >= 0 ? null : "Cannot be negative."));
  const push = num("a_push", positive("m/s"));
  const delta = num("model_error", (n) => (n >= 0 ? null : "Cannot be negative."));
  const center = num("center_s", positive("s"));
  const shore = num("shore_s", positive("s"));
  const epoch = (f.tidal_epoch ?? EPOCH_ZERO).trim();
  const epochError = checkEpoch(epoch);
  if (epochError) errors.tidal_epoch = epochError;
  if (limit && !errors.resolution_m && !errors.padding_m) {
    const cells = estimateCells(limit.widthM, limit.heightM, resolution, padding);
    if (cells > limit.maxCells) {
      const coarser = resolution * Math.sqrt(cells / limit.maxCells);
      errors.resolution_m = `About ${cells.toLocaleString("en")} cells, more than the server's limit of ${limit.maxCells.toLocaleString("en")}; use about ${(Math.ceil(coarser * 100) / 100).toFixed(2)} m or coarser.`;
    }
  }
  if (!errors.a_max && !errors.b_max && !(b < a)) {
    errors.b_max = `b̄ (${b} m/s) must be below ā (${a} m/s): the drifter must outrun the disturbance to reach the centre.`;
  } else if (!errors.a_max && !errors.b_max && !errors.model_error && !(b + delta < a)) {
    errors.model_error = `b̄ + δ (${b} + ${delta} m/s) must be below ā (${a} m/s): the drifter must outrun the wind and the model's error to reach the centre.`;
  }
  if (Object.keys(errors).length) return { values: null, errors };
  return {
    values: { name: f.name.trim(), title: f.title.trim(), resolution_m: resolution, padding_m: padding, a_max: a, b_max: b, a_push: push, model_error: delta, center_s: center, shore_s: shore, tidal_epoch: epoch },
    errors,
  };
}

/** Rough grid size of a mission before the server computes it: bounding box in metres over
 * resolution (the server snaps to UTM; this is within a few cells). */
export function estimateCells(widthM: number, heightM: number, resolution: number, padding: number): number {
  if (!(resolution > 0)) return Infinity;
  const nx = Math.ceil((widthM + 2 * padding) / resolution) + 1;
  const ny = Math.ceil((heightM + 2 * padding) / resolution) + 1;
  return nx * ny;
}

export interface PathChoiceDraft {
  name: string;
  shore: string[];
  center: string[];
}

/** Mirror of check_path_choice: a name, at least one centre (target) region, known labels, and
 * no region both shore and centre. */
export function checkPathChoice(p: PathChoiceDraft, labels: readonly string[], otherNames: readonly string[] = []): Errors {
  const errors: Errors = {};
  const e = checkName(p.name, 32, "path choice name");
  if (e) errors.name = e;
  else if (otherNames.includes(p.name.trim())) errors.name = `A path choice named ${p.name.trim()} exists already.`;
  if (p.center.length === 0) errors.center = "Tick at least one centre (target) region.";
  const both = p.shore.filter((r) => p.center.includes(r));
  if (both.length) errors.center = `${both.join(", ")} cannot be both shore and centre.`;
  const unknown = [...p.shore, ...p.center].filter((r) => !labels.includes(r));
  if (unknown.length) errors.shore = `Unknown region(s): ${unknown.join(", ")}.`;
  return errors;
}

export interface SyntheticFields {
  discharge: string;
  tidal_amplitude: string;
  phase: string;
  depth: string;
}

/** The synthetic current's parameters (schema SyntheticFlow): discharge any sign (m³/s),
 * amplitude ≥ 0, phase in [0, 360) degrees of the M2 cycle (0 peak ebb), depth > 0. */
export function checkSynthetic(f: SyntheticFields): { values: { discharge: number; tidal_amplitude: number; phase: number; depth: number } | null; errors: Errors } {
  const errors: Errors = {};
  const get = (k: keyof SyntheticFields) => {
    const n = parseNumber(f[k]);
    if (n === null) errors[k] = "Required.";
    else if (Number.isNaN(n)) errors[k] = "Enter a number.";
    return n ?? NaN;
  };
  const discharge = get("discharge");
  const amp = get("tidal_amplitude");
  const phase = get("phase");
  const depth = get("depth");
  if (!errors.tidal_amplitude && amp < 0) errors.tidal_amplitude = "Cannot be negative.";
  if (!errors.phase && !(phase >= 0 && phase < 360)) errors.phase = "Degrees of the M2 cycle (0° peak ebb): at least 0, below 360.";
  if (!errors.depth && !(depth > 0)) errors.depth = "Must be above 0 m.";
  if (Object.keys(errors).length) return { values: null, errors };
  return { values: { discharge, tidal_amplitude: amp, phase, depth }, errors };
}

/** "HH:MM" (UTC) → seconds of day; null when not a time. */
export function parseTimeOfDay(text: string): number | null {
  const m = /^\s*(\d{1,2}):(\d{2})(?::(\d{2}))?\s*$/.exec(text);
  if (!m) return null;
  const h = Number(m[1]), min = Number(m[2]), s = Number(m[3] ?? 0);
  if (h > 24 || min > 59 || s > 59 || (h === 24 && (min || s))) return null;
  return h * 3600 + min * 60 + s;
}

export function formatTimeOfDay(seconds: number): string {
  const s = Math.round(((seconds % 86400) + 86400) % 86400);
  const hh = String(Math.floor(s / 3600)).padStart(2, "0");
  const mm = String(Math.floor((s % 3600) / 60)).padStart(2, "0");
  return `${hh}:${mm}`;
}
