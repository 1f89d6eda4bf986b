/** Step 2: draw, edit, move, delete and label regions; save; import/export GeoJSON and KML. */
import { problemOf, unwrap } from "../../api/client";
import { clear, download, h, statusLine } from "../../ui/dom";
import type { Section, SectionEnv } from "../section";
import type { RegionCollection } from "../store";
import { labelProblems, regionColor, regionInError, regionsFromGeoJSON, regionsToKml } from "../regionsModel";

export function regionsSection(env: SectionEnv): Section {
  const { ctx, data, regions } = env;
  const list = h("ul", { class: "dn-region-list", "aria-label": "Regions" });
  const status = statusLine();
  const save = h("button", { type: "button", class: "dn-button dn-button--primary", onclick: () => void doSave() }, "Save regions");
  const revert = h("button", { type: "button", class: "dn-button", onclick: () => regions.reset(data.get("regions") ?? { type: "FeatureCollection", features: [] }) }, "Discard changes");
  let rowErrors = new Map<string, string>();

  const render = () => {
    const labels = regions.labels();
    const problems = labelProblems(labels);
    clear(
      list,
      ...labels.map((label, i) => {
        const input = h("input", {
          type: "text",
          value: label,
          "aria-label": `Label of ${label}`,
          maxlength: 64,
          class: "dn-label-input",
          onchange: () => regions.rename(label, input.value.trim()),
        });
        const msg = problems.get(i) ?? rowErrors.get(label) ?? null;
        return h(
          "li",
          { class: msg ? "dn-region dn-region--invalid" : "dn-region", "data-label": label },
          h("span", { class: "dn-swatch", style: { background: regionColor(i) }, "aria-hidden": "true" }),
          input,
          h("button", { type: "button", class: "dn-icon-button", "aria-label": `Zoom to ${label}`, title: "Zoom to", onclick: () => regions.focus(label) }, "zoom"),
          h("button", { type: "button", class: "dn-icon-button", "aria-label": `Delete ${label}`, title: "Delete", onclick: () => regions.remove(label) }, "✕"),
          msg ? h("p", { class: "dn-field-error", role: "alert" }, msg) : null,
        );
      }),
    );
    if (!labels.length) list.append(h("li", { class: "dn-empty" }, "No regions yet: draw one with the polygon tool on the map."));
    const dirty = regions.dirty();
    save.disabled = !dirty || problems.size > 0;
    revert.disabled = !dirty;
    if (dirty) status.set(problems.size ? "Fix the labels marked in red, then save." : "Unsaved changes.", problems.size ? "error" : "info");
  };

  const doSave = async () => {
    const fc = regions.collection();
    status.set("Saving…", "busy");
    save.disabled = true;
    try {
      const saved = await unwrap(ctx.api.PUT("/api/v1/missions/{mission_id}/regions", { params: { path: { mission_id: ctx.missionId } }, body: fc as unknown as Record<string, unknown> }));
      rowErrors = new Map();
      regions.reset(saved as unknown as RegionCollection);
      data.set("regions", saved as unknown as RegionCollection);
      status.set(`Saved ${fc.features.length} region${fc.features.length === 1 ? "" : "s"}.`, "ok");
    } catch (err) {
      const p = problemOf(err);
      const which = regionInError(p.message, fc.features.map((f) => f.properties.label));
      rowErrors = which ? new Map([[which, p.message]]) : new Map();
      render();
      status.set(p.message, "error");
      save.disabled = false;
    }
  };

  const geojsonInput = h("input", {
    type: "file",
    accept: ".geojson,.json,application/geo+json,application/json",
    id: "dn-import-geojson",
    class: "dn-file",
    onchange: async () => {
      const file = geojsonInput.files?.[0];
      geojsonInput.value = "";
      if (!file) return;
      try {
        const fc = regionsFromGeoJSON(await file.text());
        regions.reset(fc);
        regions.markDirty(); // the import is not saved yet
        status.set(`Imported ${fc.features.length} region(s) from ${file.name}; check the labels and save.`, "info");
        ctx.notify(`Imported ${file.name}.`);
      } catch (err) {
        status.set(`${file.name}: ${(err as Error).message}`, "error");
      }
    },
  });
  const kmlInput = h("input", {
    type: "file",
    accept: ".kml,.kmz,application/vnd.google-earth.kml+xml,application/vnd.google-earth.kmz",
    id: "dn-import-kml",
    class: "dn-file",
    onchange: async () => {
      const file = kmlInput.files?.[0];
      kmlInput.value = "";
      if (!file) return;
      if (regions.labels().length && !window.confirm(`Replace all ${regions.labels().length} regions by the placemarks of ${file.name}?`)) return;
      const body = new FormData();
      body.append("file", file, file.name);
      status.set(`Importing ${file.name}…`, "busy");
      try {
        const saved = await unwrap(
          ctx.api.POST("/api/v1/missions/{mission_id}/regions/kml", { params: { path: { mission_id: ctx.missionId } }, body: body as never }),
        );
        regions.reset(saved as unknown as RegionCollection);
        data.set("regions", saved as unknown as RegionCollection);
        status.set(`Imported and saved ${(saved as unknown as RegionCollection).features.length} region(s) from ${file.name}.`, "ok");
      } catch (err) {
        status.set(`${file.name}: ${problemOf(err).message}`, "error");
      }
    },
  });
  const name = ctx.mission.name;
  const el = h(
    "section",
    null,
    h("h2", null, "Regions"),
    h(
      "p",
      { class: "dn-lead" },
      "Draw with the polygon or rectangle tool at the map's top left; drag vertices in edit mode, move whole regions with the move tool, delete with the eraser. Vertices snap to the banks and to other regions. New regions are labelled R1, R2, …",
    ),
    list,
    h("div", { class: "dn-actions" }, save, revert),
    status.el,
    h(
      "fieldset",
      { class: "dn-io" },
      h("legend", null, "Import / export"),
      h("div", { class: "dn-io-row" },
        h("label", { for: "dn-import-geojson", class: "dn-button" }, "Import GeoJSON…"), geojsonInput,
        h("label", { for: "dn-import-kml", class: "dn-button" }, "Import KML/KMZ…"), kmlInput),
      h("div", { class: "dn-io-row" },
        h("button", { type: "button", class: "dn-button", onclick: () => download(`${name}-regions.geojson`, JSON.stringify(regions.collection(), null, 1), "application/geo+json") }, "Export GeoJSON"),
        h("button", { type: "button", class: "dn-button", onclick: () => download(`${name}-regions.kml`, regionsToKml(regions.collection(), `${name} regions`), "application/vnd.google-earth.kml+xml") }, "Export KML")),
      h("p", { class: "dn-hint" }, "A GeoJSON import replaces the drawn regions until you save; a KML import is saved at once (labels from the placemark names)."),
    ),
  );
  const off = regions.onChange(render);
  render();
  return {
    title: "Regions",
    el,
    show() {},
    hide() {},
    destroy: off,
  };
}
