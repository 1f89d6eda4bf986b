/** Pure helpers for region labelling and GeoJSON import/export. */
import type { RegionCollection, RegionFeature } from "./store";

/** The next free "R<n>" label: one above the highest R-number in use. */
export function nextLabel(labels: Iterable<string>): string {
  let max = 0;
  for (const l of labels) {
    const m = /^R(\d+)$/i.exec(l.trim());
    if (m) max = Math.max(max, Number(m[1]));
  }
  return `R${max + 1}`;
}

/** Problems with a set of labels: empty, too long, control characters, duplicates. Returns
 * label → message for each offending entry (by index). */
export function labelProblems(labels: readonly string[]): Map<number, string> {
  const out = new Map<number, string>();
  const seen = new Map<string, number>();
  labels.forEach((raw, i) => {
    const l = raw.trim();
    if (!l) out.set(i, "Give the region a label, e.g. R7.");
    else if (l.length > 64) out.set(i, "At most 64 characters.");
    else if (/[\x00-\x1f\x7f]/.test(l)) out.set(i, "No control characters.");
    else if (seen.has(l)) {
      out.set(i, `${l} is used twice; labels must be unique.`);
      out.set(seen.get(l)!, `${l} is used twice; labels must be unique.`);
    } else seen.set(l, i);
  });
  return out;
}

/** Read a user's GeoJSON file as region features: Polygon/MultiPolygon features (or bare
 * geometries) get `properties.label`, taken from label or name, else the next R-number. */
export function regionsFromGeoJSON(text: string, existing: readonly string[] = []): RegionCollection {
  let doc: unknown;
  try {
    doc = JSON.parse(text);
  } catch {
    throw new Error("That file is not JSON; choose a .geojson or .json file.");
  }
  const features: unknown[] = [];
  const o = doc as { type?: string; features?: unknown[]; geometries?: unknown[] };
  if (o?.type === "FeatureCollection" && Array.isArray(o.features)) features.push(...o.features);
  else if (o?.type === "Feature") features.push(o);
  else if (o?.type === "Polygon" || o?.type === "MultiPolygon") features.push({ type: "Feature", properties: {}, geometry: o });
  else if (o?.type === "GeometryCollection" && Array.isArray(o.geometries)) features.push(...o.geometries.map((g) => ({ type: "Feature", properties: {}, geometry: g })));
  else throw new Error("Expected a GeoJSON FeatureCollection, Feature or Polygon.");
  const labels = [...existing];
  const out: RegionFeature[] = [];
  for (const f of features as { geometry?: { type?: string; coordinates?: unknown }; properties?: Record<string, unknown> }[]) {
    const g = f?.geometry;
    if (!g || (g.type !== "Polygon" && g.type !== "MultiPolygon")) continue;
    const props = { ...(f.properties ?? {}) };
    let label = typeof props.label === "string" && props.label.trim() ? props.label.trim() : typeof props.name === "string" && props.name.trim() ? props.name.trim() : "";
    if (!label || labels.includes(label)) label = nextLabel(labels);
    labels.push(label);
    out.push({ type: "Feature", properties: { ...props, label }, geometry: { type: g.type, coordinates: g.coordinates } });
  }
  if (!out.length) throw new Error("The file holds no Polygon or MultiPolygon features.");
  return { type: "FeatureCollection", features: out };
}

function esc(s: string): string {
  return s.replace(/[<>&"']/g, (c) => ({ "<": "&lt;", ">": "&gt;", "&": "&amp;", '"': "&quot;", "'": "&apos;" })[c]!);
}

/** KML 2.2 of the regions: one Placemark per region, name = label, (Multi)Polygon geometry. */
export function regionsToKml(fc: RegionCollection, docName = "driftnav regions"): string {
  const ring = (r: number[][]) => `<LinearRing><coordinates>${r.map(([x, y]) => `${x},${y}`).join(" ")}</coordinates></LinearRing>`;
  const poly = (rings: number[][][]) =>
    `<Polygon><outerBoundaryIs>${ring(rings[0] ?? [])}</outerBoundaryIs>${rings.slice(1).map((r) => `<innerBoundaryIs>${ring(r)}</innerBoundaryIs>`).join("")}</Polygon>`;
  const marks = fc.features.map((f) => {
    const g = f.geometry;
    const geom = g.type === "Polygon" ? poly(g.coordinates as number[][][]) : `<MultiGeometry>${(g.coordinates as number[][][][]).map(poly).join("")}</MultiGeometry>`;
    return `<Placemark><name>${esc(f.properties.label)}</name>${geom}</Placemark>`;
  });
  return `<?xml version="1.0" encoding="UTF-8"?>\n<kml xmlns="http://www.opengis.net/kml/2.2"><Document><name>${esc(docName)}</name>\n${marks.join("\n")}\n</Document></kml>\n`;
}

/** Which region an error sentence from the server is about: "feature 3" (0-based index) or
 * "region 'R7'". */
export function regionInError(message: string, labels: readonly string[]): string | null {
  const byIndex = /feature (\d+)/.exec(message);
  if (byIndex) return labels[Number(byIndex[1])] ?? null;
  const byLabel = /region(?:\(s\))? \[?'([^']+)'/.exec(message);
  if (byLabel && labels.includes(byLabel[1]!)) return byLabel[1]!;
  return null;
}

/** A stable colour per label index (categorical, readable over the water blue). */
export const REGION_PALETTE = ["#7b3294", "#c2a5cf", "#e66101", "#5e3c99", "#b2abd2", "#fdb863", "#008837", "#a6dba0", "#ca0020", "#0571b0"];
export function regionColor(index: number): string {
  return REGION_PALETTE[((index % REGION_PALETTE.length) + REGION_PALETTE.length) % REGION_PALETTE.length]!;
}
