/** Leaflet layers built from API data: flow/heading arrows, legends. Pure geometry lives in
 * arrows.ts / colors.ts; this file only turns it into Leaflet objects and DOM. */
import L from "leaflet";
import { arrowLines } from "./arrows";
import { niceTicks, rgbCss, viridisGradient, viridisRgb } from "./colors";
import { OVERLAY } from "./index";

export interface ArrowPoint {
  lon: number;
  lat: number;
  u: number;
  v: number;
}

/** Arrows as canvas polylines, coloured by speed on the viridis scale (0…vmax). */
export function arrowsLayer(points: readonly ArrowPoint[], opts: { spacingM: number; vmax: number; renderer: L.Renderer; pane?: string; color?: string; weight?: number }): L.LayerGroup {
  const group = L.layerGroup([], { pane: opts.pane ?? "arrows" });
  const vmax = opts.vmax > 0 ? opts.vmax : 1;
  for (const p of points) {
    const lines = arrowLines([p.lon, p.lat], p.u, p.v, { lengthM: opts.spacingM * 0.9, refSpeed: vmax, minLengthM: opts.spacingM * 0.25 });
    if (!lines.length) continue;
    const color = opts.color ?? rgbCss(viridisRgb(Math.hypot(p.u, p.v), vmax));
    group.addLayer(L.polyline(lines, { ...OVERLAY, renderer: opts.renderer, pane: opts.pane ?? "arrows", color, weight: opts.weight ?? 1.6, opacity: 0.95, interactive: false } as L.PolylineOptions));
  }
  return group;
}

/** A horizontal colour bar with ticks: `title`, 0…vmax in `unit`. */
export function colorLegend(title: string, vmax: number, unit: string, format: (v: number) => string = (v) => String(v)): HTMLElement {
  const el = document.createElement("div");
  el.className = "dn-card dn-colorbar";
  el.setAttribute("role", "img");
  el.setAttribute("aria-label", `${title}: colour scale from 0 to ${format(vmax)} ${unit}`);
  const t = document.createElement("div");
  t.className = "dn-legend-title";
  t.textContent = `${title} (${unit})`;
  const bar = document.createElement("div");
  bar.className = "dn-legend-bar";
  bar.style.background = viridisGradient();
  const ticks = document.createElement("div");
  ticks.className = "dn-legend-ticks";
  for (const v of niceTicks(0, vmax, 5)) {
    const s = document.createElement("span");
    s.style.left = `${(v / vmax) * 100}%`;
    s.textContent = format(v);
    ticks.append(s);
  }
  el.append(t, bar, ticks);
  return el;
}
