/** Live fleet dashboard: drifters on the map (heading, mode, age of the last fix), their
 * tracks, the contours of the policies they run, open alerts with acknowledge, counts per
 * branch and a detail panel, kept current by the server-sent-event stream without a reload.
 *
 * This module wires the parts together: the `reducer` holds the state (every change is a
 * `DashboardEvent` dispatched here), the `Loader` (`loaders`) fetches it, the stream (`sse`,
 * parsed by `model`) and timers feed it, and the map `layers` and `controls`, the `panel` and
 * the `AlertList` draw it.
 * The pure parts have their unit tests beside them. */
import { problemOf } from "../api/client";
import type { Unmount, ViewContext } from "../context";
import { clear, h } from "../ui/dom";
import { AlertList } from "./alertList";
import { addLegend, addViewButtons } from "./controls";
import "./dashboard.css";
import { branchCounts, branchCountText } from "./format";
import { FleetLayers } from "./layers";
import { Loader } from "./loaders";
import { parseStreamMessage } from "./model";
import { DetailPanel, DrifterList } from "./panel";
import { alertList, contourView, drifterList, initialState, policyOf, reduce, type DashboardEvent, type DashboardState } from "./reducer";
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

export function mountDashboard(el: HTMLElement, ctx: ViewContext): Unmount {
  const { signal } = ctx;
  let state: DashboardState = initialState();

  // ---------------------------------------------------------------- skeleton
  const mapEl = h("div", { class: "dn-fleet-map", "data-testid": "fleet-map", role: "region", "aria-label": "Fleet map" });
  const liveEl = h("span", { class: "dn-live", "data-testid": "stream-state", "data-state": "connecting" }, STATE_TEXT.connecting);
  const branchesEl = h("p", { class: "dn-branches", "data-testid": "branch-counts" }, "…");
  const alerts = new AlertList({ acknowledge: (e) => void loader.acknowledge(e), select: (id) => select(id, true) });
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
    loader.contours(contours.missing);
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
  const loader = new Loader({ api: ctx.api, signal }, ctx.missionId, { get state() { return state; }, dispatch }, failed, (m) => ctx.notify(m));
  loader.start().catch(failed);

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
        loader.reloadFleet(); // catch up with what was missed while disconnected
        loader.reloadEvents();
      }
    },
    onMessage: (raw) => {
      const message = parseStreamMessage(raw);
      if (!message) return;
      if (message.type === "event") loader.reloadEvents(); // the stream does not carry the event's id
      if (!state.fleet.drifters.has(message.drifterId)) {
        if (message.type === "fix") loader.reloadFleet(); // a drifter registered since (or another mission's)
        return;
      }
      dispatch({ type: "streamMessage", message });
    },
  });

  // Ages tick every second. The summary (branch reached, time actuated) and the open events
  // are reloaded while fixes arrive and twice more after they stop: the server withdraws
  // events without a message (a stale drifter reporting again), once its deriver catches up.
  const tick = window.setInterval(() => render(), 1000);
  const refresh = window.setInterval(() => loader.refresh(), 10_000);

  return () => {
    stream.close();
    window.clearInterval(tick);
    window.clearInterval(refresh);
    loader.close();
    if (frame) cancelAnimationFrame(frame);
    resize.disconnect();
    mm.destroy();
    el.innerHTML = "";
  };
}
