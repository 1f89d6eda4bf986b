/** Step 7: simulate a fleet from the map — a launch line (two clicks), drifters per path
 * choice — and show the trajectories (actuated segments solid orange, drift dashed blue) with
 * the metrics, next to passive drift if asked. */
import { problemOf } from "../../api/client";
import { COLORS, L, OVERLAY } from "../../map";
import type { Position } from "../../map/geo";
import { clear, field, h, numberInput, statusLine, textNode } from "../../ui/dom";
import type { Section, SectionEnv } from "../section";
import { countsProblem, defaultCount, launchProblem, marginText, metricsRows, OUTCOME_COLORS, postSimulation, SIM_DEFAULTS, simulationBody, STRESS_FIELDS, stressOptions, tideText, trackStyle, type Disturbance, type Robustness, type TrackMode } from "../simulation";

export function simulateSection(env: SectionEnv): Section {
  const { ctx, data, map } = env;
  const lmap = map.map;
  let launch: Position[] = [];
  let picking = false;
  let active = false;
  const launchLayer = L.layerGroup([], { pane: "tracks" });
  let tracks: L.LayerGroup | null = null;

  const winSel = h("select", { id: "dn-sim-window" });
  const counts = h("div", { class: "dn-grid2" });
  const countInputs = new Map<string, HTMLInputElement>();
  const fDuration = field("Duration", numberInput(SIM_DEFAULTS.durationS, { min: 60, step: 60 }), { unit: "s", name: "duration_s", hint: "simulated time" });
  const disturbance = h("select", { id: "dn-sim-dist" }, h("option", { value: "constant" }, "constant wind"), h("option", { value: "gusty" }, "gusty wind"), h("option", { value: "worst" }, "worst case (towards the bank)"));
  const fSeed = field("Seed", numberInput(SIM_DEFAULTS.seed, { min: 0, step: 1 }), { name: "seed" });
  const passive = h("input", { type: "checkbox", id: "dn-sim-passive", checked: true });
  // Stress options: the simulated world need not be the one the policies were solved for.
  const stress = STRESS_FIELDS.map((f) => ({
    spec: f,
    field: field(f.label, numberInput(f.initial, { min: f.min, max: f.max, step: "any", ...(f.name === "wind_speed_m_s" ? { placeholder: `design b̄ ${ctx.mission.b_max}` } : {}) }), { unit: f.unit, name: f.name, hint: f.hint }),
  }));
  const findMargin = h("input", { type: "checkbox", id: "dn-sim-margin" });
  const marginLine = h("p", { class: "dn-hint", "data-testid": "robustness-margin" });
  const throughTide = h("input", { type: "checkbox", id: "dn-sim-tide" });
  const tideLine = h("p", { class: "dn-hint", "data-testid": "through-tide" });
  const launchText = h("p", { class: "dn-hint", "data-testid": "launch-line" }, "No launch line yet.");
  const pickBtn = h("button", { type: "button", class: "dn-button", onclick: () => startPick() }, "Pick launch line on the map");
  const run = h("button", { type: "button", class: "dn-button dn-button--primary", onclick: () => void simulate() }, "Run simulation");
  const status = statusLine();
  const metrics = h("div", { class: "dn-metrics" });
  const legend = h("div", { class: "dn-card", "data-testid": "tracks-legend" },
    h("div", { class: "dn-legend-title" }, "Trajectories"),
    h("div", { class: "dn-legend-lines" },
      h("div", { class: "dn-legend-line" }, h("i", { style: { borderColor: COLORS.actuate, borderTopWidth: "4px" } }), "motors on (actuated)"),
      h("div", { class: "dn-legend-line" }, h("i", { style: { borderColor: COLORS.drift, borderTopStyle: "dashed", borderTopWidth: "2px" } }), "drifting"),
      ...Object.entries(OUTCOME_COLORS).map(([k, c]) => h("div", { class: "dn-legend-line" }, h("b", { class: "dn-dot", style: { background: c } }), k))));

  const drawLaunch = () => {
    launchLayer.clearLayers();
    const ll = launch.map(([lon, lat]) => L.latLng(lat, lon));
    for (const p of ll) launchLayer.addLayer(L.circleMarker(p, { ...OVERLAY, pane: "tracks", radius: 5, color: "#13263b", weight: 2, fillColor: "#ffd166", fillOpacity: 1 } as L.CircleMarkerOptions));
    if (ll.length === 2) launchLayer.addLayer(L.polyline(ll, { ...OVERLAY, pane: "tracks", color: "#13263b", weight: 3, dashArray: "1 6", lineCap: "round" } as L.PolylineOptions));
    data.launch = launch.length === 2 ? [launch[0]!, launch[1]!] : []; // the Results step measures margins from it
    launchText.textContent = launch.length === 2 ? `Launch line from ${launch[0]![1].toFixed(5)}, ${launch[0]![0].toFixed(5)} to ${launch[1]![1].toFixed(5)}, ${launch[1]![0].toFixed(5)}.` : launch.length === 1 ? "Click the other end of the launch line." : "No launch line yet.";
  };
  const onPick = (e: L.LeafletMouseEvent) => {
    if (!picking) return;
    launch.push([Number(e.latlng.lng.toFixed(7)), Number(e.latlng.lat.toFixed(7))]);
    if (launch.length === 2) stopPick();
    drawLaunch();
  };
  const pickHint = h("div", { class: "dn-card dn-pick-hint", role: "status" }, "Click the two ends of the launch line across the river.");
  const startPick = () => {
    launch = [];
    picking = true;
    env.overlay.prepend(pickHint);
    lmap.getContainer().classList.add("dn-picking");
    drawLaunch();
    launchText.textContent = "Click one end of the launch line on the map, across open water.";
  };
  const stopPick = () => {
    picking = false;
    pickHint.remove();
    lmap.getContainer().classList.remove("dn-picking");
  };

  const renderForm = () => {
    const ws = (data.get("windows") ?? []).map((w) => w.name);
    const cur = winSel.value;
    clear(winSel, ...ws.map((w) => h("option", { value: w, selected: w === cur }, w)));
    const cs = (data.get("choices") ?? []).map((c) => c.name);
    clear(counts, ...cs.map((c, i) => {
      const input = countInputs.get(c) ?? numberInput(defaultCount(i), { min: 0, step: 1 });
      countInputs.set(c, input);
      return field(`Drifters on ${c}`, input, { name: `counts.${c}` }).wrap;
    }));
  };

  const simulate = async () => {
    const launchErr = launchProblem(launch);
    const c: Record<string, number> = {};
    for (const [name, input] of countInputs) if ((data.get("choices") ?? []).some((x) => x.name === name)) c[name] = Number(input.value);
    const countErr = countsProblem(c, ctx.config.max_sim_drifters);
    const duration = Number(fDuration.input.value);
    const maxDur = ctx.config.max_sim_duration_s;
    const durErr = !(duration > 0) ? "Must be above 0 s." : maxDur && duration > maxDur ? `At most ${maxDur} s.` : null;
    fDuration.setError(durErr);
    const parsed = stressOptions(Object.fromEntries(stress.map((s) => [s.spec.name, s.field.input.value])), duration > 0 ? duration : null);
    for (const s of stress) s.field.setError(parsed.errors[s.spec.name] ?? null);
    const stressErr = Object.values(parsed.errors)[0] ?? null;
    if (launchErr || countErr || durErr || stressErr) {
      status.set(launchErr ?? countErr ?? (durErr ? "Fix the duration." : stressErr!), "error");
      return;
    }
    const body = simulationBody({
      window: winSel.value,
      launch,
      counts: c,
      seed: Number(fSeed.input.value),
      durationS: duration,
      disturbance: disturbance.value as Disturbance,
      comparePassive: passive.checked,
      stress: parsed.options,
      robustnessMargin: findMargin.checked,
      throughTide: throughTide.checked,
    });
    run.disabled = true;
    status.set(`Simulating ${Object.values(body.counts).reduce((a, b) => a + b, 0)} drifters for ${duration} s${findMargin.checked ? ", then bisecting the worst-case wind for the margin" : ""}…`, "busy");
    try {
      const r = await postSimulation(ctx.api, ctx.missionId, body);
      tracks?.remove();
      const group = L.layerGroup([], { pane: "tracks" });
      // drift first so actuated segments are drawn on top
      const feats = [...r.trajectories.features].sort((a, b) => (a.properties.mode === b.properties.mode ? 0 : a.properties.mode === "drift" ? -1 : 1));
      for (const f of feats) {
        const ll = f.geometry.coordinates.map((c) => L.latLng(c[1] as number, c[0] as number));
        group.addLayer(L.polyline(ll, { ...OVERLAY, pane: "tracks", interactive: false, className: `dn-track dn-track--${f.properties.mode}`, ...trackStyle(f.properties.mode as TrackMode) } as L.PolylineOptions));
      }
      // where each drifter ended
      const ends = new Map<number, [number, number]>();
      for (const f of r.trajectories.features) {
        const last = f.geometry.coordinates[f.geometry.coordinates.length - 1];
        if (last) ends.set(f.properties.drifter, [last[0] as number, last[1] as number]);
      }
      for (const d of r.drifters) {
        const e = ends.get(d.drifter);
        if (!e) continue;
        group.addLayer(L.circleMarker([e[1], e[0]], { ...OVERLAY, pane: "tracks", radius: 4, color: "#fff", weight: 1.5, fillColor: OUTCOME_COLORS[d.outcome] ?? "#333", fillOpacity: 1 } as L.CircleMarkerOptions)
          .bindTooltip(textNode(`drifter ${d.drifter} (${d.path_choice}): ${d.outcome}${d.branch ? ` in ${d.branch}` : ""}, motors off ${Math.round(100 * d.motors_off_fraction)} %`)));
      }
      tracks = group;
      if (active) group.addTo(lmap);
      const rows = metricsRows(r.metrics as never, (r.passive_metrics ?? null) as never);
      const withPassive = Boolean(r.passive_metrics);
      clear(metrics,
        h("table", { class: "dn-table", "aria-label": "Simulation metrics" },
          h("thead", null, h("tr", null, h("th", { scope: "col" }, ""), h("th", { scope: "col" }, "with policy"), withPassive ? h("th", { scope: "col" }, "passive drift") : null)),
          h("tbody", null, ...rows.map((row) => h("tr", null, h("th", { scope: "row" }, row.label), h("td", { class: "num" }, row.controlled), withPassive ? h("td", { class: "num" }, row.passive ?? "—") : null)))),
        h("p", { class: "dn-hint" }, `Policies: ${r.policies.map((p) => `${p.path_choice} #${p.policy_id}${p.current ? "" : " (stale: inputs changed since)"}`).join(", ")}; ${r.disturbance} disturbance, seed ${r.seed}.`),
        h("p", { class: "dn-hint", "data-testid": "simulation-settings" }, `Wind ${r.wind_speed_m_s} m/s (design b̄ ${r.design_b_max_m_s}), current error ${r.current_error}, GPS sigma ${r.gps_sigma_m} m, control period ${r.control_period_s} s, actuator response ${r.actuator_response_s} s.`),
        marginLine, tideLine);
      marginLine.textContent = marginText((r.robustness ?? null) as Robustness | null);
      tideLine.textContent = tideText(r.through_tide as Parameters<typeof tideText>[0]);
      status.set(`${r.drifters.length} drifters simulated; ${r.trajectories.features.length} track segments.`, "ok");
    } catch (err) {
      const p = problemOf(err);
      if (p.fields.duration_s) fDuration.setError(p.fields.duration_s);
      for (const s of stress) if (p.fields[s.spec.name]) s.field.setError(p.fields[s.spec.name]!);
      status.set(p.message, "error");
    } finally {
      run.disabled = false;
    }
  };

  const el = h("section", null,
    h("h2", null, "Simulate"),
    h("p", { class: "dn-lead" }, "Launch a fleet from a line across the river and watch it run the on-board controller with the published policies of a window."),
    h("div", { class: "dn-field" }, h("label", { for: "dn-sim-window" }, "Window"), winSel),
    h("div", { class: "dn-actions" }, pickBtn), launchText,
    h("fieldset", null, h("legend", null, "Drifters per path choice"), counts),
    h("details", null, h("summary", null, "Options"),
      h("div", { class: "dn-grid2" }, fDuration.wrap, fSeed.wrap, h("div", { class: "dn-field" }, h("label", { for: "dn-sim-dist" }, "Disturbance"), disturbance)),
      h("fieldset", null, h("legend", null, "Stress (seeded)"), h("div", { class: "dn-grid2" }, ...stress.map((s) => s.field.wrap)))),
    h("label", { class: "dn-check" }, passive, "Compare with passive drift (motors never on)"),
    h("label", { class: "dn-check" }, findMargin, "Find the robustness margin (bisects the worst-case wind: about 8 more rollouts, slower)"),
    h("label", { class: "dn-check" }, throughTide, "Through the tide (the current follows the discharge; drifters switch policy as the window's tidal-phase range ends, 10 min in)"),
    h("div", { class: "dn-actions" }, run, status.el),
    metrics);
  const windInput = stress.find((s) => s.spec.name === "wind_speed_m_s")!.field.input as HTMLInputElement;
  const offs = [data.watch("windows", renderForm), data.watch("choices", renderForm), data.watch("mission", (m) => { windInput.placeholder = `design b̄ ${m.b_max}`; })];
  lmap.on("click", onPick);
  return {
    title: "Simulate",
    el,
    show() {
      active = true;
      launchLayer.addTo(lmap);
      tracks?.addTo(lmap);
      env.overlay.append(legend);
    },
    hide() {
      active = false;
      stopPick();
      launchLayer.remove();
      tracks?.remove();
      legend.remove();
    },
    destroy() {
      offs.forEach((f) => f());
      lmap.off("click", onPick);
      launchLayer.remove();
      tracks?.remove();
    },
  };
}
