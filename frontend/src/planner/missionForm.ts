/** The mission parameters form (create and edit): units beside each field, client checks
 * mirroring the server, and the server's 422 shown next to the field it names. */
import type { Mission } from "../api/client";
import { field, h, numberInput, statusLine, textInput, type Field } from "../ui/dom";
import { checkMission, EPOCH_ZERO, type MissionFields, type MissionValues } from "./validate";

export const MISSION_FIELDS = ["name", "title", "resolution_m", "padding_m", "a_max", "b_max", "a_push", "model_error", "center_s", "shore_s", "tidal_epoch", "water", "resolution=resolution_m", "outline=water", "named=name"] as const;

const DEFAULTS: Record<string, number> = { resolution_m: 4, padding_m: 0, a_max: 0.45, b_max: 0.1, a_push: 0.1, model_error: 0, center_s: 8, shore_s: 300 };

export interface MissionForm {
  el: HTMLFormElement;
  fields: Record<string, Field>;
  status: ReturnType<typeof statusLine>;
  showErrors(errors: Record<string, string>): void;
  values(): { values: MissionValues | null; errors: Record<string, string> };
}

export function missionForm(opts: { mission?: Mission; creating: boolean; submitLabel: string; onSubmit(values: MissionValues, form: MissionForm): Promise<void>; extra?: HTMLElement[]; maxCells?: number | null }): MissionForm {
  const m = opts.mission;
  const v = (k: keyof typeof DEFAULTS) => (m ? (m[k as keyof Mission] as number) : DEFAULTS[k]);
  const fields: Record<string, Field> = {
    name: field("Mission name", textInput(m?.name ?? "", { maxlength: 64, required: opts.creating, readOnly: !opts.creating }), { name: "name", hint: opts.creating ? "Short, unique; drifters and files refer to it." : "Fixed once created." }),
    title: field("Title", textInput(m?.title ?? "", { maxlength: 200 }), { name: "title" }),
    resolution_m: field("Grid resolution", numberInput(v("resolution_m"), { min: 0, step: "0.5" }), { unit: "m", name: "resolution_m", hint: "Cell size of the solve grid." }),
    padding_m: field("Padding", numberInput(v("padding_m"), { min: 0 }), { unit: "m", name: "padding_m", hint: "Margin added around the modelled reach." }),
    a_max: field("Propulsion ā", numberInput(v("a_max"), { min: 0, step: "0.01" }), { unit: "m/s", name: "a_max", hint: "Motor speed through water." }),
    b_max: field("Disturbance b̄", numberInput(v("b_max"), { min: 0, step: "0.01" }), { unit: "m/s", name: "b_max", hint: "Wind; below ā." }),
    a_push: field("Bank push ā_push", numberInput(v("a_push"), { min: 0, step: "0.01" }), { unit: "m/s", name: "a_push", hint: "Worst drift onto the bank." }),
    model_error: field("Model error δ", numberInput(v("model_error"), { min: 0, step: "0.01" }), { unit: "m/s", name: "model_error", hint: "Most the real current may differ from the modelled one; b̄ + δ below ā." }),
    center_s: field("Target threshold", numberInput(v("center_s"), { min: 0 }), { unit: "s", name: "center_s", hint: "V_center below it: in the centre (green line)." }),
    shore_s: field("Danger threshold", numberInput(v("shore_s"), { min: 0 }), { unit: "s", name: "shore_s", hint: "V_shore below it: motor on (red line)." }),
    tidal_epoch: field("Tidal epoch", textInput(m?.tidal_epoch ?? EPOCH_ZERO, { maxlength: 40 }), { unit: "UTC", name: "tidal_epoch", hint: "ISO-8601 instant of M2 phase 0° (peak ebb); phase advances 360° per 12.42 h." }),
  };
  const status = statusLine();
  const submit = h("button", { type: "submit", class: "dn-button dn-button--primary" }, opts.submitLabel);
  const read = (): MissionFields => {
    const o: Record<string, string> = {};
    for (const k of ["name", "title", "resolution_m", "padding_m", "a_max", "b_max", "a_push", "model_error", "center_s", "shore_s", "tidal_epoch"]) o[k] = fields[k]!.input.value;
    return o as unknown as MissionFields;
  };
  const form: MissionForm = {
    el: h(
      "form",
      { class: "dn-form", novalidate: true, "aria-label": "Mission parameters" },
      h("div", { class: "dn-grid2" }, fields.name!.wrap, fields.title!.wrap),
      h("fieldset", null, h("legend", null, "Grid"), h("div", { class: "dn-grid2" }, fields.resolution_m!.wrap, fields.padding_m!.wrap)),
      h("fieldset", null, h("legend", null, "Speeds"), h("div", { class: "dn-grid3" }, fields.a_max!.wrap, fields.b_max!.wrap, fields.a_push!.wrap, fields.model_error!.wrap)),
      h("fieldset", null, h("legend", null, "Thresholds"), h("div", { class: "dn-grid2" }, fields.center_s!.wrap, fields.shore_s!.wrap)),
      h("fieldset", null, h("legend", null, "Tide"), h("div", { class: "dn-grid2" }, fields.tidal_epoch!.wrap)),
      ...(opts.extra ?? []),
      h("div", { class: "dn-actions" }, submit, status.el),
    ),
    fields,
    status,
    showErrors(errors) {
      for (const [k, f] of Object.entries(fields)) f.setError(errors[k] ?? null);
    },
    values() {
      const g = m?.grid;
      const limit = g && opts.maxCells ? { widthM: (g.nx - 1) * g.dx - 2 * m.padding_m, heightM: (g.ny - 1) * g.dy - 2 * m.padding_m, maxCells: opts.maxCells } : null;
      return checkMission(read(), { creating: opts.creating, limit });
    },
  };
  // as the operator fixes a field, its message goes away at once; new messages wait for
  // Save (showing one on blur would move the button from under the pointer)
  for (const f of Object.values(fields)) {
    f.input.addEventListener("input", () => {
      const { errors } = form.values();
      for (const [k, g] of Object.entries(fields)) if (!errors[k] && !g.error.hidden) g.setError(null);
    });
  }
  form.el.addEventListener("submit", async (e) => {
    e.preventDefault();
    const { values, errors } = form.values();
    form.showErrors(errors);
    if (!values) {
      status.set("Fix the fields marked in red.", "error");
      const first = Object.keys(errors)[0];
      if (first) fields[first]?.input.focus();
      return;
    }
    submit.disabled = true;
    status.set("Saving…", "busy");
    try {
      await opts.onSubmit(values, form);
    } finally {
      submit.disabled = false;
    }
  });
  return form;
}
