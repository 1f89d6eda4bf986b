/** The mission planner: the shared map on the left, the steps of planning on the right. */
import "@geoman-io/leaflet-geoman-free";
import "@geoman-io/leaflet-geoman-free/dist/leaflet-geoman.css";
import { problemOf } from "../api/client";
import type { Unmount, ViewContext } from "../context";
import { PLAN_SECTIONS, formatRoute, type PlanSection } from "../shell/router";
import { clear, h } from "../ui/dom";
import type { PlannerHooks, Section, SectionEnv } from "./section";
import { PlannerData } from "./store";
import { missionSection } from "./sections/mission";
import { regionsSection } from "./sections/regions";
import { pathsSection } from "./sections/paths";
import { windowsSection } from "./sections/windows";
import { solveSection } from "./sections/solve";
import { resultsSection } from "./sections/results";
import { simulateSection } from "./sections/simulate";
import { publishSection } from "./sections/publish";
import { regionsLayer } from "./regionsLayer";
import { jobPoller } from "./poller";
import { keepReadiness } from "./policySet";

export { mountNewMission } from "./newMission";

export interface PlannerHandle {
  unmount: Unmount;
  setSection(section: PlanSection): void;
}

const LABELS: Record<PlanSection, string> = {
  mission: "Mission",
  regions: "Regions",
  paths: "Paths",
  windows: "Windows",
  solve: "Solve",
  results: "Results",
  simulate: "Simulate",
  publish: "Publish",
};

const BUILDERS: Record<PlanSection, (env: SectionEnv) => Section> = {
  mission: missionSection,
  regions: regionsSection,
  paths: pathsSection,
  windows: windowsSection,
  solve: solveSection,
  results: resultsSection,
  simulate: simulateSection,
  publish: publishSection,
};

export function mountPlanner(el: HTMLElement, ctx: ViewContext, section: PlanSection, hooks: PlannerHooks): PlannerHandle {
  const mapEl = h("div", { class: "dn-map-el", role: "region", "aria-label": "Map" });
  const overlay = h("div", { class: "dn-map-overlay" });
  const tabs = h("div", { class: "dn-tabs", role: "tablist", "aria-label": "Planning steps" });
  const body = h("div", { class: "dn-panel-body" });
  const panel = h("aside", { class: "dn-panel", "aria-label": "Planner" }, tabs, body);
  const root = h("div", { class: "dn-planner" }, h("div", { class: "dn-map-wrap" }, mapEl, overlay), panel);
  clear(el, root);

  const map = ctx.createMap(mapEl);
  map.showMission(ctx.mission);
  map.fitMission();
  const data = new PlannerData(ctx);
  const go = (s: PlanSection) => {
    location.hash = formatRoute({ view: "plan", missionId: ctx.missionId, section: s });
  };
  const regions = regionsLayer({ map, data, ctx });
  let current: PlanSection | null = null;
  const poller = jobPoller(data, () => current === "solve" || current === "results", ctx.signal);
  const offReadiness = keepReadiness(data, (err) => {
    if (!ctx.signal.aborted) ctx.notify(problemOf(err).message, "error");
  });
  const env: SectionEnv = { ctx, data, map, overlay, go, hooks, regions, kickJobs: () => poller.kick() };
  const built = new Map<PlanSection, Section>();

  const tabEls = PLAN_SECTIONS.map((s, i) =>
    h(
      "a",
      { role: "tab", href: formatRoute({ view: "plan", missionId: ctx.missionId, section: s }), id: `dn-tab-${s}`, "aria-controls": `dn-section-${s}`, class: "dn-tab" },
      h("span", { class: "dn-tab-num", "aria-hidden": "true" }, String(i + 1)),
      LABELS[s],
    ),
  );
  clear(tabs, ...tabEls);
  // WAI-ARIA tabs: arrow keys, Home and End move between the steps
  tabs.addEventListener("keydown", (e: KeyboardEvent) => {
    const at = tabEls.indexOf(document.activeElement as HTMLAnchorElement);
    if (at < 0) return;
    const n = tabEls.length;
    const to = e.key === "ArrowRight" ? (at + 1) % n : e.key === "ArrowLeft" ? (at - 1 + n) % n : e.key === "Home" ? 0 : e.key === "End" ? n - 1 : -1;
    if (to < 0) return;
    e.preventDefault();
    tabEls[to]!.focus();
    go(PLAN_SECTIONS[to]!);
  });

  const setSection = (s: PlanSection) => {
    if (s === current) return;
    if (current) built.get(current)?.hide();
    let sec = built.get(s);
    if (!sec) {
      sec = BUILDERS[s](env);
      sec.el.id = `dn-section-${s}`;
      sec.el.setAttribute("role", "tabpanel");
      sec.el.setAttribute("aria-labelledby", `dn-tab-${s}`);
      sec.el.classList.add("dn-section");
      built.set(s, sec);
      body.append(sec.el);
    }
    for (const other of built.values()) other.el.hidden = other !== sec;
    tabEls.forEach((t, i) => {
      const on = PLAN_SECTIONS[i] === s;
      t.setAttribute("aria-selected", on ? "true" : "false");
      t.tabIndex = on ? 0 : -1;
    });
    current = s;
    regions.setMode(s === "regions" ? "edit" : s === "paths" ? "labels" : "quiet");
    sec.show();
  };

  // unsaved region edits: a dot on the Regions tab, and the browser asks before leaving
  const regionsTab = tabEls[PLAN_SECTIONS.indexOf("regions")]!;
  const offDirty = regions.onChange(() => {
    const dirty = regions.dirty();
    regionsTab.classList.toggle("dn-tab--dirty", dirty);
    regionsTab.title = dirty ? "Regions: unsaved changes" : "";
  });
  const beforeUnload = (e: BeforeUnloadEvent) => {
    if (regions.dirty()) e.preventDefault();
  };
  window.addEventListener("beforeunload", beforeUnload);

  // keep Leaflet's idea of its size right when the layout changes (tablet rotation, panel)
  const resize = new ResizeObserver(() => map.invalidate());
  resize.observe(mapEl);

  for (const r of ["regions", "choices", "windows", "policies", "jobs"] as const) {
    data.load(r).catch((err) => ctx.notify(String(err?.message ?? err), "error"));
  }
  setSection(section);

  return {
    setSection,
    unmount() {
      resize.disconnect();
      poller.stop();
      offReadiness();
      offDirty();
      window.removeEventListener("beforeunload", beforeUnload);
      for (const s of built.values()) s.destroy?.();
      regions.destroy();
      map.destroy();
      clear(el);
    },
  };
}
