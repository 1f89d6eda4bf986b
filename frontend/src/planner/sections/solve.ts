/** Step 5: run solves (one job per window × path choice), watch their progress, retry
 * failures, cancel what is queued. */
import { problemOf, unwrap, type Job } from "../../api/client";
import { formatDuration } from "../../map/colors";
import { clear, h, statusLine } from "../../ui/dom";
import { ACTIVE, clampPercent, jobSeconds, latestJobs, summarize } from "../jobs";
import { checkedEntry, entryFlags, flagLine, isOutdated, type Flag } from "../policySet";
import type { Section, SectionEnv } from "../section";

export function solveSection(env: SectionEnv): Section {
  const { ctx, data } = env;
  const winBox = h("div", { class: "dn-checks", role: "group", "aria-label": "Windows to solve" });
  const choiceBox = h("div", { class: "dn-checks", role: "group", "aria-label": "Path choices to solve" });
  const method = h("select", { id: "dn-method" }, h("option", { value: "levelset" }, "level set (HJ PDE, certified default)"), h("option", { value: "fast" }, "fast (preview only: over-estimates V_shore)"));
  const status = statusLine();
  const run = h("button", { type: "button", class: "dn-button dn-button--primary", onclick: () => void enqueue() }, "Run solves");
  const overall = h("progress", { max: 100, value: 0, "aria-label": "Overall solve progress", class: "dn-overall" });
  const overallText = h("span", { class: "dn-job-meta", "data-testid": "overall-progress" });
  const list = h("ul", { class: "dn-jobs", "aria-label": "Solve jobs" });
  const selected = { windows: new Set<string>(), choices: new Set<string>() };
  let known = { windows: new Set<string>(), choices: new Set<string>() };

  const checks = (box: HTMLElement, names: string[], set: Set<string>, what: string, seen: Set<string>) => {
    for (const n of names) if (!seen.has(n)) set.add(n); // new names start ticked
    for (const n of [...set]) if (!names.includes(n)) set.delete(n);
    clear(box, ...names.map((n) => {
      const cb = h("input", { type: "checkbox", checked: set.has(n), onchange: () => { if (cb.checked) set.add(n); else set.delete(n); } });
      return h("label", { class: "dn-check" }, cb, h("span", null, n), h("span", { class: "dn-visually-hidden" }, ` (${what})`));
    }));
    if (!names.length) box.append(h("span", { class: "dn-empty" }, `no ${what} yet`));
  };
  const renderChoices = () => {
    const ws = (data.get("windows") ?? []).map((w) => w.name);
    const cs = (data.get("choices") ?? []).map((c) => c.name);
    checks(winBox, ws, selected.windows, "window", known.windows);
    checks(choiceBox, cs, selected.choices, "path choice", known.choices);
    known = { windows: new Set(ws), choices: new Set(cs) };
  };

  /** Outdated: solved (or solving) from inputs the mission no longer has; a finished job's
   * policy, when it is the one a publication would freeze, also as the check finds it. */
  const jobFlags = (j: Job): Flag[] => {
    const check = data.get("readiness");
    const entry = checkedEntry(check, j.window, j.path_choice);
    const own = j.policy_id !== null && entry?.policy_id === j.policy_id ? entryFlags(entry).filter((f) => f !== "outdated") : [];
    return [...(isOutdated(check, j.window, j.path_choice, j.inputs_hash) ? ["outdated" as const] : []), ...own];
  };

  const jobRow = (j: Job, flags: Flag[]) => {
    const pct = j.status === "successful" ? 100 : clampPercent(j.progress);
    const title = `${j.window} × ${j.path_choice}`;
    const secs = jobSeconds(j);
    const meta = [
      j.reused ? "reused a stored policy" : null,
      secs !== null ? (ACTIVE.has(j.status) ? `running ${formatDuration(secs)}` : `took ${formatDuration(secs)}`) : null,
      j.attempts > 1 ? `attempt ${j.attempts} of ${j.max_attempts}` : null,
      j.method !== "levelset" ? j.method : null,
    ].filter(Boolean).join(" · ");
    return h("li", { class: `dn-job dn-job--${j.status}`, "data-job": String(j.id) },
      h("div", { class: "dn-job-head" },
        h("span", { class: "dn-job-title" }, title),
        h("span", { class: `dn-badge dn-badge--${j.status}` }, j.status),
        h("span", { class: "dn-job-pct", "aria-hidden": "true" }, `${pct} %`)),
      flags.map(flagLine),
      h("progress", { max: 100, value: pct, "aria-label": `Progress of ${title}`, "aria-valuetext": `${pct} %` }),
      meta ? h("div", { class: "dn-job-meta" }, meta) : null,
      j.error ? h("p", { class: "dn-job-error", role: j.status === "failed" ? "alert" : undefined }, j.error) : null,
      h("div", { class: "dn-actions" },
        j.status === "failed" || j.status === "dismissed" ? h("button", { type: "button", class: "dn-button", onclick: () => void act(j, "retry") }, `Retry ${title}`) : null,
        ACTIVE.has(j.status) ? h("button", { type: "button", class: "dn-button", onclick: () => void act(j, "cancel") }, `Cancel ${title}`) : null,
        j.status === "successful" && j.policy_id ? h("a", { class: "dn-button", href: `#/missions/${ctx.missionId}/plan/results`, onclick: () => sessionStorage.setItem("dn.results.pick", `${j.window}\u0000${j.path_choice}`) }, `Results of ${title}`) : null));
  };

  const renderJobs = () => {
    const order = { windows: (data.get("windows") ?? []).map((w) => w.name), choices: (data.get("choices") ?? []).map((c) => c.name) };
    const jobs = latestJobs(data.get("jobs") ?? [], order);
    const s = summarize(jobs);
    overall.value = s.percent;
    overall.setAttribute("aria-valuetext", `${s.percent} %`);
    overallText.textContent = jobs.length ? `${s.percent} % — ${s.successful} done, ${s.active} queued or running${s.failed ? `, ${s.failed} failed` : ""}` : "No solves yet.";
    // rebuild only the rows whose job changed: a button must not be replaced under the pointer
    const next = new Map<number, { sig: string; el: HTMLElement }>();
    const rows = jobs.map((j) => {
      const secs = ACTIVE.has(j.status) ? null : jobSeconds(j);
      const flags = jobFlags(j);
      const sig = JSON.stringify([j.status, j.progress, j.error, j.attempts, j.policy_id, j.reused, secs, ACTIVE.has(j.status) ? Math.floor((jobSeconds(j) ?? 0) / 5) : 0, flags]);
      const old = rowCache.get(j.id);
      const el = old && old.sig === sig ? old.el : jobRow(j, flags);
      next.set(j.id, { sig, el });
      return el;
    });
    rowCache = next;
    if (rows.length !== list.children.length || rows.some((r, i) => list.children[i] !== r)) clear(list, ...rows);
  };
  let rowCache = new Map<number, { sig: string; el: HTMLElement }>();

  const enqueue = async () => {
    if (!selected.windows.size || !selected.choices.size) {
      status.set("Tick at least one window and one path choice.", "error");
      return;
    }
    run.disabled = true;
    status.set("Queueing…", "busy");
    try {
      const r = await unwrap(ctx.api.POST("/api/v1/missions/{mission_id}/solves", {
        params: { path: { mission_id: ctx.missionId } },
        body: { windows: [...selected.windows], path_choices: [...selected.choices], method: method.value as "fast" | "levelset" },
      }));
      const reused = r.jobs.filter((j) => j.reused).length;
      status.set(`Queued ${r.jobs.length} job${r.jobs.length === 1 ? "" : "s"}${reused ? ` (${reused} reused a stored policy)` : ""}.`, "ok");
      await data.load("jobs");
      env.kickJobs();
    } catch (err) {
      status.set(problemOf(err).message, "error");
    } finally {
      run.disabled = false;
    }
  };

  const act = async (j: Job, what: "retry" | "cancel") => {
    try {
      const call = what === "retry"
        ? ctx.api.POST("/api/v1/jobs/{job_id}/retry", { params: { path: { job_id: j.id } } })
        : ctx.api.POST("/api/v1/jobs/{job_id}/cancel", { params: { path: { job_id: j.id } } });
      await unwrap(call);
      status.set(what === "retry" ? `Retrying ${j.window} × ${j.path_choice}.` : `Cancelled ${j.window} × ${j.path_choice}.`, "ok");
      await data.load("jobs");
      env.kickJobs();
    } catch (err) {
      status.set(problemOf(err).message, "error");
    }
  };

  const el = h("section", null,
    h("h2", null, "Solves"),
    h("p", { class: "dn-lead" }, "Each window × path choice is one job: V_shore, V_center and the heading are solved on the mission grid. Unchanged inputs reuse the stored policy."),
    h("fieldset", null, h("legend", null, "What to solve"),
      h("div", { class: "dn-field" }, h("span", { class: "dn-field-label" }, "Windows"), winBox),
      h("div", { class: "dn-field" }, h("span", { class: "dn-field-label" }, "Path choices"), choiceBox),
      h("div", { class: "dn-field" }, h("label", { for: "dn-method" }, "Method"), method)),
    h("div", { class: "dn-actions" }, run, status.el),
    h("div", { class: "dn-overall-wrap" }, overall, overallText),
    list);
  const offs = [data.watch("windows", () => { renderChoices(); renderJobs(); }), data.watch("choices", () => { renderChoices(); renderJobs(); }), data.watch("jobs", renderJobs), data.watch("readiness", renderJobs)];
  return {
    title: "Solve",
    el,
    show() {
      env.kickJobs();
    },
    hide() {},
    destroy() {
      offs.forEach((f) => f());
    },
  };
}
