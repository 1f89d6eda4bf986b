/** Current and heading arrows as short polylines (drawn by Leaflet on its canvas renderer). */
import { offsetM, type LatLngTuple, type Position } from "./geo";

/** Bearing in degrees clockwise from north of an east/north vector (u, v). */
export function bearingDeg(u: number, v: number): number {
  const b = (Math.atan2(u, v) * 180) / Math.PI;
  return (b + 360) % 360;
}

/** Compass name of a bearing, 8 points. */
export function compass(bearing: number): string {
  const names = ["N", "NE", "E", "SE", "S", "SW", "W", "NW"];
  return names[Math.round((((bearing % 360) + 360) % 360) / 45) % 8]!;
}

export interface ArrowStyle {
  /** length in metres of an arrow at `refSpeed` */
  lengthM: number;
  refSpeed: number;
  /** shortest arrow drawn, metres (so slow water still shows a direction) */
  minLengthM?: number;
  /** head length as a fraction of the arrow */
  head?: number;
}

/** The arrow at `at` (lon/lat) for vector (u, v) as Leaflet polylines: shaft and head, centred
 * on the point. Returns [] for a zero or non-finite vector. */
export function arrowLines(at: Position, u: number, v: number, style: ArrowStyle): LatLngTuple[][] {
  const speed = Math.hypot(u, v);
  if (!Number.isFinite(speed) || speed === 0) return [];
  const len = Math.max(style.minLengthM ?? 0, (style.lengthM * speed) / style.refSpeed);
  const ex = u / speed, ny = v / speed;
  const half = len / 2;
  const tail = offsetM(at, -ex * half, -ny * half);
  const tip = offsetM(at, ex * half, ny * half);
  const h = len * (style.head ?? 0.35);
  const cos = Math.cos(Math.PI / 7), sin = Math.sin(Math.PI / 7);
  // the two barbs: the reversed direction rotated by ±25.7°
  const bx1 = -ex * cos + ny * sin, by1 = -ny * cos - ex * sin;
  const bx2 = -ex * cos - ny * sin, by2 = -ny * cos + ex * sin;
  const left = offsetM(tip, bx1 * h, by1 * h);
  const right = offsetM(tip, bx2 * h, by2 * h);
  const ll = (p: Position): LatLngTuple => [p[1], p[0]];
  return [[ll(tail), ll(tip)], [ll(left), ll(tip), ll(right)]];
}
