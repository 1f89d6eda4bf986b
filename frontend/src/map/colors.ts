/** Colour scales that match the server's preview PNGs (app/core/preview.py), and legend ticks. */

/** The map's fixed colours (planner and dashboard). */
export const COLORS = {
  land: "#e8e4da",
  water: "#bcd5e6",
  waterEdge: "#6f9dbd",
  reach: "#8a8171",
  danger: "#d62828",
  target: "#2a9d3f",
  drift: "#1f5fa8",
  actuate: "#f07f13",
} as const;


/** The nine viridis stops the server renders `V_shore`, `V_center` and flow speed with. */
export const VIRIDIS: readonly (readonly [number, number, number])[] = [
  [0x44, 0x01, 0x54],
  [0x47, 0x2d, 0x7b],
  [0x3b, 0x52, 0x8b],
  [0x2c, 0x72, 0x8e],
  [0x21, 0x90, 0x8c],
  [0x27, 0xad, 0x81],
  [0x5d, 0xc8, 0x63],
  [0xaa, 0xdc, 0x32],
  [0xfd, 0xe7, 0x25],
];

/** `x` rounded to the nearest integer, halves to the even one, as numpy's `rint` does. */
function roundHalfEven(x: number): number {
  const r = Math.round(x);
  return Math.abs(x % 1) === 0.5 && r % 2 !== 0 ? r - 1 : r;
}

/** The colour of `value` on a 0…vmax viridis scale, as the server computes it (clipped,
 * linear between stops, rounded half to even). */
export function viridisRgb(value: number, vmax: number): [number, number, number] {
  const last = VIRIDIS.length - 1;
  const t = vmax > 0 && Number.isFinite(value) ? Math.min(Math.max(value / vmax, 0), 1) : 0;
  const pos = t * last;
  const below = Math.min(Math.floor(pos), last - 1);
  const f = pos - below;
  const a = VIRIDIS[below]!;
  const b = VIRIDIS[below + 1]!;
  return [0, 1, 2].map((k) => roundHalfEven(a[k]! * (1 - f) + b[k]! * f)) as [number, number, number];
}

export function rgbCss([r, g, b]: readonly number[]): string {
  return `rgb(${r}, ${g}, ${b})`;
}

/** A CSS linear-gradient of the scale, left (0) to right (vmax). */
export function viridisGradient(direction = "to right"): string {
  const stops = VIRIDIS.map((c, i) => `${rgbCss(c)} ${((i / (VIRIDIS.length - 1)) * 100).toFixed(1)}%`);
  return `linear-gradient(${direction}, ${stops.join(", ")})`;
}

/** "Nice" tick values inside [min, max] (steps of 1, 2 or 5 × 10^k), about `count` of them. */
export function niceTicks(min: number, max: number, count = 5): number[] {
  if (!Number.isFinite(min) || !Number.isFinite(max) || count < 1) return [];
  if (max < min) [min, max] = [max, min];
  if (max === min) return [min];
  // d3's tickIncrement: the 1-2-5 step nearest (geometrically) to range / count
  const raw = (max - min) / count;
  const mag = 10 ** Math.floor(Math.log10(raw));
  const err = raw / mag;
  const step = (err >= Math.sqrt(50) ? 10 : err >= Math.sqrt(10) ? 5 : err >= Math.sqrt(2) ? 2 : 1) * mag;
  const ticks: number[] = [];
  const first = Math.ceil(min / step - 1e-9) * step;
  for (let v = first; v <= max + step * 1e-9; v += step) ticks.push(Number(v.toPrecision(12)));
  return ticks;
}

/** Seconds as an operator reads them: "45 s", "5 min", "2 min 30 s", "1 h 5 min". */
export function formatDuration(seconds: number): string {
  if (!Number.isFinite(seconds)) return seconds > 0 ? "unreachable" : "—";
  const s = Math.round(seconds);
  if (Math.abs(s) < 60) return `${s} s`;
  if (Math.abs(s) < 3600) {
    const m = Math.trunc(s / 60);
    const r = Math.abs(s % 60);
    return r ? `${m} min ${r} s` : `${m} min`;
  }
  const h = Math.trunc(s / 3600);
  const m = Math.abs(Math.round((s % 3600) / 60));
  return m ? `${h} h ${m} min` : `${h} h`;
}
