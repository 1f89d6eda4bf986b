/** Step 1: the mission's parameters (PATCH) and its grid. */
import { problemOf, unwrap, type Mission } from "../../api/client";
import { clear, h } from "../../ui/dom";
import { MISSION_FIELDS, missionForm } from "../missionForm";
import type { Section, SectionEnv } from "../section";

export function missionSection(env: SectionEnv): Section {
  const { ctx, data } = env;
  const summary = h("dl", { class: "dn-summary", "aria-label": "Grid" });
  const showSummary = (m: Mission) =>
    clear(
      summary,
      h("dt", null, "UTM zone"), h("dd", null, `${m.utm_zone} (EPSG:${m.epsg})`),
      h("dt", null, "Grid"), h("dd", { "data-testid": "grid-size" }, `${m.grid.nx} × ${m.grid.ny} cells of ${m.grid.dx} m (${m.grid.cells.toLocaleString("en")} cells)`),
    );
  const form = missionForm({
    mission: ctx.mission,
    creating: false,
    maxCells: ctx.config.max_cells,
    submitLabel: "Save mission",
    async onSubmit(values, f) {
      const { name: _name, ...patch } = values;
      void _name;
      try {
        const m = await unwrap(ctx.api.PATCH("/api/v1/missions/{mission_id}", { params: { path: { mission_id: ctx.missionId } }, body: patch }), MISSION_FIELDS);
        data.set("mission", m);
        env.hooks.missionChanged(m);
        f.status.set("Saved. Solve again to use the new parameters.", "ok");
      } catch (err) {
        const p = problemOf(err);
        f.showErrors(p.fields);
        f.status.set(p.message, "error");
      }
    },
  });
  const del = h("button", {
    type: "button",
    class: "dn-button dn-button--danger",
    onclick: async () => {
      if (!window.confirm(`Delete mission ${ctx.mission.name} with its regions, windows, jobs and policies?`)) return;
      try {
        await unwrap(ctx.api.DELETE("/api/v1/missions/{mission_id}", { params: { path: { mission_id: ctx.missionId } } }));
        ctx.notify(`Mission ${ctx.mission.name} deleted.`);
        env.hooks.missionDeleted();
      } catch (err) {
        ctx.notify(problemOf(err).message, "error");
      }
    },
  }, "Delete mission…");
  const el = h(
    "section",
    null,
    h("h2", null, "Mission"),
    h("p", { class: "dn-lead" }, "Speeds and thresholds of the policy. The water outline is drawn in light blue; the dashed box is the modelled reach."),
    summary,
    form.el,
    h("details", { class: "dn-danger-zone" }, h("summary", null, "Delete this mission"), del),
  );
  const unwatch = data.watch("mission", showSummary);
  return { title: "Mission", el, show() {}, hide() {}, destroy: unwatch };
}
