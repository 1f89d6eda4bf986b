/** The Results step's "Margins" card: per policy set (tidal window) the design margins from
 * the mission's values and the robustness margin measured on request ("Measure margin"), with
 * the Simulate step's default fleet from the launch line picked there. */
import { problemOf, type Policy } from "../api/client";
import { clear, h } from "../ui/dom";
import { designMargins, marginView, type MarginEntry } from "./margins";
import { isOutdated, latestPolicies } from "./policySet";
import type { SectionEnv } from "./section";
import { countsProblem, defaultCounts, launchProblem, postSimulation, SIM_DEFAULTS, simulationBody, type Robustness } from "./simulation";

const finite = (x: unknown): number | null => (typeof x === "number" && Number.isFinite(x) ? x : null);

/** The bank push a stored policy's certificate was checked with, if it says. */
function pushOf(p: Policy): number | null {
  const cert = (p.feasibility as Record<string, unknown> | null)?.certificate;
  return typeof cert === "object" && cert !== null ? finite((cert as Record<string, unknown>).push_m_s) : null;
}

export function marginsCard(env: SectionEnv): { el: HTMLElement; render(): void; destroy(): void } {
  const { ctx, data } = env;
  const body = h("div");
  const el = h("section", { class: "dn-margins", "aria-label": "Margins per policy set", "data-testid": "margins" }, h("h3", null, "Margins per policy set"), body);

  /** The Simulate step's default fleet on this mission's path choices. */
  const fleet = () => {
    const counts = defaultCounts((data.get("choices") ?? []).map((c) => c.name));
    const maxDur = ctx.config.max_sim_duration_s;
    const durationS = maxDur ? Math.min(SIM_DEFAULTS.durationS, maxDur) : SIM_DEFAULTS.durationS;
    const total = Object.values(counts).reduce((a, b) => a + b, 0);
    const words = `${total} drifters (${Object.entries(counts).map(([c, n]) => `${n} on ${c}`).join(", ")}), ${durationS} s, seed ${SIM_DEFAULTS.seed}, no stress options`;
    return { counts, durationS, words };
  };

  const measure = async (window: string) => {
    const launchErr = launchProblem(data.launch);
    const f = fleet();
    const countErr = countsProblem(f.counts, ctx.config.max_sim_drifters);
    if (launchErr || countErr) return; // the card says why the buttons are disabled
    if (!data.margins.start(window)) return;
    try {
      const body = simulationBody({
        window,
        launch: data.launch,
        counts: f.counts,
        seed: SIM_DEFAULTS.seed,
        durationS: f.durationS,
        disturbance: SIM_DEFAULTS.disturbance,
        comparePassive: false, // the margin needs no passive baseline
        stress: {},
        robustnessMargin: true,
      });
      const r = await postSimulation(ctx.api, ctx.missionId, body, ctx.signal);
      if (!r.robustness) throw new Error("The server answered without a robustness margin.");
      data.margins.finish(window, {
        robustness: r.robustness as unknown as Robustness,
        design_b_max_m_s: r.design_b_max_m_s,
        policies: r.policies.map((p) => `${p.path_choice} #${p.policy_id}${p.current ? "" : " (stale)"}`).join(", "),
        fleet: f.words,
      });
    } catch (err) {
      data.margins.fail(window, problemOf(err).message);
    }
  };

  const measuredCell = (e: MarginEntry | undefined): HTMLElement => {
    if (!e) return h("span", { class: "dn-hint" }, "not measured");
    if (e.state === "measuring") return h("span", { class: "dn-status", "data-kind": "busy", role: "status" }, "Measuring… (about 8 rollouts: a minute or more)");
    if (e.state === "error") return h("span", { class: "dn-bad", role: "alert" }, `Could not measure: ${e.message}`);
    const m = marginView(e.result.robustness, e.result.design_b_max_m_s);
    return h("div", { "data-level": m.level },
      h("strong", { class: m.level === "ok" ? "dn-good" : "dn-bad", "data-testid": "margin-text" }, m.text),
      m.level !== "ok" ? " " : null,
      m.level !== "ok" ? h("span", { class: `dn-badge dn-badge--${m.level === "bad" ? "failed" : "changed"}` }, m.level === "bad" ? "no margin" : "below design") : null,
      m.note ? h("div", { class: "dn-hint" }, m.note) : null,
      h("div", { class: "dn-hint" }, `Measured with ${e.result.policies}; ${e.result.fleet}.`));
  };

  const render = () => {
    const mission = data.get("mission") ?? ctx.mission;
    const d = designMargins(mission);
    const windows = (data.get("windows") ?? []).map((w) => w.name);
    const choices = (data.get("choices") ?? []).map((c) => c.name);
    const latest = latestPolicies(data.get("policies") ?? []);
    const check = data.get("readiness");
    const f = fleet();
    const blocked = launchProblem(data.launch) ? "Pick a launch line in step 7 (Simulate) first: the margin is measured on a fleet launched from it." : countsProblem(f.counts, ctx.config.max_sim_drifters);
    const busy = data.margins.busy();
    const rows = windows.map((w) => {
      const e = data.margins.get(w);
      const ps = choices.map((c) => ({ c, p: latest.get(`${w}\u0000${c}`) ?? null }));
      const notes: string[] = [];
      for (const { c, p } of ps) {
        if (!p) continue;
        const push = pushOf(p);
        if (push !== null && Math.abs(push - d.push_m_s) > 1e-9) notes.push(`${c} #${p.id} was solved with a bank push of ${+push.toFixed(3)} m/s, not ${+d.push_m_s.toFixed(3)}: solve again.`);
        else if (isOutdated(check, w, c, p.inputs_hash)) notes.push(`${c} #${p.id} is outdated: inputs changed since its solve.`);
      }
      const running = e?.state === "measuring";
      return h("li", { class: "dn-job", "data-window": w },
        h("div", { class: "dn-job-head" },
          h("span", { class: "dn-job-title" }, `Window ${w}`),
          h("button", {
            type: "button", class: "dn-button", "aria-label": `Measure margin of ${w}`, disabled: busy || blocked !== null,
            title: blocked ?? (busy ? "A margin is being measured; one at a time." : "Bisect the worst-case wind (about 8 extra rollouts)"),
            onclick: () => void measure(w),
          }, running ? "Measuring…" : "Measure margin")),
        h("div", { class: "dn-job-meta" }, `Policies: ${ps.map(({ c, p }) => (p ? `${c} #${p.id}` : `${c}: none yet`)).join(", ")}`),
        ...notes.map((n) => h("div", { class: "dn-job-meta dn-bad" }, n)),
        h("div", { "data-testid": `margin-${w}`, "aria-busy": running ? "true" : "false" }, measuredCell(e)));
    });
    clear(body,
      h("p", null, "Bank push the solves assume (V_shore): ", h("strong", { "data-testid": "design-push" }, d.pushText)),
      h("p", { class: d.warning ? "dn-bad" : "" }, "Speed over wind and model error (V_center): ", h("strong", { "data-testid": "design-advantage" }, d.advantageText)),
      d.warning ? h("p", { class: "dn-bad", role: "alert" }, d.warning) : null,
      h("p", { class: "dn-hint" }, `Design margins from the mission's values (every window's solves use them). Measured: the largest worst-case wind speed at which no simulated drifter beaches — ${f.words}, from the Simulate step's launch line; about 8 extra rollouts.`),
      blocked ? h("p", { class: "dn-hint", "data-testid": "margin-blocked" }, blocked, " ", launchProblem(data.launch) ? h("button", { type: "button", class: "dn-icon-button", onclick: () => env.go("simulate") }, "Go to Simulate") : null) : null,
      windows.length ? h("ul", { class: "dn-jobs", "aria-label": "Robustness margins" }, ...rows) : h("p", { class: "dn-empty" }, "No tidal window yet."));
  };

  const offs = [data.margins.onChange(render), ...(["policies", "windows", "choices", "mission", "readiness"] as const).map((r) => data.watch(r, render))];
  render();
  return { el, render, destroy: () => offs.forEach((f) => f()) };
}
