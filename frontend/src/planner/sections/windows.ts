/** Step 4: tidal windows — validity, flow source (synthetic or an uploaded CSV/NetCDF file) —
 * and a preview of each window's current as arrows on the map. */
import { problemOf, unwrap, type Window } from "../../api/client";
import { L, OVERLAY } from "../../map";
import { arrowsLayer, colorLegend } from "../../map/layers";
import { clear, field, h, numberInput, statusLine, textInput } from "../../ui/dom";
import type { Section, SectionEnv } from "../section";
import { checkName, checkSynthetic, formatTimeOfDay, parseNumber, parseTimeOfDay } from "../validate";
import { describeFlow, describeValidity } from "../windowsModel";

type Bank = { position: [number, number]; fraction: number };
type Synthetic = { kind: "synthetic"; discharge: number; tidal_amplitude: number; phase: number; depth: number; banks: Bank[] };
type FileFlow = { kind: "file"; flow_file_id: number; time?: string | null };

export function windowsSection(env: SectionEnv): Section {
  const { ctx, data, map } = env;
  const lmap = map.map;
  const list = h("ul", { class: "dn-jobs", "aria-label": "Tidal windows" });
  const status = statusLine();
  let preview: { name: string; layer: L.LayerGroup; legend: HTMLElement } | null = null;
  let active = false;
  let editing: Window | null = null;
  let banks: Bank[] = [];
  let bankLayer: L.LayerGroup | null = null;

  // -- form ---------------------------------------------------------------------------
  const fName = field("Window name", textInput("", { maxlength: 32 }), { name: "name" });
  const kind = h("select", { id: "dn-validity-kind" }, h("option", { value: "time_of_day" }, "Time of day (UTC)"), h("option", { value: "tidal_phase" }, "Tidal phase (degrees)"));
  const fKind = field("Valid by", kind, { name: "validity.kind" });
  const fStart = field("Valid from", textInput("00:00"), { name: "validity.start", hint: "HH:MM UTC, or degrees of phase" });
  const fEnd = field("Valid until", textInput("08:00"), { name: "validity.end", hint: "may wrap past midnight" });
  const source = h("select", { id: "dn-flow-source" }, h("option", { value: "synthetic" }, "Synthetic current"), h("option", { value: "file" }, "Uploaded file (CSV / NetCDF)"));
  const fSource = field("Flow source", source, { name: "flow.kind" });
  const fQ = field("Discharge", numberInput(360), { unit: "m³/s", name: "discharge", hint: "mean river flow" });
  const fAmp = field("Tidal amplitude", numberInput(0, { min: 0 }), { unit: "m³/s", name: "tidal_amplitude", hint: "M2 discharge amplitude" });
  const fPhase = field("Tidal phase", numberInput(0, { min: 0, max: 359.999, step: "any" }), { unit: "°", name: "phase", hint: "M2 phase solved for: 0° peak ebb, 180° peak flood; 0 ≤ phase < 360" });
  const fDepth = field("Depth", numberInput(4, { min: 0 }), { unit: "m", name: "depth" });
  const bankList = h("ol", { class: "dn-banks" });
  const bankError = h("p", { class: "dn-field-error", role: "alert" });
  bankError.hidden = true;
  const fileSelect = h("select", { id: "dn-flow-file" });
  const fFile = field("Flow file", fileSelect, { name: "flow_file_id" });
  const fTime = field("Time in file", textInput("", { placeholder: "ISO time, NetCDF only" }), { name: "time" });
  const upload = h("input", { type: "file", id: "dn-flow-upload", class: "dn-file", accept: ".csv,.nc,.nc4,.netcdf,text/csv,application/x-netcdf" });
  const uploadStatus = statusLine();
  const synthBox = h("fieldset", null, h("legend", null, "Synthetic current"), h("div", { class: "dn-grid2" }, fQ.wrap, fAmp.wrap, fPhase.wrap, fDepth.wrap),
    h("div", { class: "dn-field" }, h("span", { class: "dn-field-label" }, "Bank stream-function values"), h("p", { class: "dn-hint" }, "A point on each land piece and its share of the discharge (0 on one bank, 1 on the other; the split at a fork)."), bankList, bankError,
      h("button", { type: "button", class: "dn-button", onclick: () => pickBank(banks.length) }, "Add bank point on the map")));
  const fileBox = h("fieldset", null, h("legend", null, "Current from a file"), fFile.wrap, fTime.wrap,
    h("div", { class: "dn-io-row" }, h("label", { for: "dn-flow-upload", class: "dn-button" }, "Upload CSV / NetCDF…"), upload), uploadStatus.el);
  const formStatus = statusLine();
  const submit = h("button", { type: "submit", class: "dn-button dn-button--primary" }, "Add window");
  const cancel = h("button", { type: "button", class: "dn-button", onclick: () => resetForm(null) }, "Cancel");
  const formTitle = h("h3", null, "New tidal window");
  const form = h("form", { class: "dn-form", novalidate: true, "aria-label": "Tidal window" }, formTitle, h("div", { class: "dn-grid2" }, fName.wrap, fKind.wrap, fStart.wrap, fEnd.wrap), fSource.wrap, synthBox, fileBox, h("div", { class: "dn-actions" }, submit, cancel, formStatus.el));
  const fields: Record<string, ReturnType<typeof field>> = { name: fName, "validity.start": fStart, "validity.end": fEnd, discharge: fQ, tidal_amplitude: fAmp, phase: fPhase, depth: fDepth, flow_file_id: fFile, time: fTime, "validity.kind": fKind };

  const syncSource = () => {
    synthBox.hidden = source.value !== "synthetic";
    fileBox.hidden = source.value !== "file";
  };
  source.addEventListener("change", syncSource);
  const syncKind = () => {
    const tod = kind.value === "time_of_day";
    fStart.input.setAttribute("placeholder", tod ? "HH:MM" : "degrees");
    fEnd.input.setAttribute("placeholder", tod ? "HH:MM" : "degrees");
  };
  kind.addEventListener("change", syncKind);

  const renderBanks = () => {
    clear(bankList, ...banks.map((b, i) => {
      const frac = h("input", { type: "number", step: "0.05", min: 0, max: 1, value: String(b.fraction), "aria-label": `Fraction of bank point ${i + 1}`, class: "dn-small-input", onchange: () => { b.fraction = Number(frac.value); } });
      return h("li", { class: "dn-bank" },
        h("span", { class: "dn-mono" }, `${b.position[1].toFixed(5)}, ${b.position[0].toFixed(5)}`), frac,
        h("button", { type: "button", class: "dn-icon-button", "aria-label": `Move bank point ${i + 1}`, title: "Pick on the map", onclick: () => pickBank(i) }, "move"),
        h("button", { type: "button", class: "dn-icon-button", "aria-label": `Remove bank point ${i + 1}`, title: "Remove", onclick: () => { banks.splice(i, 1); renderBanks(); } }, "✕"));
    }));
    bankLayer?.remove();
    bankLayer = L.layerGroup(banks.map((b, i) => L.circleMarker([b.position[1], b.position[0]], { ...OVERLAY, radius: 6, color: "#13263b", weight: 2, fillColor: "#fff", fillOpacity: 1, pane: "arrows" } as L.CircleMarkerOptions).bindTooltip(`bank ${i + 1}: ${b.fraction}`, { permanent: true, direction: "right", className: "dn-region-label" })));
    if (active) bankLayer.addTo(lmap);
  };
  const pickBank = (i: number) => {
    formStatus.set("Click a point on a bank (land) on the map.", "info");
    lmap.getContainer().style.cursor = "crosshair";
    lmap.once("click", (e: L.LeafletMouseEvent) => {
      lmap.getContainer().style.cursor = "";
      const pos: [number, number] = [Number(e.latlng.lng.toFixed(7)), Number(e.latlng.lat.toFixed(7))];
      if (banks[i]) banks[i]!.position = pos;
      else banks.push({ position: pos, fraction: banks.length ? 1 : 0 });
      formStatus.set("", "info");
      renderBanks();
    });
  };

  const renderFiles = (selected?: number) => {
    const files = data.get("flowFiles") ?? [];
    clear(fileSelect, ...(files.length ? files.map((f) => h("option", { value: String(f.id), selected: f.id === selected }, `${f.filename} (${f.format}, ${(f.size / 1024).toFixed(0)} kB)`)) : [h("option", { value: "" }, "no files uploaded yet")]));
  };
  upload.addEventListener("change", async () => {
    const file = upload.files?.[0];
    upload.value = "";
    if (!file) return;
    const body = new FormData();
    body.append("file", file, file.name);
    if (fTime.input.value.trim()) body.append("time", fTime.input.value.trim());
    uploadStatus.set(`Uploading ${file.name} and reading it onto the grid…`, "busy");
    try {
      const f = await unwrap(ctx.api.POST("/api/v1/missions/{mission_id}/flow-files", { params: { path: { mission_id: ctx.missionId } }, body: body as never }));
      await data.load("flowFiles");
      renderFiles(f.id);
      uploadStatus.set(`${f.filename} stored (${f.format}).`, "ok");
    } catch (err) {
      uploadStatus.set(problemOf(err).message, "error");
    }
  });

  const resetForm = (w: Window | null) => {
    editing = w;
    formTitle.textContent = w ? `Edit window ${w.name}` : "New tidal window";
    submit.textContent = w ? "Save window" : "Add window";
    cancel.hidden = !w;
    for (const f of Object.values(fields)) f.setError(null);
    formStatus.set("", "info");
    const windows = data.get("windows") ?? [];
    const template = w ?? windows.find((x) => x.flow.kind === "synthetic") ?? null;
    fName.input.value = w?.name ?? "";
    kind.value = w?.validity.kind ?? "time_of_day";
    const fmt = (v: number) => (kind.value === "time_of_day" ? formatTimeOfDay(v) : String(v));
    fStart.input.value = w ? fmt(w.validity.start) : "00:00";
    fEnd.input.value = w ? fmt(w.validity.end) : "08:00";
    const flow = (template?.flow ?? {}) as Partial<Synthetic> & Partial<Omit<FileFlow, "kind">>;
    source.value = w?.flow.kind === "file" ? "file" : "synthetic";
    fQ.input.value = String(flow.discharge ?? 360);
    fAmp.input.value = String(flow.tidal_amplitude ?? 0);
    fPhase.input.value = String(w ? (flow.phase ?? 0) : 0);
    fDepth.input.value = String(flow.depth ?? 4);
    banks = (flow.banks ?? []).map((b) => ({ position: [b.position[0], b.position[1]], fraction: b.fraction }));
    renderFiles(w?.flow.kind === "file" ? (w.flow.flow_file_id as number) : undefined);
    fTime.input.value = (w?.flow.time as string | undefined) ?? "";
    syncSource();
    syncKind();
    renderBanks();
  };

  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    const errors: Record<string, string> = {};
    const nameErr = checkName(fName.input.value, 32, "window name");
    if (nameErr) errors.name = nameErr;
    const parseBound = (text: string) => (kind.value === "time_of_day" ? parseTimeOfDay(text) : ((n) => (n !== null && !Number.isNaN(n) && n >= 0 && n <= 360 ? n : null))(parseNumber(text)));
    const start = parseBound(fStart.input.value);
    const end = parseBound(fEnd.input.value);
    const boundMsg = kind.value === "time_of_day" ? "A time as HH:MM (UTC)." : "Degrees from 0 to 360.";
    if (start === null) errors["validity.start"] = boundMsg;
    if (end === null) errors["validity.end"] = boundMsg;
    let flow: Synthetic | FileFlow | null = null;
    if (source.value === "synthetic") {
      const r = checkSynthetic({ discharge: fQ.input.value, tidal_amplitude: fAmp.input.value, phase: fPhase.input.value, depth: fDepth.input.value });
      Object.assign(errors, r.errors);
      const badBank = banks.findIndex((b) => !(b.fraction >= 0 && b.fraction <= 1));
      bankError.textContent = !banks.length ? "Add at least one bank point." : badBank >= 0 ? `Bank point ${badBank + 1}: the fraction must be between 0 and 1.` : "";
      bankError.hidden = !bankError.textContent;
      if (r.values && !bankError.textContent) flow = { kind: "synthetic", ...r.values, banks };
    } else {
      const id = Number(fileSelect.value);
      if (!id) errors.flow_file_id = "Upload a CSV or NetCDF file first.";
      else flow = { kind: "file", flow_file_id: id, time: fTime.input.value.trim() || null };
    }
    for (const [k, f] of Object.entries(fields)) f.setError(errors[k] ?? null);
    if (Object.keys(errors).length || !flow || start === null || end === null) {
      formStatus.set("Fix the fields marked in red.", "error");
      return;
    }
    const body = { name: fName.input.value.trim(), validity: { kind: kind.value as "time_of_day" | "tidal_phase", start, end }, flow };
    formStatus.set("Saving…", "busy");
    try {
      const known = ["name", "discharge", "tidal_amplitude", "phase", "depth", "banks", "time", "flow_file_id"];
      if (editing) {
        await unwrap(ctx.api.PUT("/api/v1/missions/{mission_id}/windows/{name}", { params: { path: { mission_id: ctx.missionId, name: editing.name } }, body }), known);
      } else {
        await unwrap(ctx.api.POST("/api/v1/missions/{mission_id}/windows", { params: { path: { mission_id: ctx.missionId } }, body }), known);
      }
      const saved = body.name;
      await data.load("windows");
      resetForm(null);
      formStatus.set(`Window ${saved} saved.`, "ok");
      void showFlow(saved);
    } catch (err) {
      const p = problemOf(err);
      for (const [k, msg] of Object.entries(p.fields)) {
        const key = k.replace(/^flow\.(synthetic|file)\./, "").replace(/^validity\./, "validity.");
        (fields[key] ?? fields[k.split(".").pop() ?? ""])?.setError(msg);
      }
      formStatus.set(p.message, "error");
    }
  });

  // -- list + preview -----------------------------------------------------------------
  const clearPreview = () => {
    preview?.layer.remove();
    preview?.legend.remove();
    preview = null;
  };
  const showFlow = async (name: string) => {
    clearPreview();
    status.set(`Computing the current of ${name}…`, "busy");
    try {
      const fc = await unwrap(ctx.api.GET("/api/v1/missions/{mission_id}/windows/{name}/flow", { params: { path: { mission_id: ctx.missionId, name }, query: { max_arrows: Math.min(600, ctx.config.max_flow_arrows ?? 600) } }, signal: ctx.signal }));
      const pts = fc.features.map((f) => ({ lon: f.geometry.coordinates[0] as number, lat: f.geometry.coordinates[1] as number, u: f.properties.u, v: f.properties.v }));
      const vmax = Math.max(1e-6, ...fc.features.map((f) => f.properties.speed));
      const layer = arrowsLayer(pts, { spacingM: fc.spacing_m, vmax, renderer: map.renderer });
      const legend = colorLegend(`Current, ${name}`, vmax, "m/s", (v) => v.toFixed(1));
      legend.dataset.testid = "flow-legend";
      preview = { name, layer, legend };
      if (active) {
        layer.addTo(lmap);
        env.overlay.append(legend);
      }
      status.set(`${name}: ${pts.length} arrows every ${Math.round(fc.spacing_m)} m; fastest ${vmax.toFixed(2)} m/s.`, "ok");
      renderList();
    } catch (err) {
      status.set(problemOf(err).message, "error");
    }
  };
  const renderList = () => {
    const windows = data.get("windows") ?? [];
    const files = data.get("flowFiles") ?? [];
    clear(list, ...windows.map((w) =>
      h("li", { class: "dn-job", "data-window": w.name },
        h("div", { class: "dn-job-head" }, h("span", { class: "dn-job-title" }, w.name), h("span", { class: "dn-job-meta" }, describeValidity(w))),
        h("div", { class: "dn-job-meta" }, describeFlow(w.flow, files)),
        h("div", { class: "dn-actions" },
          h("button", { type: "button", class: "dn-button", "aria-pressed": preview?.name === w.name ? "true" : "false", onclick: () => void (preview?.name === w.name ? (clearPreview(), renderList()) : showFlow(w.name)) }, preview?.name === w.name ? `Hide flow of ${w.name}` : `Show flow of ${w.name}`),
          h("button", { type: "button", class: "dn-button", onclick: () => resetForm(w) }, `Edit ${w.name}`),
          h("button", { type: "button", class: "dn-button dn-button--danger", onclick: () => void remove(w) }, "Delete")))));
    if (!windows.length) list.append(h("li", { class: "dn-empty" }, "No tidal windows yet: add one below."));
  };
  const remove = async (w: Window) => {
    if (!window.confirm(`Delete tidal window ${w.name}?`)) return;
    try {
      await unwrap(ctx.api.DELETE("/api/v1/missions/{mission_id}/windows/{name}", { params: { path: { mission_id: ctx.missionId, name: w.name } } }));
      if (preview?.name === w.name) clearPreview();
      await data.load("windows");
      status.set(`Deleted ${w.name}.`, "ok");
    } catch (err) {
      status.set(problemOf(err).message, "error");
    }
  };

  const el = h("section", null,
    h("h2", null, "Tidal windows"),
    h("p", { class: "dn-lead" }, "One policy is solved per window and path choice; a drifter switches policies as the windows change through the day."),
    list, status.el, form);
  const offW = data.watch("windows", (ws) => {
    renderList();
    if (!editing && !fName.input.value) resetForm(null);
    if (active && !preview && ws[0]) void showFlow(ws[0].name);
  });
  const offF = data.watch("flowFiles", () => renderList());
  data.load("flowFiles").catch(() => undefined);
  resetForm(null);
  return {
    title: "Windows",
    el,
    show() {
      active = true;
      bankLayer?.addTo(lmap);
      if (preview) {
        preview.layer.addTo(lmap);
        env.overlay.append(preview.legend);
      } else {
        const first = (data.get("windows") ?? [])[0];
        if (first) void showFlow(first.name);
      }
    },
    hide() {
      active = false;
      bankLayer?.remove();
      preview?.layer.remove();
      preview?.legend.remove();
    },
    destroy() {
      offW();
      offF();
      clearPreview();
      bankLayer?.remove();
    },
  };
}
