/** Create a mission: parameters, and the river's water outline (imported GeoJSON or drawn). */
import { problemOf, unwrap, type Api, type Mission } from "../api/client";
import type { AppConfig } from "../api/config";
import type { Unmount } from "../context";
import { L, type MissionMap, type MissionMapOptions } from "../map";
import { boundsOf } from "../map/geo";
import { clear, h, statusLine } from "../ui/dom";
import { MISSION_FIELDS, missionForm } from "./missionForm";

export interface NewMissionEnv {
  api: Api;
  config: AppConfig;
  createMap(el: HTMLElement, options?: MissionMapOptions): MissionMap;
  notify(message: string, kind?: "info" | "error"): void;
  created(mission: Mission): void | Promise<void>;
}

/** The outline of a GeoJSON document: its first Polygon/MultiPolygon geometry. */
export function outlineFromGeoJSON(text: string): { type: "Polygon" | "MultiPolygon"; coordinates: unknown } {
  let doc: unknown;
  try {
    doc = JSON.parse(text);
  } catch {
    throw new Error("That file is not JSON; choose a .geojson file.");
  }
  const stack: unknown[] = [doc];
  while (stack.length) {
    const o = stack.shift() as { type?: string; features?: unknown[]; geometry?: unknown; coordinates?: unknown } | null;
    if (!o || typeof o !== "object") continue;
    if (o.type === "Polygon" || o.type === "MultiPolygon") return { type: o.type, coordinates: o.coordinates };
    if (o.type === "Feature") stack.push(o.geometry);
    if (o.type === "FeatureCollection" && Array.isArray(o.features)) stack.push(...o.features);
  }
  throw new Error("The file holds no Polygon or MultiPolygon for the water outline.");
}

export function mountNewMission(el: HTMLElement, env: NewMissionEnv): Unmount {
  const mapEl = h("div", { class: "dn-map-el", role: "region", "aria-label": "Map" });
  const panel = h("aside", { class: "dn-panel", "aria-label": "New mission" });
  const hint = h("div", { class: "dn-card dn-map-hint" }, h("strong", null, "No river yet."), h("br"), "Import the water outline as GeoJSON, or draw it on the map, from the panel on the right.");
  clear(el, h("div", { class: "dn-planner" }, h("div", { class: "dn-map-wrap" }, mapEl, hint), panel));
  const map = env.createMap(mapEl);
  const lmap = map.map;
  let water: { type: "Polygon" | "MultiPolygon"; coordinates: unknown } | null = null;
  let drawn: L.Layer | null = null;
  const waterStatus = statusLine();
  waterStatus.set("No water outline yet.", "info");
  const setWater = (g: typeof water, from: string) => {
    water = g;
    drawn?.remove();
    drawn = null;
    if (g) {
      hint.remove();
      map.showMission({ water: g });
      const b = boundsOf(g);
      if (b) lmap.fitBounds(b, { padding: [20, 20], animate: false });
      waterStatus.set(`Water outline from ${from}.`, "ok");
    }
  };
  const fileInput = h("input", {
    type: "file",
    id: "dn-water-file",
    class: "dn-file",
    accept: ".geojson,.json,application/geo+json",
    onchange: async () => {
      const f = fileInput.files?.[0];
      fileInput.value = "";
      if (!f) return;
      try {
        setWater(outlineFromGeoJSON(await f.text()), f.name);
      } catch (err) {
        waterStatus.set(`${f.name}: ${(err as Error).message}`, "error");
      }
    },
  });
  const drawBtn = h("button", {
    type: "button",
    class: "dn-button",
    onclick: () => {
      hint.remove();
      lmap.pm.enableDraw("Polygon", { snappable: true, allowSelfIntersection: false } as never);
      waterStatus.set("Click the outline's corners on the map; click the first corner to finish.", "info");
    },
  }, "Draw on the map");
  lmap.on("pm:create", (e: { layer: L.Layer }) => {
    const gj = (e.layer as L.Polygon).toGeoJSON(7) as GeoJSON.Feature<GeoJSON.Polygon>;
    e.layer.remove();
    setWater(gj.geometry, "the map");
  });
  const form = missionForm({
    creating: true,
    submitLabel: "Create mission",
    extra: [
      h("fieldset", null, h("legend", null, "Water outline"),
        h("p", { class: "dn-hint" }, "The river as a GeoJSON Polygon in lon/lat (e.g. exported from QGIS), or drawn here."),
        h("div", { class: "dn-io-row" }, h("label", { for: "dn-water-file", class: "dn-button" }, "Import GeoJSON…"), fileInput, drawBtn),
        waterStatus.el),
    ],
    async onSubmit(values, f) {
      if (!water) {
        waterStatus.set("Import or draw the water outline first.", "error");
        f.status.set("The mission needs a water outline.", "error");
        return;
      }
      try {
        const m = await unwrap(env.api.POST("/api/v1/missions", { body: { ...values, water } }), MISSION_FIELDS);
        f.status.set("Created.", "ok");
        env.notify(`Mission ${m.name} created.`);
        await env.created(m);
      } catch (err) {
        const p = problemOf(err);
        f.showErrors(p.fields);
        if (p.fields.water) waterStatus.set(p.fields.water, "error");
        f.status.set(p.message, "error");
      }
    },
  });
  clear(panel, h("div", { class: "dn-panel-body" }, h("section", { class: "dn-section" }, h("h2", null, "New mission"), form.el)));
  return () => {
    map.destroy();
    clear(el);
  };
}
