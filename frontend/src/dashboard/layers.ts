/** The dashboard's map layers: a marker per drifter (an arrow turned to its heading, coloured
 * by controller mode, labelled with the age of its last fix), its track with drift and actuated
 * legs styled apart, and the danger/target contours of the policies the drifters run. */
import { COLORS, L, OVERLAY, type MissionMap } from "../map";
import { formatAge, freshness, type Freshness } from "./format";
import type { DrifterState, Fix, Mode } from "./model";
import { appendedSince, headingOf, TrackBuilder } from "./track";

const ARROW = '<svg viewBox="-12 -12 24 24" width="24" height="24" aria-hidden="true"><path class="dn-drifter-arrow" d="M0,-10 L7,8 L0,4 L-7,8 Z"/><circle class="dn-drifter-dot" r="5"/></svg>';

interface DrifterLayer {
  marker: L.Marker;
  track: L.LayerGroup;
  /** the track as last drawn (null: draw it again from the start) */
  drawnTrack: readonly Fix[] | null;
  drawnSelected: boolean;
  builder: TrackBuilder;
  /** the run being extended */
  open: L.Polyline | null;
  drawnAt: number;
}

const TRACK_REDRAW_MS = 1000;

export class FleetLayers {
  private readonly layers = new Map<number, DrifterLayer>();
  private readonly contours = new Map<number, L.GeoJSON>();
  private readonly trackRenderer: L.Canvas;
  private selected: number | null = null;
  private contoursKey = "";
  private labelsAlways = true;

  constructor(
    private readonly mm: MissionMap,
    private readonly onSelect: (id: number) => void,
  ) {
    this.trackRenderer = L.canvas({ pane: "tracks", padding: 0.2 });
  }

  /** Draw or update every drifter; `now` in ms for the ages. */
  sync(drifters: Iterable<DrifterState>, now: number, staleAfterS: number): void {
    const seen = new Set<number>();
    let count = 0;
    for (const d of drifters) {
      seen.add(d.id);
      count += 1;
      this.update(d, now, staleAfterS);
    }
    for (const [id, layer] of this.layers) {
      if (!seen.has(id)) {
        layer.marker.remove();
        layer.track.remove();
        this.layers.delete(id);
      }
    }
    const always = count <= 12;
    if (always !== this.labelsAlways) {
      this.labelsAlways = always;
      this.mm.el.classList.toggle("dn-fleet-many", !always);
    }
    if (always) this.declutter();
  }

  /** Hide labels that would overlap one already shown (the selected drifter's first). */
  private declutter(): void {
    const boxes: { x0: number; x1: number; y0: number; y1: number }[] = [];
    const entries = [...this.layers.entries()].sort(([a], [b]) => Number(b === this.selected) - Number(a === this.selected) || a - b);
    for (const [, layer] of entries) {
      const label = layer.marker.getElement()?.querySelector<HTMLElement>(".dn-drifter-label");
      if (!label) continue;
      const p = this.mm.map.latLngToContainerPoint(layer.marker.getLatLng());
      const width = (label.textContent?.length ?? 0) * 6.5 + 10;
      const box = { x0: p.x + 10, x1: p.x + 12 + width, y0: p.y - 9, y1: p.y + 9 };
      const hit = boxes.some((b) => box.x0 < b.x1 && b.x0 < box.x1 && box.y0 < b.y1 && b.y0 < box.y1);
      label.classList.toggle("dn-drifter-label--hidden", hit);
      if (!hit) boxes.push(box);
    }
  }

  private update(d: DrifterState, now: number, staleAfterS: number): void {
    let layer = this.layers.get(d.id);
    if (!d.last) {
      if (layer) {
        layer.marker.remove();
        layer.track.remove();
        this.layers.delete(d.id);
      }
      return;
    }
    const latlng = L.latLng(d.last.lat, d.last.lon);
    if (!layer) {
      const icon = L.divIcon({ className: "dn-drifter-icon", html: `<div class="dn-drifter" data-testid="drifter-marker">${ARROW}<span class="dn-drifter-label"></span></div>`, iconSize: [24, 24], iconAnchor: [12, 12] });
      const marker = L.marker(latlng, { ...OVERLAY, icon, pane: "drifters", keyboard: true, title: d.name, riseOnHover: true });
      marker.on("click", () => this.onSelect(d.id));
      marker.addTo(this.mm.map);
      layer = { marker, track: L.layerGroup().addTo(this.mm.map), drawnTrack: null, drawnSelected: false, builder: new TrackBuilder(), open: null, drawnAt: 0 };
      this.layers.set(d.id, layer);
    } else if (!layer.marker.getLatLng().equals(latlng, 0)) {
      layer.marker.setLatLng(latlng);
    }
    const el = layer.marker.getElement()?.querySelector<HTMLElement>(".dn-drifter");
    if (el) {
      const ageS = (now - d.last.tMs) / 1000;
      const fresh: Freshness = freshness(ageS, staleAfterS);
      const heading = headingOf(d.track);
      el.dataset.drifterId = String(d.id);
      el.dataset.name = d.name;
      el.dataset.mode = d.last.mode;
      el.dataset.freshness = fresh;
      el.dataset.lat = d.last.lat.toFixed(7);
      el.dataset.lon = d.last.lon.toFixed(7);
      el.dataset.heading = heading === null ? "" : heading.toFixed(1);
      el.classList.toggle("dn-drifter--selected", d.id === this.selected);
      el.classList.toggle("dn-drifter--still", heading === null);
      const svg = el.querySelector("svg");
      if (svg) svg.style.transform = heading === null ? "" : `rotate(${heading.toFixed(1)}deg)`;
      const label = el.querySelector<HTMLElement>(".dn-drifter-label");
      if (label) label.textContent = `${d.name} · ${formatAge(ageS)}`;
      layer.marker.options.title = `${d.name}: ${d.last.mode}, last fix ${formatAge(ageS)} ago`;
      layer.marker.getElement()?.setAttribute("title", layer.marker.options.title);
      layer.marker.setZIndexOffset(d.id === this.selected ? 1000 : 0);
    }
    // New fixes at the end of a track are drawn at most once a second (a canvas redraw covers
    // every track it crosses), the marker above moving on every fix; anything else (history
    // loaded, a late fix, a selection) is drawn at once.
    const isSelected = d.id === this.selected;
    if (layer.drawnTrack !== d.track || layer.drawnSelected !== isSelected) {
      const appended = layer.drawnSelected === isSelected ? appendedSince(d.track, layer.drawnTrack) : null;
      if (appended === null || now - layer.drawnAt >= TRACK_REDRAW_MS) this.drawTrack(layer, d, isSelected, now, appended);
    }
  }

  /** Draw the new part of a track (the whole track after a late fix, a trim or a change of
   * selection): each fix extends the open run or starts one, so a live update adds a point to
   * one polyline instead of rebuilding them all. */
  private drawTrack(layer: DrifterLayer, d: DrifterState, selected: boolean, now: number, appended: readonly Fix[] | null): void {
    let fixes = appended;
    if (fixes === null) {
      layer.track.clearLayers();
      layer.builder = new TrackBuilder();
      layer.open = null;
      fixes = d.track;
    }
    const dim = this.selected !== null && !selected;
    for (const f of fixes) {
      const step = layer.builder.push(f);
      if (step.extend && layer.open) layer.open.addLatLng(step.extend);
      if (step.start) layer.open = this.run(step.start, [f.lat, f.lon], selected, dim).addTo(layer.track);
    }
    layer.drawnTrack = d.track;
    layer.drawnSelected = selected;
    layer.drawnAt = now;
  }

  private run(mode: Mode, at: [number, number], selected: boolean, dim: boolean): L.Polyline {
    const actuate = mode === "actuate";
    return L.polyline([at], {
      ...OVERLAY,
      renderer: this.trackRenderer,
      interactive: false,
      color: actuate ? COLORS.actuate : COLORS.drift,
      weight: (actuate ? 3.5 : 2) + (selected ? 1 : 0),
      opacity: dim ? (actuate ? 0.7 : 0.5) : actuate ? 0.95 : 0.8,
      lineCap: "round",
    });
  }

  select(id: number | null): void {
    this.selected = id;
    for (const layer of this.layers.values()) layer.drawnTrack = null; // redraw: dimming changes
  }

  /** Show the contours of the policies in `wanted` (id → GeoJSON), highlighting `focus`. */
  showContours(wanted: Map<number, unknown>, focus: number | null): void {
    const key = `${[...wanted.keys()].sort((a, b) => a - b).join(",")}|${focus}`;
    if (key === this.contoursKey) return; // called every frame: restyle only on a change
    this.contoursKey = key;
    for (const [id, layer] of this.contours) {
      if (!wanted.has(id)) {
        layer.remove();
        this.contours.delete(id);
      }
    }
    for (const [id, geojson] of wanted) {
      let layer = this.contours.get(id);
      if (!layer) {
        layer = L.geoJSON(geojson as GeoJSON.GeoJsonObject, {
          ...OVERLAY,
          pane: "contours",
          interactive: false,
          filter: (f) => f.properties?.role === "danger" || f.properties?.role === "target",
        }).addTo(this.mm.map);
        this.contours.set(id, layer);
      }
      const faded = focus !== null && focus !== id;
      layer.setStyle((f) => ({
        color: f?.properties?.role === "danger" ? COLORS.danger : COLORS.target,
        weight: faded ? 1.2 : 2.2,
        opacity: faded ? 0.35 : 0.9,
        fill: false,
      }));
    }
  }

  /** Fit the view to every drifter's last fix; false when none has reported. */
  fitFleet(drifters: Iterable<DrifterState>): boolean {
    const points = [...drifters].flatMap((d) => (d.last ? [L.latLng(d.last.lat, d.last.lon)] : []));
    if (!points.length) return false;
    this.mm.map.fitBounds(L.latLngBounds(points), { padding: [40, 40], maxZoom: 17, animate: false });
    return true;
  }

  /** Bring a drifter into view (without changing the zoom) if it is off screen. */
  panTo(d: DrifterState): void {
    if (!d.last) return;
    const at = L.latLng(d.last.lat, d.last.lon);
    if (!this.mm.map.getBounds().pad(-0.05).contains(at)) this.mm.map.panTo(at, { animate: false });
  }
}
