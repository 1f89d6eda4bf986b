/** The regions on the planner map: always shown with their labels; editable with Geoman
 * (draw, edit vertices, move, delete, snapping on) in the Regions step; coloured by role
 * (shore red, centre green) in the Paths step. Unsaved edits are kept here until saved. */
import { L, type MissionMap } from "../map";
import type { ViewContext } from "../context";
import type { PlannerData, RegionCollection, RegionFeature } from "./store";
import { nextLabel, regionColor } from "./regionsModel";
import { textNode } from "../ui/dom";

export type RegionsMode = "edit" | "labels" | "quiet";
type Role = "shore" | "center" | null;

type RegionLayer = L.Polygon & { dnLabel?: string; dnProps?: Record<string, unknown> };

export interface RegionsLayer {
  setMode(mode: RegionsMode): void;
  /** the regions as drawn now (saved or not) */
  collection(): RegionCollection;
  labels(): string[];
  dirty(): boolean;
  /** count what is drawn as unsaved (e.g. after a file import) */
  markDirty(): void;
  /** replace what is drawn by the server's copy (after load or save) */
  reset(fc: RegionCollection): void;
  rename(from: string, to: string): void;
  remove(label: string): void;
  focus(label: string): void;
  setRoles(roles: Map<string, Role>): void;
  onChange(fn: () => void): () => void;
  destroy(): void;
}


export function regionsLayer(env: { map: MissionMap; data: PlannerData; ctx: ViewContext }): RegionsLayer {
  const { map } = env;
  const lmap = map.map;
  const group = L.featureGroup([], { pane: "regions" } as L.LayerOptions).addTo(lmap);
  const listeners = new Set<() => void>();
  let mode: RegionsMode = "quiet";
  let roles = new Map<string, Role>();
  let isDirty = false;
  const changed = (dirty = true) => {
    if (dirty) isDirty = true;
    restyle();
    listeners.forEach((f) => f());
  };

  const layers = (): RegionLayer[] => group.getLayers() as RegionLayer[];
  const labelsNow = () => layers().map((l) => l.dnLabel ?? "");

  const style = (l: RegionLayer, i: number): L.PathOptions => {
    const role = roles.get(l.dnLabel ?? "") ?? null;
    if (mode === "labels") {
      if (role === "shore") return { color: "#b3261e", weight: 2, opacity: 1, dashArray: "", fillColor: "#e4572e", fillOpacity: 0.45 };
      if (role === "center") return { color: "#1e7d32", weight: 2, opacity: 1, dashArray: "", fillColor: "#43aa4b", fillOpacity: 0.45 };
      return { color: "#555", weight: 1, opacity: 1, dashArray: "3 3", fillColor: "#999", fillOpacity: 0.08 };
    }
    const c = regionColor(i);
    // every style names every property: Leaflet's setStyle merges, so a dash would linger
    return mode === "edit" ? { color: c, weight: 2, opacity: 1, dashArray: "", fillColor: c, fillOpacity: 0.3 } : { color: c, weight: 1, opacity: 0.7, dashArray: "", fillColor: c, fillOpacity: 0.05 };
  };

  const restyle = () => {
    layers().forEach((l, i) => {
      l.setStyle(style(l, i));
      const tip = l.getTooltip();
      const text = l.dnLabel ?? "?";
      if (tip) tip.setContent(textNode(text));
      else l.bindTooltip(textNode(text), { permanent: true, direction: "center", className: "dn-region-label", interactive: false });
      l.openTooltip();
    });
  };

  const watchLayer = (l: RegionLayer) => {
    l.on("pm:edit pm:dragend pm:rotateend pm:cut", () => changed());
    l.on("pm:remove", () => {
      group.removeLayer(l);
      changed();
    });
  };

  const addFeature = (f: RegionFeature) => {
    const gj = L.geoJSON(f as GeoJSON.Feature, { pane: "regions", snapIgnore: false } as L.GeoJSONOptions);
    for (const l of gj.getLayers() as RegionLayer[]) {
      l.dnLabel = f.properties.label;
      l.dnProps = { ...f.properties };
      (l.options as Record<string, unknown>).pane = "regions";
      group.addLayer(l);
      watchLayer(l);
    }
  };

  // Geoman: toolbar only in edit mode; every new shape joins the group with the next label
  lmap.pm.setGlobalOptions({ snappable: true, snapDistance: 18, allowSelfIntersection: false, layerGroup: group, panes: { polygonPane: "regions", vertexPane: "markerPane", markerPane: "markerPane" } } as never);
  const onCreate = (e: { layer: L.Layer; shape: string }) => {
    if (!(e.layer instanceof L.Polygon)) {
      e.layer.remove();
      return;
    }
    const l = e.layer as RegionLayer;
    if (!group.hasLayer(l)) group.addLayer(l);
    l.dnLabel = nextLabel(labelsNow().filter((x, i) => x && layers()[i] !== l));
    l.dnProps = { label: l.dnLabel };
    watchLayer(l);
    changed();
  };
  lmap.on("pm:create", onCreate as never);

  const setControls = (on: boolean) => {
    if (on) {
      lmap.pm.addControls({
        position: "topleft",
        drawMarker: false,
        drawCircleMarker: false,
        drawPolyline: false,
        drawCircle: false,
        drawText: false,
        drawRectangle: true,
        drawPolygon: true,
        editMode: true,
        dragMode: true,
        cutPolygon: false,
        removalMode: true,
        rotateMode: false,
      });
    } else {
      lmap.pm.disableDraw();
      if (lmap.pm.globalEditModeEnabled()) lmap.pm.disableGlobalEditMode();
      if (lmap.pm.globalDragModeEnabled()) lmap.pm.disableGlobalDragMode();
      if (lmap.pm.globalRemovalModeEnabled()) lmap.pm.disableGlobalRemovalMode();
      lmap.pm.removeControls();
    }
  };

  const unwatch = env.data.watch("regions", (fc) => {
    if (!isDirty) api.reset(fc);
  });

  const api: RegionsLayer = {
    setMode(m) {
      mode = m;
      setControls(m === "edit");
      restyle();
    },
    collection() {
      return {
        type: "FeatureCollection",
        features: layers().map((l) => {
          const g = l.toGeoJSON(7) as GeoJSON.Feature<GeoJSON.Polygon | GeoJSON.MultiPolygon>;
          return { type: "Feature", properties: { ...(l.dnProps ?? {}), label: l.dnLabel ?? "" }, geometry: { type: g.geometry.type, coordinates: g.geometry.coordinates } };
        }),
      };
    },
    labels: labelsNow,
    dirty: () => isDirty,
    markDirty: () => changed(),
    reset(fc) {
      group.clearLayers();
      for (const f of fc.features) addFeature(f);
      isDirty = false;
      changed(false);
    },
    rename(from, to) {
      for (const l of layers()) if (l.dnLabel === from) l.dnLabel = to;
      changed();
    },
    remove(label) {
      for (const l of layers()) if (l.dnLabel === label) group.removeLayer(l);
      changed();
    },
    focus(label) {
      const l = layers().find((x) => x.dnLabel === label);
      if (l) lmap.fitBounds(l.getBounds(), { padding: [40, 40], maxZoom: 18, animate: false });
    },
    setRoles(r) {
      roles = r;
      restyle();
    },
    onChange(fn) {
      listeners.add(fn);
      return () => listeners.delete(fn);
    },
    destroy() {
      unwatch();
      lmap.off("pm:create", onCreate as never);
      setControls(false);
      group.remove();
    },
  };
  return api;
}
