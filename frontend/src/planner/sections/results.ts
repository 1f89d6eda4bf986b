/** Step 6: results per (window, path choice): V_shore / V_center heatmaps with a legend in
 * seconds, the danger (red) and target (green) lines as in the paper's Figs. 6–7, heading
 * arrows, a hover readout, the feasibility report (its failing cells and places, the water cut
 * off from the centre) and the safety certificate of V_shore. */
import { problemOf, unwrap, type Policy } from "../../api/client";
import { COLORS, L, OVERLAY, formatLatLon } from "../../map";
import { arrowsLayer, colorLegend } from "../../map/layers";
import { compass } from "../../map/arrows";
import { formatDuration } from "../../map/colors";
import { CornerOverlay, imagePointLonLat } from "../../map/cornerOverlay";
import { sampleHeadings, strideFor } from "../../map/heading";
import { inGeometry } from "../../map/geo";
import { clear, download, h, statusLine } from "../../ui/dom";
import { throttleLatest } from "../../ui/throttle";
import type { Section, SectionEnv } from "../section";
import { flagLine, isOutdated, latestPolicies } from "../policySet";
import { certificateView, feasibilityView, placeShortfall, slackOf, type Fact, type Place } from "../policyReport";
import { marginsCard } from "../marginsCard";

type Layer = "v_shore" | "v_center" | "heading" | "flow" | "none";
const LAYER_NAMES: Record<Layer, string> = { v_shore: "V_shore", v_center: "V_center", heading: "Heading", flow: "Current speed", none: "None" };
/** Outline of the safe water with no path to the centre target (contour role `cut_off`). */
const CUT_OFF = { color: "#37474f", weight: 2, dashArray: "6 3", fillColor: "#ffffff", fillOpacity: 0.5 };

interface Preview {
  bounds: [[number, number], [number, number]];
  corners: [number, number][];
  scales: Record<string, [number, number, string]>;
}

export function resultsSection(env: SectionEnv): Section {
  const { ctx, data, map } = env;
  const lmap = map.map;
  const winSel = h("select", { id: "dn-res-window" });
  const choiceSel = h("select", { id: "dn-res-choice" });
  const layerRadios = h("div", { class: "dn-checks", role: "radiogroup", "aria-label": "Heatmap" });
  let layer: Layer = "v_center";
  const show = { contours: true, arrows: false, failing: true, cutOff: true };
  const opacity = h("input", { type: "range", min: 0.2, max: 1, step: 0.05, value: "0.85", id: "dn-res-opacity" });
  const info = h("div", { class: "dn-policy-info" });
  const status = statusLine();
  const legendCard = h("div", { class: "dn-card", "data-testid": "results-legend" });
  const readout = h("div", { class: "dn-card dn-readout", "aria-live": "polite", "data-testid": "hover-readout" }, "Hover over the map for V_shore, V_center and the heading.");
  let active = false;
  let policy: Policy | null = null;
  const blobs = new Map<string, { blob: Blob; url: string }>();
  const layers: { raster?: CornerOverlay; contours?: L.GeoJSON; arrows?: L.LayerGroup; failing?: L.LayerGroup; cutOff?: L.GeoJSON } = {};
  let token = 0; // drops responses for a policy no longer shown
  let chosen = false; // the operator (or a link) picked the pair: do not move it

  /** The preview PNG (fetched with the token; an <img> cannot send it) and an object URL. */
  const png = async (p: Policy, l: Exclude<Layer, "none">): Promise<{ blob: Blob; url: string }> => {
    const key = `${p.id}/${l}`;
    const have = blobs.get(key);
    if (have) return have;
    const blob = await unwrap(ctx.api.GET("/api/v1/policies/{policy_id}/previews/{layer}.png", { params: { path: { policy_id: p.id, layer: l } }, parseAs: "blob" })) as unknown as Blob;
    const entry = { blob, url: URL.createObjectURL(blob) };
    blobs.set(key, entry);
    return entry;
  };

  const removeLayers = () => {
    for (const k of Object.keys(layers) as (keyof typeof layers)[]) {
      layers[k]?.remove();
      delete layers[k];
    }
  };

  const attach = () => {
    if (!active) return;
    for (const [k, l] of Object.entries(layers) as [keyof typeof layers, L.Layer | undefined][]) {
      const on = k === "raster" ? layer !== "none" : show[k];
      if (l && on && !lmap.hasLayer(l)) l.addTo(lmap);
      if (l && !on && lmap.hasLayer(l)) l.remove();
    }
  };

  const renderLegend = () => {
    const p = policy;
    clear(legendCard);
    if (!p) {
      legendCard.append("No policy for this window and path choice yet: run the solve.");
      return;
    }
    const pv = p.preview as unknown as Preview;
    if (layer !== "none" && layer !== "heading") {
      const [, vmax, unit] = pv.scales[layer] ?? [0, 1, ""];
      const bar = colorLegend(LAYER_NAMES[layer], vmax, unit, (v) => (unit === "m/s" ? v.toFixed(1) : String(v)));
      bar.classList.remove("dn-card");
      legendCard.append(bar);
      if (layer === "v_shore" || layer === "v_center") legendCard.append(h("p", { class: "dn-hint" }, `transparent: unreachable within ${formatDuration(vmax)}`));
    } else if (layer === "heading") {
      legendCard.append(h("div", { class: "dn-legend-title" }, "Heading (hue = bearing)"), h("div", { class: "dn-legend-bar", style: { background: "linear-gradient(to right, hsl(0,100%,50%), hsl(90,100%,50%), hsl(180,100%,50%), hsl(270,100%,50%), hsl(360,100%,50%))" } }),
        h("div", { class: "dn-legend-ticks" }, ...["N", "E", "S", "W", "N"].map((t, i) => h("span", { style: { left: `${i * 25}%` } }, t))));
    }
    const m = data.get("mission") ?? ctx.mission;
    legendCard.append(h("div", { class: "dn-legend-lines" },
      h("div", { class: "dn-legend-line" }, h("i", { style: { borderColor: COLORS.danger } }), `danger: V_shore = ${m.shore_s} s`),
      h("div", { class: "dn-legend-line" }, h("i", { style: { borderColor: COLORS.target } }), `target: V_center = ${m.center_s} s`),
      h("div", { class: "dn-legend-line" }, h("i", { style: { borderColor: "#ff2fb3", borderTopStyle: "dotted" } }), "failing cells (infeasible)"),
      h("div", { class: "dn-legend-line" }, h("i", { style: { borderColor: CUT_OFF.color, borderTopStyle: "dashed" } }), "cut-off water: no path to the centre")));
  };

  const renderInfo = () => {
    const p = policy;
    if (!p) {
      clear(info, h("p", { class: "dn-empty" }, "No policy yet for this pair. Run it in step 5 (Solve)."));
      return;
    }
    const f = feasibilityView(p.feasibility);
    const t = p.timings as Record<string, number>;
    const solve = Object.values(t).reduce((a, b) => a + (Number(b) || 0), 0);
    clear(info,
      h("dl", { class: "dn-summary" },
        h("dt", null, "Policy"), h("dd", null, `#${p.id} · ${(p.size / 1024).toFixed(1)} kB · ${p.sha256.slice(0, 12)}…`,
          isOutdated(data.get("readiness"), p.window, p.path_choice, p.inputs_hash) ? flagLine("outdated") : null),
        h("dt", null, "Solved"), h("dd", null, `${new Date(p.created_at).toLocaleString("en-GB", { timeZone: "UTC" })} UTC in ${formatDuration(solve)} (${p.method})`),
        h("dt", null, "Feasibility"), h("dd", { "data-testid": "feasibility" }, f.text),
        factRows(f.facts, "feasibility")),
      placesTable(f.places),
      certificateCard(p.feasibility),
      h("button", { type: "button", class: "dn-button", onclick: () => void downloadFile(p) }, "Download policy file"));
  };

  /** `dt`/`dd` pairs, each value marked `data-testid="<prefix>-<key>"`. */
  const factRows = (facts: Fact[], prefix: string) => facts.flatMap((x) => [h("dt", null, x.label), h("dd", { "data-testid": `${prefix}-${x.key}` }, x.value)]);

  const zoomTo = (lat: number, lon: number) => lmap.setView([lat, lon], Math.max(lmap.getZoom(), 18));

  const placesTable = (places: Place[]) => (places.length
    ? h("div", { class: "dn-scroll-x" },
      h("table", { class: "dn-table dn-places", "aria-label": "Failing places" },
        h("caption", { class: "dn-hint" }, "Failing places: connected groups of failing entry cells, largest first, at their worst cell."),
        h("thead", null, h("tr", null, h("th", { scope: "col" }, "near"), h("th", { scope: "col" }, "where"), h("th", { scope: "col" }, "cells"), h("th", { scope: "col" }, "short by"), h("th", { scope: "col" }, ""))),
        h("tbody", null, ...places.map((x, i) => h("tr", { "data-place": String(i + 1) },
          h("th", { scope: "row" }, x.region ?? "—"),
          h("td", { class: "dn-mono" }, formatLatLon(x.lat, x.lon)),
          h("td", { class: "num" }, String(x.cells)),
          h("td", { class: "num" }, placeShortfall(x)),
          h("td", null, h("button", { type: "button", class: "dn-icon-button", "aria-label": `Show failing place ${i + 1}${x.region ? ` near ${x.region}` : ""} on the map`, onclick: () => zoomTo(x.lat, x.lon) }, "show")))))))
    : null);

  /** The safety certificate of V_shore: passed or failed, and what the check found. */
  const certificateCard = (report: unknown) => {
    const c = certificateView(report);
    const slack = slackOf(report);
    const badge = c.state === "passed" ? "saved" : c.state === "failed" ? "failed" : "changed";
    return h("section", { class: "dn-certificate", "aria-label": "Safety certificate", "data-testid": "certificate", "data-state": c.state },
      h("h3", null, "Safety certificate", h("span", { class: `dn-badge dn-badge--${badge}`, "data-testid": "certificate-state" }, c.state === "none" ? "not certified" : c.state)),
      h("p", { "data-testid": "certificate-text" }, c.text),
      c.facts.length ? h("dl", { class: "dn-summary" }, factRows(c.facts, "certificate")) : null,
      slack ? h("p", { class: "dn-hint" }, `A stored value is a violation when it exceeds an achieved beaching time by more than ${slack}; every lower achieved time is repaired.`) : null);
  };

  const failingBox = h("div", { class: "dn-failing" });
  type Cell = { geometry: { coordinates: number[] }; properties: { row: number; col: number; v_shore_s?: number | null; v_center_s?: number | null; deficit_s?: number | null } };
  const renderFailing = (cells: Cell[], truncated: boolean) => {
    if (!cells.length) {
      clear(failingBox);
      return;
    }
    const worst = [...cells].sort((a, b) => (b.properties.deficit_s ?? Infinity) - (a.properties.deficit_s ?? Infinity)).slice(0, 5);
    const t = (v: number | null | undefined) => (v === null || v === undefined ? "∞" : formatDuration(v));
    clear(failingBox,
      h("h3", null, `Failing cells (${cells.length}${truncated ? "+" : ""})`),
      h("p", { class: "dn-hint" }, "Entry cells from which the centre cannot be reached before the current can beach the drifter (V_center − threshold > V_shore). The worst:"),
      h("table", { class: "dn-table", "aria-label": "Worst failing cells" },
        h("thead", null, h("tr", null, h("th", { scope: "col" }, "cell"), h("th", { scope: "col" }, "V_shore"), h("th", { scope: "col" }, "V_center"), h("th", { scope: "col" }, "short by"), h("th", { scope: "col" }, ""))),
        h("tbody", null, ...worst.map((c) => {
          const [lon, lat] = c.geometry.coordinates as [number, number];
          return h("tr", null,
            h("th", { scope: "row" }, `[${c.properties.row}, ${c.properties.col}]`),
            h("td", { class: "num" }, t(c.properties.v_shore_s)), h("td", { class: "num" }, t(c.properties.v_center_s)), h("td", { class: "num" }, t(c.properties.deficit_s)),
            h("td", null, h("button", { type: "button", class: "dn-icon-button", "aria-label": `Zoom to cell ${c.properties.row}, ${c.properties.col}`, onclick: () => zoomTo(lat, lon) }, "zoom")));
        }))));
  };

  const downloadFile = async (p: Policy) => {
    try {
      const blob = await unwrap(ctx.api.GET("/api/v1/policies/{policy_id}/file", { params: { path: { policy_id: p.id } }, parseAs: "blob" })) as unknown as Blob;
      download(`${ctx.mission.name}-${p.window}-${p.path_choice}.dnp`, blob, "application/vnd.driftnav.policy");
    } catch (err) {
      status.set(problemOf(err).message, "error");
    }
  };

  const loadRaster = async (p: Policy, my: number) => {
    layers.raster?.remove();
    delete layers.raster;
    if (layer === "none") return;
    const { url } = await png(p, layer);
    if (my !== token) return;
    const pv = p.preview as unknown as Preview;
    layers.raster = new CornerOverlay(url, pv.corners, { pane: "raster", opacity: Number(opacity.value), className: "dn-heatmap", alt: `${LAYER_NAMES[layer]} heatmap` });
    attach();
  };

  const loadHeading = async (p: Policy, my: number) => {
    // decoded from the Blob itself: fetching its blob: URL breaks the server's CSP (connect-src)
    const { blob } = await png(p, "heading");
    const bmp = await createImageBitmap(blob);
    if (my !== token) return;
    const canvas = document.createElement("canvas");
    canvas.width = bmp.width;
    canvas.height = bmp.height;
    const g = canvas.getContext("2d", { willReadFrequently: true })!;
    g.drawImage(bmp, 0, 0);
    const px = g.getImageData(0, 0, bmp.width, bmp.height).data;
    const stride = strideFor(bmp.width, bmp.height, 1400); // about a third of them are water
    const pv = p.preview as unknown as Preview;
    const water = (data.get("mission") ?? ctx.mission).water;
    // the hue is the bearing from grid north (within ~1° of true north in a UTM zone)
    const pts = sampleHeadings(px, bmp.width, bmp.height, stride).map((s) => {
      const [lon, lat] = imagePointLonLat(pv.corners, (s.col + 0.5) / bmp.width, (s.row + 0.5) / bmp.height);
      const r = (s.bearing * Math.PI) / 180;
      return { lon, lat, u: Math.sin(r), v: Math.cos(r) };
    }).filter((a) => inGeometry([a.lon, a.lat], water));
    const dx = (data.get("mission") ?? ctx.mission).grid.dx;
    layers.arrows = arrowsLayer(pts, { spacingM: stride * dx, vmax: 1, renderer: map.renderer, color: "#13263b", weight: 1.6 });
    attach();
  };

  const loadVectors = async (p: Policy, my: number) => {
    const [contours, feas] = await Promise.all([
      unwrap(ctx.api.GET("/api/v1/policies/{policy_id}/contours", { params: { path: { policy_id: p.id } }, parseAs: "json" })) as unknown as Promise<GeoJSON.FeatureCollection>,
      unwrap(ctx.api.GET("/api/v1/policies/{policy_id}/feasibility", { params: { path: { policy_id: p.id } } })).catch(() => null),
    ]);
    if (my !== token) return;
    const role = (r: string) => contours.features.filter((f) => f.properties?.role === r);
    const lines = { ...contours, features: [...role("danger"), ...role("target")] };
    layers.contours = L.geoJSON(lines, {
      ...OVERLAY,
      pane: "contours",
      interactive: false,
      style: (f) => ({ color: f?.properties?.role === "danger" ? COLORS.danger : COLORS.target, weight: 2.4, opacity: 1, className: `dn-contour dn-contour--${f?.properties?.role}` }),
    } as L.GeoJSONOptions);
    const failing = L.layerGroup([], { pane: "contours" });
    const bad = role("infeasible");
    if (bad.length) failing.addLayer(L.geoJSON({ type: "FeatureCollection", features: bad } as GeoJSON.FeatureCollection, { ...OVERLAY, pane: "contours", interactive: false, style: { color: "#ff2fb3", weight: 1.5, dashArray: "2 3", fillColor: "#ff2fb3", fillOpacity: 0.35 } } as L.GeoJSONOptions));
    for (const c of feas?.cells.features ?? []) {
      const [lon, lat] = c.geometry.coordinates as [number, number];
      const d = c.properties.deficit_s;
      failing.addLayer(L.circleMarker([lat, lon], { ...OVERLAY, pane: "contours", radius: 3.5, color: "#ff2fb3", weight: 1.5, fillColor: "#fff", fillOpacity: 1 } as L.CircleMarkerOptions)
        .bindTooltip(`failing cell [${c.properties.row}, ${c.properties.col}]: short by ${d === null ? "∞" : formatDuration(d)}`));
    }
    layers.failing = failing;
    layers.cutOff = L.geoJSON({ type: "FeatureCollection", features: role("cut_off") } as GeoJSON.FeatureCollection, { ...OVERLAY, pane: "contours", interactive: false, style: { ...CUT_OFF, className: "dn-cut-off" } } as L.GeoJSONOptions);
    renderFailing(feas?.cells.features ?? [], Boolean(feas?.truncated));
    if (feas?.truncated) status.set(`Showing the first ${feas.cells.features.length} failing cells.`, "info");
    attach();
  };

  const choose = async () => {
    const my = ++token;
    removeLayers();
    const all = latestPolicies(data.get("policies") ?? []);
    policy = all.get(`${winSel.value}\u0000${choiceSel.value}`) ?? null;
    renderFailing([], false);
    renderInfo();
    renderLegend();
    if (!policy) return;
    const p = policy;
    status.set("Loading the maps…", "busy");
    try {
      await Promise.all([loadRaster(p, my), loadVectors(p, my), show.arrows ? loadHeading(p, my) : Promise.resolve()]);
      if (my === token) status.set(`${p.window} × ${p.path_choice}: policy #${p.id}.`, "ok");
    } catch (err) {
      if (my === token) status.set(problemOf(err).message, "error");
    }
  };

  const renderSelectors = () => {
    const pick = sessionStorage.getItem("dn.results.pick");
    if (pick) {
      sessionStorage.removeItem("dn.results.pick");
      chosen = true;
    }
    const [pw, pc] = pick ? pick.split("\u0000") : [winSel.value, choiceSel.value];
    const ws = (data.get("windows") ?? []).map((w) => w.name);
    const cs = (data.get("choices") ?? []).map((c) => c.name);
    const have = latestPolicies(data.get("policies") ?? []);
    clear(winSel, ...ws.map((w) => h("option", { value: w, selected: w === pw }, w)));
    clear(choiceSel, ...cs.map((c) => h("option", { value: c, selected: c === pc }, c)));
    // prefer a pair that has a policy
    if (!have.has(`${winSel.value}\u0000${choiceSel.value}`)) {
      const first = [...have.values()].find((p) => ws.includes(p.window) && cs.includes(p.path_choice));
      if (first && !chosen) {
        winSel.value = first.window;
        choiceSel.value = first.path_choice;
      }
    }
  };
  const refresh = () => {
    const before = `${winSel.value}/${choiceSel.value}/${policy?.id}`;
    renderSelectors();
    const now = latestPolicies(data.get("policies") ?? []).get(`${winSel.value}\u0000${choiceSel.value}`);
    if (`${winSel.value}/${choiceSel.value}/${now?.id}` !== before) void choose();
  };
  winSel.addEventListener("change", () => { chosen = true; void choose(); });
  choiceSel.addEventListener("change", () => { chosen = true; void choose(); });
  opacity.addEventListener("input", () => layers.raster?.setOpacity(Number(opacity.value)));

  clear(layerRadios, ...(["v_shore", "v_center", "heading", "flow", "none"] as Layer[]).map((l) => {
    const r = h("input", { type: "radio", name: "dn-res-layer", value: l, checked: l === layer, onchange: () => { layer = l; renderLegend(); if (policy) void loadRaster(policy, token); } });
    return h("label", { class: "dn-check" }, r, LAYER_NAMES[l]);
  }));
  const toggle = (label: string, key: keyof typeof show) => {
    const cb = h("input", { type: "checkbox", checked: show[key], onchange: () => {
      show[key] = cb.checked;
      if (key === "arrows" && cb.checked && !layers.arrows && policy) void loadHeading(policy, token).catch((e) => status.set(problemOf(e).message, "error"));
      attach();
    } });
    return h("label", { class: "dn-check" }, cb, label);
  };

  // hover readout (throttled; one request in flight)
  const sample = throttleLatest(async (lat: number, lon: number) => {
    const p = policy;
    if (!p || !active) return;
    try {
      const s = await unwrap(ctx.api.GET("/api/v1/policies/{policy_id}/sample", { params: { path: { policy_id: p.id }, query: { lon, lat } } }));
      if (p !== policy) return;
      if (!s.inside_grid) {
        clear(readout, "Outside the policy's grid.");
        return;
      }
      const t = (v: number | null | undefined) => (v === null || v === undefined ? "unreachable" : formatDuration(v));
      const mode = s.in_danger ? "danger: motors on" : s.in_target ? "in the target: motors off" : "drifting";
      clear(readout, h("dl", null,
        h("dt", null, "V_shore"), h("dd", { "data-testid": "readout-v-shore" }, t(s.v_shore_s)),
        h("dt", null, "V_center"), h("dd", { "data-testid": "readout-v-center" }, t(s.v_center_s)),
        h("dt", null, "Heading"), h("dd", null, s.heading_deg === null || s.heading_deg === undefined ? "—" : `${Math.round(s.heading_deg)}° ${compass(s.heading_deg)}`),
        h("dt", null, "Controller"), h("dd", { class: s.in_danger ? "dn-bad" : s.in_target ? "dn-good" : "" }, mode)));
    } catch {
      /* keep the last readout */
    }
  }, 150);
  const onMove = (e: L.LeafletMouseEvent) => sample.call(e.latlng.lat, e.latlng.lng);

  const margins = marginsCard(env); // per window: design and measured robustness margins
  const el = h("section", null,
    h("h2", null, "Results"),
    h("p", { class: "dn-lead" }, "Per window and path choice: the time to be pushed onto the bank (V_shore), the time to reach the centre (V_center), and the lines where the controller switches the motors on (red) and off (green)."),
    h("div", { class: "dn-grid2" },
      h("div", { class: "dn-field" }, h("label", { for: "dn-res-window" }, "Window"), winSel),
      h("div", { class: "dn-field" }, h("label", { for: "dn-res-choice" }, "Path choice"), choiceSel)),
    h("fieldset", null, h("legend", null, "Map layers"),
      h("div", { class: "dn-field" }, h("span", { class: "dn-field-label" }, "Heatmap"), layerRadios),
      h("div", { class: "dn-checks" }, toggle("Danger and target lines", "contours"), toggle("Heading arrows", "arrows"), toggle("Failing cells", "failing"), toggle("Cut-off water", "cutOff")),
      h("div", { class: "dn-field" }, h("label", { for: "dn-res-opacity" }, "Heatmap opacity"), opacity)),
    status.el,
    margins.el,
    info,
    failingBox);
  const offs = [margins.destroy, data.watch("policies", refresh), data.watch("windows", refresh), data.watch("choices", refresh), data.watch("readiness", () => renderInfo())];
  return {
    title: "Results",
    el,
    show() {
      active = true;
      env.overlay.append(legendCard, readout);
      lmap.on("mousemove", onMove);
      refresh();
      margins.render(); // the launch line may have been picked in Simulate since
      attach();
    },
    hide() {
      active = false;
      legendCard.remove();
      readout.remove();
      lmap.off("mousemove", onMove);
      sample.cancel();
      for (const l of Object.values(layers)) l?.remove();
    },
    destroy() {
      offs.forEach((f) => f());
      removeLayers();
      for (const { url } of blobs.values()) URL.revokeObjectURL(url);
    },
  };
}
