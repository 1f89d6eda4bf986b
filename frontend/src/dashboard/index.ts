/** Live fleet dashboard: drifters on the map (heading, mode, age of the last fix), their
 * tracks, the contours of the policies they run, open alerts with acknowledge, counts per
 * branch and a detail panel, kept current by the server-sent-event stream without a reload.
 *
 * This module wires the parts together: the `reducer` holds the state (every change is a
 * `DashboardEvent` dispatched here), the `loaders` fetch it, the stream (`sse`, parsed by
 * `model`) and timers feed it, and the map `layers`, the `panel` and the `AlertList` draw it.
 * The pure parts have their unit tests beside them. */
import { problemOf } from "../api/client";
import type { Unmount, ViewContext } from "../context";
import { L } from "../map";
import { clear, h } from "../ui/dom";
import { AlertList, alertLabel } from "./alertList";
import "./dashboard.css";
import { branchCounts, branchCountText } from "./format";
import { FleetLayers } from "./layers";
import { acknowledgeEvent, loadChoiceOrder, loadContours, loadFleet, loadHistory, loadManifest, loadOpenEvents, loadStaleAfter, type Source } from "./loaders";
import { parseStreamMessage, type FleetEvent } from "./model";
import { DetailPanel, DrifterList } from "./panel";
import { alertList, contourView, drifterList, initialState, manifestsToLoad, policyOf, reduce, refreshDue, type DashboardEvent, type DashboardState } from "./reducer";
import { openSseStream, type StreamState } from "./sse";

const STATE_TEXT: Record<StreamState, string> = {
  connecting: "connecting…",
  live: "live",
  reconnecting: "reconnecting…",
  closed: "closed",
  refused: "not allowed",
};

/** Events that change nothing drawn (bookkeeping of requests and timers): no redraw. */
const QUIET = new Set<DashboardEvent["type"]>(["historyStarted", "manifestRequested", "manifestFailed", "contoursRequested", "contoursFailed", "streamState", "refreshTick"]);
/** Histories loaded at once. */
const HISTORY_WORKERS = 3;

export function mountDashboard(el: HTMLElement, ctx: ViewContext): Unmount {
  const { signal, missionId } = ctx;
  const source: Source = { api: ctx.api, tokens: ctx.tokens, signal };
  let state: DashboardState = initialState();

  // ---------------------------------------------------------------- skeleton
  const mapEl = h("div", { class: "dn-fleet-map", "data-testid": "fleet-map", role: "region", "aria-label": "Fleet map" });
  const liveEl = h("span", { class: "dn-live", "data-testid": "stream-state", "data-state": "connecting" }, STATE_TEXT.connecting);
  const branchesEl = h("p", { class: "dn-branches", "data-testid": "branch-counts" }, "…");
  const alerts = new AlertList({ acknowledge: (e) => void acknowledge(e), select: (id) => select(id, true) });
  const list = new DrifterList((id) => select(id === state.selected ? null : id, true));
  const detail = new DetailPanel(() => select(null));
  const panel = h(
    "aside",
    { class: "dn-fleet-panel", "data-testid": "fleet-panel", "aria-label": "Fleet" },
    h("header", { class: "dn-fleet-head" }, h("h2", null, "Fleet ", h("span", { class: "dn-fleet-mission" }, ctx.mission.name)), liveEl),
    h("section", { class: "dn-fleet-block" }, h("h3", null, "Branches"), branchesEl),
    h("section", { class: "dn-fleet-block" }, h("h3", null, "Alerts ", alerts.count), alerts.el),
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
  const layers = new FleetLayers(mm, (id) => select(id === state.selected ? null : id));
  addViewButtons(mm.map, {
    fleet: () => layers.fitFleet(state.fleet.drifters.values()) || ctx.notify("No drifter has reported a fix yet."),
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

  // ---------------------------------------------------------------- state and drawing
  function dispatch(event: DashboardEvent): void {
    const before = state;
    state = reduce(state, event);
    if (state === before) return;
    // The alert list is redrawn when its inputs change, not every frame.
    if (state.events !== before.events || state.acknowledging !== before.acknowledging || event.type === "fleetLoaded") drawAlerts();
    if (!QUIET.has(event.type)) render();
  }

  let frame = 0;
  function render(): void {
    if (frame || signal.aborted) return;
    frame = requestAnimationFrame(() => {
      frame = 0;
      draw();
    });
  }

  function draw(): void {
    const now = Date.now();
    const drifters = drifterList(state);
    layers.sync(drifters, now, state.staleAfterS);
    branchesEl.textContent = branchCountText(branchCounts(drifters, state.choiceOrder));
    const underway = drifters.filter((d) => d.last && !d.branchReached).length;
    branchesEl.title = underway ? `${underway} not in a branch region yet` : "";
    list.update(drifters, state.selected, now, state.staleAfterS);
    const d = state.selected === null ? undefined : state.fleet.drifters.get(state.selected);
    detail.update(d ? { drifter: d, inUse: policyOf(state, d), now } : null);
    const contours = contourView(state);
    for (const policyId of contours.missing) void fetchContours(policyId);
    layers.showContours(contours.shown, contours.focus);
  }

  function drawAlerts(): void {
    alerts.update(alertList(state), state.acknowledging, (id) => state.fleet.drifters.get(id)?.name);
  }

  function select(id: number | null, pan = false): void {
    layers.select(id);
    dispatch({ type: "selected", drifterId: id });
    const d = id === null ? undefined : state.fleet.drifters.get(id);
    if (d && pan) layers.panTo(d);
    render(); // the tracks are restyled even when the selection stays
  }

  // ---------------------------------------------------------------- loading
  const failed = (err: unknown) => {
    if (signal.aborted) return;
    ctx.notify(problemOf(err).message, "error");
  };

  async function fetchFleet(): Promise<void> {
    dispatch({ type: "fleetLoaded", summary: await loadFleet(source, missionId) });
    for (const { pathChoice, drifterId } of manifestsToLoad(state)) void fetchManifest(pathChoice, drifterId);
    // the tracks of drifters seen for the first time load behind it
    while (historyWorkers < HISTORY_WORKERS && state.history.queue.length && !signal.aborted) void historyWorker();
  }

  async function fetchEvents(): Promise<void> {
    dispatch({ type: "eventsLoaded", events: await loadOpenEvents(source) });
  }

  let historyWorkers = 0;
  async function historyWorker(): Promise<void> {
    historyWorkers += 1;
    try {
      for (let id = state.history.queue[0]; id !== undefined; id = state.history.queue[0]) {
        dispatch({ type: "historyStarted", drifterId: id }); // off the queue before anything else
        if (signal.aborted) break;
        const last = state.fleet.drifters.get(id)?.last;
        if (!last) continue;
        try {
          dispatch({ type: "historyLoaded", drifterId: id, fixes: await loadHistory(source, id, last.tMs) });
        } catch (err) {
          failed(err);
        }
      }
    } finally {
      historyWorkers -= 1;
    }
  }

  async function fetchManifest(pathChoice: string, drifterId: number): Promise<void> {
    dispatch({ type: "manifestRequested", pathChoice }); // once per path choice: the manifest depends only on it
    try {
      dispatch({ type: "manifestLoaded", pathChoice, manifest: await loadManifest(source, drifterId) });
    } catch (err) {
      dispatch({ type: "manifestFailed", pathChoice });
      failed(err);
    }
  }

  async function fetchContours(policyId: number): Promise<void> {
    dispatch({ type: "contoursRequested", policyId });
    try {
      dispatch({ type: "contoursLoaded", policyId, contours: await loadContours(source, policyId) });
    } catch (err) {
      dispatch({ type: "contoursFailed", policyId });
      failed(err);
    }
  }

  async function fetchSettings(): Promise<void> {
    let staleAfterS: number | null = null;
    let choiceOrder: string[] | undefined;
    try {
      staleAfterS = await loadStaleAfter(source);
    } catch {
      /* the default threshold */
    }
    try {
      choiceOrder = await loadChoiceOrder(source, missionId);
    } catch {
      /* order of appearance */
    }
    dispatch({ type: "settingsLoaded", staleAfterS, choiceOrder });
  }

  async function acknowledge(e: FleetEvent): Promise<void> {
    dispatch({ type: "ackStarted", eventId: e.id });
    try {
      await acknowledgeEvent(source, e.id);
      const name = state.fleet.drifters.get(e.drifterId)?.name ?? e.drifterId;
      dispatch({ type: "ackDone", event: e });
      ctx.notify(`${alertLabel(e.kind)} alert of ${name} acknowledged.`);
    } catch (err) {
      if (problemOf(err).status === 404) {
        dispatch({ type: "ackGone", eventId: e.id }); // withdrawn by the server meanwhile
        reloadEvents();
      } else {
        dispatch({ type: "ackFailed", eventId: e.id });
        failed(err);
      }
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
  const reloadEvents = later(300, fetchEvents);
  const reloadFleet = later(500, fetchFleet);

  const start = async () => {
    await fetchSettings();
    await Promise.all([fetchFleet(), fetchEvents()]);
  };
  start().catch(failed);

  const stream = openSseStream({
    url: "/api/v1/stream",
    token: () => ctx.tokens.get(),
    onState: (streamState, why) => {
      liveEl.dataset.state = streamState;
      liveEl.textContent = STATE_TEXT[streamState];
      liveEl.title = why ?? "";
      const reconnected = streamState === "live" && state.stream.wasLive;
      dispatch({ type: "streamState", state: streamState });
      if (reconnected) {
        reloadFleet(); // catch up with what was missed while disconnected
        reloadEvents();
      }
    },
    onMessage: (raw) => {
      const message = parseStreamMessage(raw);
      if (!message) return;
      if (message.type === "event") reloadEvents(); // the stream does not carry the event's id
      if (!state.fleet.drifters.has(message.drifterId)) {
        if (message.type === "fix") reloadFleet(); // a drifter registered since (or another mission's)
        return;
      }
      dispatch({ type: "streamMessage", message });
    },
  });

  // Ages tick every second. The summary (branch reached, time actuated) and the open events
  // are reloaded while fixes arrive and twice more after they stop: the server withdraws
  // events without a message (a stale drifter reporting again), once its deriver catches up.
  const tick = window.setInterval(() => render(), 1000);
  const refresh = window.setInterval(() => {
    const due = refreshDue(state);
    dispatch({ type: "refreshTick" });
    if (!due) return;
    fetchFleet().catch(failed);
    fetchEvents().catch(failed);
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
