/** Live fleet dashboard: drifters on the map (heading, mode, age of the last fix), their
 * tracks, the contours of the policies they run, open alerts with acknowledge, counts per
 * branch and a detail panel, kept current by the server-sent-event stream without a reload.
 *
 * The pure parts are beside it, each with its unit tests: `sse` (stream parser and reconnect),
 * `model` (state and the reducer applying stream messages), `format`, `track`, `alerts`,
 * `policy`. */
import { problemOf, rawRequest, unwrap } from "../api/client";
import type { Unmount, ViewContext } from "../context";
import { L } from "../map";
import { clear, h } from "../ui/dom";
import { ALERT_LABELS, describeAlert, isAlertKind, openAlerts } from "./alerts";
import "./dashboard.css";
import { branchCounts, branchCountText, formatClock } from "./format";
import { FleetLayers } from "./layers";
import { DetailPanel, DrifterList } from "./panel";
import { applyMessage, fleetFromSummary, parseEvents, parseStreamMessage, withHistory, type DrifterState, type FleetEvent, type FleetState } from "./model";
import { parseManifest, policyInUse, type ManifestPolicy } from "./policy";
import { openSseStream, type StreamState } from "./sse";

/** Fix history loaded per drifter when the dashboard opens. */
const HISTORY_S = 3 * 3600;
const STATE_TEXT: Record<StreamState, string> = {
  connecting: "connecting…",
  live: "live",
  reconnecting: "reconnecting…",
  closed: "closed",
  refused: "not allowed",
};

export function mountDashboard(el: HTMLElement, ctx: ViewContext): Unmount {
  const { api, signal } = ctx;
  const missionId = ctx.missionId;
  let fleet: FleetState = { drifters: new Map() };
  let events: FleetEvent[] = [];
  let choiceOrder: string[] = [];
  let staleAfterS = 600;
  let selected: number | null = null;
  const manifests = new Map<string, ManifestPolicy[]>(); // by path choice
  const contours = new Map<number, unknown>(); // by policy id
  const acknowledging = new Set<number>();

  // ---------------------------------------------------------------- skeleton
  const mapEl = h("div", { class: "dn-fleet-map", "data-testid": "fleet-map", role: "region", "aria-label": "Fleet map" });
  const liveEl = h("span", { class: "dn-live", "data-testid": "stream-state", "data-state": "connecting" }, STATE_TEXT.connecting);
  const branchesEl = h("p", { class: "dn-branches", "data-testid": "branch-counts" }, "…");
  const alertCount = h("span", { class: "dn-count", "data-testid": "alert-count" }, "0");
  const alertsEl = h("ul", { class: "dn-alerts", "data-testid": "alerts", "aria-live": "polite" });
  const list = new DrifterList((id) => select(id === selected ? null : id, true));
  const detail = new DetailPanel(() => select(null));
  const panel = h(
    "aside",
    { class: "dn-fleet-panel", "data-testid": "fleet-panel", "aria-label": "Fleet" },
    h("header", { class: "dn-fleet-head" }, h("h2", null, "Fleet ", h("span", { class: "dn-fleet-mission" }, ctx.mission.name)), liveEl),
    h("section", { class: "dn-fleet-block" }, h("h3", null, "Branches"), branchesEl),
    h("section", { class: "dn-fleet-block" }, h("h3", null, "Alerts ", alertCount), alertsEl),
    h(
      "section",
      { class: "dn-fleet-block" },
      h("h3", null, "Drifters"),
      h("div", { class: "dn-table-wrap" }, list.el),
    ),
    detail.el,
  );
  clear(el, h("section", { class: "dn-fleet", "data-testid": "dashboard" }, mapEl, panel));

  const mm = ctx.createMap(mapEl);
  mm.showMission(ctx.mission);
  addLegend(mm.map);
  const layers = new FleetLayers(mm, (id) => select(id === selected ? null : id));
  addViewButtons(mm.map, {
    fleet: () => layers.fitFleet(fleet.drifters.values()) || ctx.notify("No drifter has reported a fix yet."),
    mission: () => mm.fitMission(),
  });
  // Leaflet reads its size once: refit when the container first gets one, follow later changes.
  let fitted = false;
  const resize = new ResizeObserver(() => {
    mm.invalidate();
    if (!fitted && mapEl.clientWidth > 0 && mapEl.clientHeight > 0) {
      fitted = true;
      mm.fitMission();
    }
  });
  resize.observe(mapEl);

  // ---------------------------------------------------------------- rendering
  let frame = 0;
  const render = () => {
    if (frame || signal.aborted) return;
    frame = requestAnimationFrame(() => {
      frame = 0;
      draw();
    });
  };

  function mine(): DrifterState[] {
    return [...fleet.drifters.values()].sort((a, b) => a.name.localeCompare(b.name, undefined, { numeric: true }));
  }

  function draw(): void {
    const now = Date.now();
    const drifters = mine();
    layers.sync(drifters, now, staleAfterS);
    branchesEl.textContent = branchCountText(branchCounts(drifters, choiceOrder));
    const underway = drifters.filter((d) => d.last && !d.branchReached).length;
    branchesEl.title = underway ? `${underway} not in a branch region yet` : "";
    drawPanel(drifters, now);
    drawContours();
  }

  function drawPanel(drifters: DrifterState[], now: number): void {
    list.update(drifters, selected, now, staleAfterS);
    const d = selected === null ? undefined : fleet.drifters.get(selected);
    detail.update(d ? { drifter: d, inUse: policyInUse(manifests.get(d.pathChoice) ?? [], d.last), now } : null);
  }

  // Alert items are kept by event id and only added, moved or removed, so a click on
  // Acknowledge is never lost to a redraw.
  const alertItems = new Map<number, { li: HTMLLIElement; ack: HTMLButtonElement }>();
  const noAlerts = h("li", { class: "dn-alert dn-alert--none" }, "No open alerts.");
  const moreAlerts = h("li", { class: "dn-muted" });

  function alertItem(e: FleetEvent): { li: HTMLLIElement; ack: HTMLButtonElement } {
    const d = fleet.drifters.get(e.drifterId);
    const kind = isAlertKind(e.kind) ? e.kind : "stale";
    const ack = h("button", { type: "button", class: "dn-button dn-ack", onclick: () => void acknowledge(e) }, "Acknowledge");
    const li = h(
      "li",
      { class: `dn-alert dn-alert--${e.kind}`, "data-event-id": String(e.id), "data-kind": e.kind, "data-testid": "alert" },
      h("div", { class: "dn-alert-head" }, h("strong", null, ALERT_LABELS[kind]), " ", h("button", { type: "button", class: "dn-link-button", onclick: () => select(e.drifterId, true) }, d?.name ?? `#${e.drifterId}`), h("span", { class: "dn-muted" }, ` ${formatClock(e.t)}`)),
      h("p", null, describeAlert(e)),
      ack,
    );
    return { li, ack };
  }

  function drawAlerts(): void {
    const ids = new Set(fleet.drifters.keys());
    const open = openAlerts(events).filter((e) => ids.has(e.drifterId));
    alertCount.textContent = String(open.length);
    alertCount.dataset.count = String(open.length);
    const shown = open.slice(0, 100);
    const keep = new Set(shown.map((e) => e.id));
    for (const [id, item] of alertItems) {
      if (!keep.has(id)) {
        item.li.remove();
        alertItems.delete(id);
      }
    }
    noAlerts.remove();
    moreAlerts.remove();
    shown.forEach((e, index) => {
      let item = alertItems.get(e.id);
      if (!item) alertItems.set(e.id, (item = alertItem(e)));
      const busy = acknowledging.has(e.id);
      item.ack.disabled = busy;
      item.ack.textContent = busy ? "Acknowledging…" : "Acknowledge";
      if (alertsEl.children[index] !== item.li) alertsEl.insertBefore(item.li, alertsEl.children[index] ?? null);
    });
    if (!shown.length) alertsEl.append(noAlerts);
    if (open.length > shown.length) {
      moreAlerts.textContent = `and ${open.length - shown.length} more`;
      alertsEl.append(moreAlerts);
    }
  }

  function drawContours(): void {
    const wanted = new Map<number, unknown>();
    let focus: number | null = null;
    for (const d of fleet.drifters.values()) {
      const p = policyInUse(manifests.get(d.pathChoice) ?? [], d.last);
      if (!p) continue;
      if (d.id === selected) focus = p.policyId;
      const geo = contours.get(p.policyId);
      if (geo) wanted.set(p.policyId, geo);
      else if (!contours.has(p.policyId)) void loadContours(p.policyId);
    }
    layers.showContours(wanted, focus);
  }

  function select(id: number | null, pan = false): void {
    selected = id;
    layers.select(id);
    const d = id === null ? undefined : fleet.drifters.get(id);
    if (d && pan) layers.panTo(d);
    render();
  }

  // ---------------------------------------------------------------- loading
  const failed = (err: unknown) => {
    if (signal.aborted) return;
    ctx.notify(problemOf(err).message, "error");
  };

  async function loadFleet(): Promise<void> {
    const body = await unwrap(api.GET("/api/v1/fleet", { params: { query: { mission_id: missionId } }, signal }));
    fleet = fleetFromSummary(body, fleet);
    for (const d of fleet.drifters.values()) {
      if (!manifests.has(d.pathChoice)) void loadManifest(d);
      if (d.last && !historyAsked.has(d.id)) {
        historyAsked.add(d.id); // a drifter seen for the first time: its track so far
        historyQueue.push(d.id);
      }
    }
    while (historyWorkers < 3 && historyQueue.length) void historyWorker();
    render();
    drawAlerts();
  }

  async function loadEvents(): Promise<void> {
    const body = await unwrap(api.GET("/api/v1/events", { params: { query: { open: true, limit: 1000 } }, signal }));
    events = parseEvents(body);
    drawAlerts();
  }

  const historyAsked = new Set<number>();
  const historyQueue: number[] = [];
  let historyWorkers = 0;
  async function historyWorker(): Promise<void> {
    historyWorkers += 1;
    try {
      for (let id = historyQueue.shift(); id !== undefined && !signal.aborted; id = historyQueue.shift()) {
        const d = fleet.drifters.get(id);
        if (d) await loadHistory(d).catch(failed);
      }
    } finally {
      historyWorkers -= 1;
    }
  }

  async function loadHistory(d: DrifterState): Promise<void> {
    if (!d.last) return;
    const since = new Date(d.last.tMs - HISTORY_S * 1000).toISOString();
    const body = await unwrap(api.GET("/api/v1/drifters/{drifter_id}/fixes", { params: { path: { drifter_id: d.id }, query: { since, limit: 4000 } }, signal }));
    const current = fleet.drifters.get(d.id);
    if (!current) return;
    const drifters = new Map(fleet.drifters);
    drifters.set(d.id, withHistory(current, body));
    fleet = { drifters };
    render();
  }

  async function loadManifest(d: DrifterState): Promise<void> {
    manifests.set(d.pathChoice, []); // once per path choice: the manifest depends only on it
    try {
      const body = await unwrap(api.GET("/api/v1/drifters/{drifter_id}/manifest", { params: { path: { drifter_id: d.id } }, signal }));
      manifests.set(d.pathChoice, parseManifest(body));
      render();
    } catch (err) {
      manifests.delete(d.pathChoice);
      failed(err);
    }
  }

  async function loadContours(policyId: number): Promise<void> {
    contours.set(policyId, null);
    try {
      const r = await rawRequest(ctx.tokens, `/api/v1/policies/${policyId}/contours`, { signal });
      contours.set(policyId, await r.json());
      render();
    } catch (err) {
      contours.delete(policyId);
      failed(err);
    }
  }

  async function loadSettings(): Promise<void> {
    try {
      const r = await fetch("/api/v1/config", { signal });
      const body: unknown = r.ok ? await r.json() : null;
      const s = typeof body === "object" && body !== null ? (body as Record<string, unknown>).stale_after_s : null;
      if (typeof s === "number" && s > 0) staleAfterS = s;
    } catch {
      /* the default threshold */
    }
    try {
      const choices = await unwrap(api.GET("/api/v1/missions/{mission_id}/path-choices", { params: { path: { mission_id: missionId } }, signal }));
      choiceOrder = choices.map((c) => c.name);
    } catch {
      /* order of appearance */
    }
  }

  async function acknowledge(e: FleetEvent): Promise<void> {
    acknowledging.add(e.id);
    drawAlerts();
    try {
      await unwrap(api.POST("/api/v1/events/{event_id}/acknowledge", { params: { path: { event_id: e.id } }, signal }));
      events = events.filter((x) => x.id !== e.id);
      const d = fleet.drifters.get(e.drifterId);
      if (d && d.alerts[e.kind]) {
        const alerts = { ...d.alerts, [e.kind]: d.alerts[e.kind]! - 1 };
        if (!alerts[e.kind]) delete alerts[e.kind];
        const drifters = new Map(fleet.drifters);
        drifters.set(d.id, { ...d, alerts });
        fleet = { drifters };
      }
      ctx.notify(`${ALERT_LABELS[isAlertKind(e.kind) ? e.kind : "stale"]} alert of ${d?.name ?? e.drifterId} acknowledged.`);
    } catch (err) {
      if (problemOf(err).status === 404) {
        events = events.filter((x) => x.id !== e.id); // withdrawn by the server meanwhile
        reloadEvents();
      } else failed(err);
    } finally {
      acknowledging.delete(e.id);
      drawAlerts();
      render();
    }
  }

  // Reloads asked for by stream messages, coalesced.
  const timers = new Set<number>();
  function later(ms: number, fn: () => Promise<void>): () => void {
    let pending = 0;
    return () => {
      if (pending || signal.aborted) return;
      pending = window.setTimeout(() => {
        timers.delete(pending);
        pending = 0;
        fn().catch(failed);
      }, ms);
      timers.add(pending);
    };
  }
  const reloadEvents = later(300, loadEvents);
  const reloadFleet = later(500, loadFleet);
  let fixesSinceSummary = 0;

  const start = async () => {
    await loadSettings();
    await Promise.all([loadFleet(), loadEvents()]); // the fleet's histories load behind it
  };
  start().catch(failed);

  let wasLive = false;
  const stream = openSseStream({
    url: "/api/v1/stream",
    token: () => ctx.tokens.get(),
    onState: (state, detail) => {
      liveEl.dataset.state = state;
      liveEl.textContent = STATE_TEXT[state];
      liveEl.title = detail ?? "";
      if (state === "live" && wasLive) {
        reloadFleet(); // catch up with what was missed while disconnected
        reloadEvents();
      }
      if (state === "live") wasLive = true;
    },
    onMessage: (message) => {
      const parsed = parseStreamMessage(message);
      if (!parsed) return;
      const applied = applyMessage(fleet, parsed);
      if (parsed.type === "event") reloadEvents(); // the stream does not carry the event's id
      if (applied.unknown) {
        if (parsed.type === "fix") reloadFleet(); // a drifter registered since (or another mission's)
        return;
      }
      fleet = applied.state;
      if (parsed.type === "fix" && applied.changed !== null) fixesSinceSummary += 1;
      render();
    },
  });

  // Ages tick every second. The summary (branch reached, time actuated) and the open events
  // are reloaded while fixes arrive and twice more after they stop: the server withdraws
  // events without a message (a stale drifter reporting again), once its deriver catches up.
  const tick = window.setInterval(() => render(), 1000);
  let tail = 0;
  const refresh = window.setInterval(() => {
    if (fixesSinceSummary > 0) {
      fixesSinceSummary = 0;
      tail = 2;
    } else if (tail > 0) tail -= 1;
    else return;
    loadFleet().catch(failed);
    loadEvents().catch(failed);
  }, 10_000);

  return () => {
    stream.close();
    window.clearInterval(tick);
    window.clearInterval(refresh);
    for (const t of timers) window.clearTimeout(t);
    if (frame) cancelAnimationFrame(frame);
    resize.disconnect();
    mm.destroy();
    el.innerHTML = "";
  };
}

function addLegend(map: L.Map): void {
  const Legend = L.Control.extend({
    onAdd: () => {
      const div = L.DomUtil.create("div", "dn-legend");
      div.setAttribute("data-testid", "fleet-legend");
      div.innerHTML =
        '<span><i class="dn-key dn-key--drift"></i>drifting</span><span><i class="dn-key dn-key--actuate"></i>actuating</span>' +
        '<span><i class="dn-key dn-key--danger"></i>danger line</span><span><i class="dn-key dn-key--target"></i>target line</span>';
      return div;
    },
  });
  new Legend({ position: "topright" }).addTo(map);
}

/** "Fleet" and "Mission" buttons under the zoom control: fit the view to either. */
function addViewButtons(map: L.Map, fit: { fleet: () => unknown; mission: () => unknown }): void {
  const Buttons = L.Control.extend({
    onAdd: () => {
      const div = L.DomUtil.create("div", "leaflet-bar dn-view-buttons");
      const button = (text: string, title: string, onClick: () => unknown) => {
        const b = L.DomUtil.create("button", "dn-view-button", div);
        b.type = "button";
        b.textContent = text;
        b.title = title;
        b.setAttribute("aria-label", title);
        L.DomEvent.on(b, "click", (e) => {
          L.DomEvent.stop(e);
          onClick();
        });
      };
      button("Fleet", "Show the whole fleet", fit.fleet);
      button("Mission", "Show the whole mission", fit.mission);
      L.DomEvent.disableClickPropagation(div);
      return div;
    },
  });
  new Buttons({ position: "topleft" }).addTo(map);
}
