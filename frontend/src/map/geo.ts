/** Small geometry helpers on GeoJSON in lon/lat (no Leaflet here, so they are unit-tested). */

export type Position = [number, number]; // [lon, lat]
export type LatLngTuple = [number, number]; // [lat, lon]
export type Bounds = [LatLngTuple, LatLngTuple]; // [[south, west], [north, east]]

const EARTH_RADIUS_M = 6371008.8;

type Geo = { type?: string; [k: string]: unknown };

/** Every [lon, lat] position in a Geometry, Feature or FeatureCollection. */
export function positionsOf(geo: unknown): Position[] {
  const out: Position[] = [];
  const walk = (coords: unknown): void => {
    if (!Array.isArray(coords)) return;
    if (coords.length >= 2 && typeof coords[0] === "number" && typeof coords[1] === "number") {
      out.push([coords[0], coords[1]]);
      return;
    }
    for (const c of coords) walk(c);
  };
  const visit = (g: unknown): void => {
    if (typeof g !== "object" || g === null) return;
    const o = g as Geo;
    if (o.type === "FeatureCollection" && Array.isArray(o.features)) o.features.forEach(visit);
    else if (o.type === "Feature") visit(o.geometry);
    else if (o.type === "GeometryCollection" && Array.isArray(o.geometries)) o.geometries.forEach(visit);
    else walk(o.coordinates);
  };
  visit(geo);
  return out;
}

/** Leaflet-order bounds of anything GeoJSON, or null when it holds no positions. */
export function boundsOf(...geos: unknown[]): Bounds | null {
  let s = Infinity, w = Infinity, n = -Infinity, e = -Infinity;
  for (const g of geos) {
    for (const [lon, lat] of positionsOf(g)) {
      if (!Number.isFinite(lon) || !Number.isFinite(lat)) continue;
      s = Math.min(s, lat); n = Math.max(n, lat);
      w = Math.min(w, lon); e = Math.max(e, lon);
    }
  }
  return Number.isFinite(s) ? [[s, w], [n, e]] : null;
}

/** Great-circle distance in metres (haversine). */
export function distanceM(a: Position, b: Position): number {
  const rad = Math.PI / 180;
  const dLat = (b[1] - a[1]) * rad;
  const dLon = (b[0] - a[0]) * rad;
  const h = Math.sin(dLat / 2) ** 2 + Math.cos(a[1] * rad) * Math.cos(b[1] * rad) * Math.sin(dLon / 2) ** 2;
  return 2 * EARTH_RADIUS_M * Math.asin(Math.min(1, Math.sqrt(h)));
}

/** Move `east`/`north` metres from a point (local tangent plane; fine over a few km). */
export function offsetM([lon, lat]: Position, east: number, north: number): Position {
  const rad = Math.PI / 180;
  const dLat = north / EARTH_RADIUS_M / rad;
  const dLon = east / (EARTH_RADIUS_M * Math.cos(lat * rad)) / rad;
  return [lon + dLon, lat + dLat];
}

/** Coordinates as a readout: "38.24012° N  121.52034° W". */
export function formatLatLon(lat: number, lon: number, digits = 5): string {
  const ns = lat >= 0 ? "N" : "S";
  const ew = lon >= 0 ? "E" : "W";
  return `${Math.abs(lat).toFixed(digits)}° ${ns}  ${Math.abs(lon).toFixed(digits)}° ${ew}`;
}

/** Ray-casting point-in-ring test ([lon, lat] ring, closed or not). */
export function inRing([x, y]: Position, ring: readonly Position[]): boolean {
  let inside = false;
  for (let i = 0, j = ring.length - 1; i < ring.length; j = i++) {
    const [xi, yi] = ring[i]!;
    const [xj, yj] = ring[j]!;
    if (yi > y !== yj > y && x < ((xj - xi) * (y - yi)) / (yj - yi) + xi) inside = !inside;
  }
  return inside;
}

/** Signed area of a [lon, lat] ring in square degrees (positive: counter-clockwise). */
export function ringArea(ring: readonly Position[]): number {
  let a = 0;
  for (let i = 0, j = ring.length - 1; i < ring.length; j = i++) {
    a += (ring[j]![0] - ring[i]![0]) * (ring[j]![1] + ring[i]![1]);
  }
  return a / 2;
}

/** `n` points evenly spaced on the segment a→b, ends included (n ≥ 1; one point: the middle). */
export function pointsAlong(a: Position, b: Position, n: number): Position[] {
  if (n <= 0) return [];
  if (n === 1) return [[(a[0] + b[0]) / 2, (a[1] + b[1]) / 2]];
  return Array.from({ length: n }, (_, i) => {
    const t = i / (n - 1);
    return [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t] as Position;
  });
}

/** Whether a [lon, lat] point is inside a GeoJSON Polygon/MultiPolygon (holes excluded), or
 * a Feature / FeatureCollection of them. */
export function inGeometry(p: Position, geo: unknown): boolean {
  const o = geo as { type?: string; geometry?: unknown; features?: unknown[]; coordinates?: unknown };
  if (!o || typeof o !== "object") return false;
  if (o.type === "Feature") return inGeometry(p, o.geometry);
  if (o.type === "FeatureCollection") return (o.features ?? []).some((f) => inGeometry(p, f));
  const polys = o.type === "Polygon" ? [o.coordinates as Position[][]] : o.type === "MultiPolygon" ? (o.coordinates as Position[][][]) : [];
  return polys.some((rings) => rings.length > 0 && inRing(p, rings[0]!) && !rings.slice(1).some((hole) => inRing(p, hole)));
}
