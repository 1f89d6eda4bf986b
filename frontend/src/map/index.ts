/** The shared Leaflet map of the planner and the dashboard.
 *
 * It renders what it is given and fetches nothing: a base layer from the config's tile URL when
 * set, otherwise no tiles at all and a deliberate plain look (land-coloured canvas, the
 * mission's water filled, the modelled reach dashed); a metric scale bar; a live cursor
 * coordinate readout; fit-to-mission. Layers go into named panes so their stacking order is
 * the same in every view. */
import L from "leaflet";
import "leaflet/dist/leaflet.css";
import { boundsOf, formatLatLon } from "./geo";
import { COLORS } from "./colors";

export { COLORS } from "./colors";

export { boundsOf, formatLatLon } from "./geo";

/** Panes from bottom to top (Leaflet's overlayPane is 400, markerPane 600). */
export const PANES = {
  water: 300,
  raster: 350,
  flow: 380,
  regions: 410,
  contours: 430,
  arrows: 440,
  tracks: 460,
  drifters: 620,
} as const;
export type PaneName = keyof typeof PANES;


/** Options for overlay layers that Geoman (the planner's drawing tool) must neither edit nor
 * snap to: spread into every overlay's options. */
export const OVERLAY = { pmIgnore: true, snapIgnore: true } as const;

export interface MissionMapOptions {
  tileUrl?: string | null;
  tileAttribution?: string | null;
  /** show the cursor coordinates readout (default true) */
  coordinates?: boolean;
}

export interface MissionOutline {
  water: unknown;
  reach?: unknown;
}

export class MissionMap {
  readonly map: L.Map;
  readonly renderer: L.Canvas;
  readonly hasTiles: boolean;
  private waterLayer: L.GeoJSON | null = null;
  private mission: MissionOutline | null = null;

  constructor(readonly el: HTMLElement, options: MissionMapOptions = {}) {
    el.classList.add("dn-map");
    this.hasTiles = Boolean(options.tileUrl);
    el.classList.toggle("dn-map--plain", !this.hasTiles);
    this.map = L.map(el, {
      zoomControl: true,
      attributionControl: this.hasTiles,
      preferCanvas: false,
      zoomSnap: 0.25,
      maxZoom: 22,
      minZoom: 3,
    }).setView([38.24, -121.52], 15);
    for (const [name, z] of Object.entries(PANES)) {
      const pane = this.map.createPane(name);
      pane.style.zIndex = String(z);
    }
    this.renderer = L.canvas({ padding: 0.3, pane: "arrows" });
    if (options.tileUrl) {
      L.tileLayer(options.tileUrl, {
        maxZoom: 22,
        maxNativeZoom: 19,
        attribution: options.tileAttribution ?? "",
      }).addTo(this.map);
    }
    L.control.scale({ metric: true, imperial: false, position: "bottomleft", maxWidth: 160 }).addTo(this.map);
    if (options.coordinates !== false) this.addCoordinates();
  }

  private addCoordinates(): void {
    const Readout = L.Control.extend({
      onAdd: () => {
        const div = L.DomUtil.create("div", "dn-coords");
        div.setAttribute("aria-live", "off");
        div.setAttribute("data-testid", "cursor-coords");
        div.textContent = "move the pointer over the map";
        this.map.on("mousemove", (e: L.LeafletMouseEvent) => {
          div.textContent = formatLatLon(e.latlng.lat, e.latlng.lng);
        });
        this.map.on("mouseout", () => {
          div.textContent = "move the pointer over the map";
        });
        return div;
      },
    });
    new Readout({ position: "bottomright" }).addTo(this.map);
  }

  /** Draw the mission's water (filled when there are no tiles) and its modelled reach. */
  showMission(mission: MissionOutline): void {
    this.mission = mission;
    this.waterLayer?.remove();
    const layers: L.Layer[] = [];
    const water = L.geoJSON(mission.water as GeoJSON.GeoJsonObject, {
      pane: "water",
      interactive: false,
      // Geoman (planner): not editable, but new regions snap to the banks
      pmIgnore: true,
      snapIgnore: false,
      style: {
        color: COLORS.waterEdge,
        weight: 1.2,
        fillColor: COLORS.water,
        fillOpacity: this.hasTiles ? 0.25 : 1,
      },
    } as L.GeoJSONOptions);
    layers.push(water);
    if (mission.reach) {
      layers.push(
        L.geoJSON(mission.reach as GeoJSON.GeoJsonObject, {
          pane: "water",
          interactive: false,
          pmIgnore: true,
          snapIgnore: false,
          style: { color: COLORS.reach, weight: 1, dashArray: "4 4", fill: false },
        } as L.GeoJSONOptions),
      );
    }
    this.waterLayer = L.geoJSON(undefined, { pane: "water", pmIgnore: true } as L.GeoJSONOptions);
    for (const l of layers) this.waterLayer.addLayer(l);
    this.waterLayer.addTo(this.map);
  }

  /** Fit the view to the mission (water and reach), or to `extra` GeoJSON if given. */
  fitMission(...extra: unknown[]): void {
    const b = boundsOf(...(extra.length ? extra : [this.mission?.water, this.mission?.reach]));
    if (b) this.map.fitBounds(b, { padding: [16, 16], animate: false });
  }

  /** Leaflet's size is read once; call after the container changes size. */
  invalidate(): void {
    this.map.invalidateSize({ animate: false });
  }

  destroy(): void {
    this.map.remove();
    this.el.classList.remove("dn-map", "dn-map--plain");
  }
}

/** A map in `el` for a view; the planner and the dashboard both use this. */
export function createMissionMap(el: HTMLElement, options: MissionMapOptions = {}): MissionMap {
  return new MissionMap(el, options);
}

export { L };
