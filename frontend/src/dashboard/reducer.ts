/** The dashboard's state and the one function that changes it: `reduce(state, event)` is pure
 * (no DOM, no fetch, the state given is never changed), so every change the page goes through
 * (a load answered, a stream message, a click) is an event here and can be tested as data.
 * `index.ts` dispatches the events and draws the state; the selectors below say what to draw
 * and what to load next. */
import { openAlerts } from "./alerts";
import { applyMessage, eventFromApi, fleetFromSummary, withHistory, type DrifterState, type FleetEvent, type FleetState, type StreamMessage } from "./model";
import { manifestPolicies, policyInUse, type ManifestPolicy } from "./policy";
import type { StreamState } from "./sse";
import type { ContoursOut, EventOut, FixOut, FleetEntryOut, Manifest } from "./types";

/** The server's stale threshold until `/config` says otherwise, s. */
export const DEFAULT_STALE_AFTER_S = 600;

export interface DashboardState {
  fleet: FleetState;
  /** open events as last loaded (the stream does not carry event ids) */
  events: readonly FleetEvent[];
  /** the mission's path choices in its order, for the branch counts */
  choiceOrder: readonly string[];
  staleAfterS: number;
  selected: number | null;
  /** by path choice (the manifest depends only on it); null while it loads */
  manifests: ReadonlyMap<string, readonly ManifestPolicy[] | null>;
  /** by policy id; null while they load */
  contours: ReadonlyMap<number, ContoursOut | null>;
  /** events whose acknowledgement is on its way */
  acknowledging: ReadonlySet<number>;
  history: {
    /** drifters whose track so far was asked for (once each) */
    asked: ReadonlySet<number>;
    /** of those, the ones not loading yet, first come first */
    queue: readonly number[];
  };
  stream: { state: StreamState; wasLive: boolean };
  /** the summary and events are reloaded while fixes arrive and `tail` times more after */
  refresh: { fixesSinceSummary: number; tail: number };
}

export type DashboardEvent =
  | { type: "settingsLoaded"; staleAfterS?: number | null; choiceOrder?: readonly string[] }
  | { type: "fleetLoaded"; summary: readonly FleetEntryOut[] }
  | { type: "eventsLoaded"; events: readonly EventOut[] }
  | { type: "historyStarted"; drifterId: number }
  | { type: "historyLoaded"; drifterId: number; fixes: readonly FixOut[] }
  | { type: "manifestRequested"; pathChoice: string }
  | { type: "manifestLoaded"; pathChoice: string; manifest: Manifest }
  | { type: "manifestFailed"; pathChoice: string }
  | { type: "contoursRequested"; policyId: number }
  | { type: "contoursLoaded"; policyId: number; contours: ContoursOut }
  | { type: "contoursFailed"; policyId: number }
  | { type: "ackStarted"; eventId: number }
  /** acknowledged: the alert leaves and its drifter counts one open alert of its kind less */
  | { type: "ackDone"; event: FleetEvent }
  /** the server no longer has the event (withdrawn meanwhile): the alert leaves */
  | { type: "ackGone"; eventId: number }
  | { type: "ackFailed"; eventId: number }
  | { type: "streamState"; state: StreamState }
  | { type: "streamMessage"; message: StreamMessage }
  | { type: "selected"; drifterId: number | null }
  /** the periodic summary reload's clock: see `refreshDue` */
  | { type: "refreshTick" };

/** How many reloads follow the last fix (the server withdraws events without a message, once
 * its deriver catches up). */
export const REFRESH_TAIL = 2;

export function initialState(staleAfterS: number | null = null): DashboardState {
  return {
    fleet: { drifters: new Map() },
    events: [],
    choiceOrder: [],
    staleAfterS: staleAfterS !== null && staleAfterS > 0 ? staleAfterS : DEFAULT_STALE_AFTER_S,
    selected: null,
    manifests: new Map(),
    contours: new Map(),
    acknowledging: new Set(),
    history: { asked: new Set(), queue: [] },
    stream: { state: "connecting", wasLive: false },
    refresh: { fixesSinceSummary: 0, tail: 0 },
  };
}

const withKey = <K, V>(map: ReadonlyMap<K, V>, key: K, value: V): Map<K, V> => new Map(map).set(key, value);
const withoutKey = <K, V>(map: ReadonlyMap<K, V>, key: K): Map<K, V> => {
  const out = new Map(map);
  out.delete(key);
  return out;
};
const withoutEvent = (events: readonly FleetEvent[], id: number) => events.filter((e) => e.id !== id);
const withoutAck = (state: DashboardState, id: number): ReadonlySet<number> => {
  if (!state.acknowledging.has(id)) return state.acknowledging;
  const out = new Set(state.acknowledging);
  out.delete(id);
  return out;
};

/** The state after `event`; `state` itself when nothing changed. */
export function reduce(state: DashboardState, event: DashboardEvent): DashboardState {
  switch (event.type) {
    case "settingsLoaded": {
      const s = event.staleAfterS;
      return {
        ...state,
        staleAfterS: typeof s === "number" && s > 0 ? s : state.staleAfterS,
        choiceOrder: event.choiceOrder ?? state.choiceOrder,
      };
    }
    case "fleetLoaded": {
      const fleet = fleetFromSummary(event.summary, state.fleet);
      // A drifter seen with a fix for the first time: its track so far is to be loaded.
      const fresh = [...fleet.drifters.values()].filter((d) => d.last && !state.history.asked.has(d.id)).map((d) => d.id);
      const history = fresh.length ? { asked: new Set([...state.history.asked, ...fresh]), queue: [...state.history.queue, ...fresh] } : state.history;
      return { ...state, fleet, history };
    }
    case "eventsLoaded":
      return { ...state, events: event.events.map(eventFromApi) };
    case "historyStarted":
      return { ...state, history: { ...state.history, queue: state.history.queue.filter((id) => id !== event.drifterId) } };
    case "historyLoaded": {
      const d = state.fleet.drifters.get(event.drifterId);
      if (!d) return state;
      return { ...state, fleet: { drifters: withKey(state.fleet.drifters, d.id, withHistory(d, event.fixes)) } };
    }
    case "manifestRequested":
      return { ...state, manifests: withKey(state.manifests, event.pathChoice, null) };
    case "manifestLoaded":
      return { ...state, manifests: withKey(state.manifests, event.pathChoice, manifestPolicies(event.manifest)) };
    case "manifestFailed":
      return { ...state, manifests: withoutKey(state.manifests, event.pathChoice) };
    case "contoursRequested":
      return { ...state, contours: withKey(state.contours, event.policyId, null) };
    case "contoursLoaded":
      return { ...state, contours: withKey(state.contours, event.policyId, event.contours) };
    case "contoursFailed":
      return { ...state, contours: withoutKey(state.contours, event.policyId) };
    case "ackStarted":
      return { ...state, acknowledging: new Set(state.acknowledging).add(event.eventId) };
    case "ackDone": {
      const e = event.event;
      let fleet = state.fleet;
      const d = fleet.drifters.get(e.drifterId);
      const count = d?.alerts[e.kind];
      if (d && count) {
        const alerts = { ...d.alerts, [e.kind]: count - 1 };
        if (!alerts[e.kind]) delete alerts[e.kind];
        fleet = { drifters: withKey(fleet.drifters, d.id, { ...d, alerts }) };
      }
      return { ...state, fleet, events: withoutEvent(state.events, e.id), acknowledging: withoutAck(state, e.id) };
    }
    case "ackGone":
      return { ...state, events: withoutEvent(state.events, event.eventId), acknowledging: withoutAck(state, event.eventId) };
    case "ackFailed":
      return { ...state, acknowledging: withoutAck(state, event.eventId) };
    case "streamState":
      return { ...state, stream: { state: event.state, wasLive: state.stream.wasLive || event.state === "live" } };
    case "streamMessage": {
      const applied = applyMessage(state.fleet, event.message);
      if (applied.unknown || applied.state === state.fleet) return state;
      const fixes = state.refresh.fixesSinceSummary + (event.message.type === "fix" && applied.changed !== null ? 1 : 0);
      return { ...state, fleet: applied.state, refresh: { ...state.refresh, fixesSinceSummary: fixes } };
    }
    case "selected":
      return event.drifterId === state.selected ? state : { ...state, selected: event.drifterId };
    case "refreshTick": {
      const { fixesSinceSummary, tail } = state.refresh;
      if (fixesSinceSummary > 0) return { ...state, refresh: { fixesSinceSummary: 0, tail: REFRESH_TAIL } };
      if (tail > 0) return { ...state, refresh: { fixesSinceSummary: 0, tail: tail - 1 } };
      return state;
    }
  }
}

// ------------------------------------------------------------------------------ selectors

/** Whether the next `refreshTick` comes with a reload of the summary and the events: fixes
 * arrived since the last, or the tail after them is not over. */
export function refreshDue(state: DashboardState): boolean {
  return state.refresh.fixesSinceSummary > 0 || state.refresh.tail > 0;
}

/** The drifters by name (numbers in names in numeric order). */
export function drifterList(state: DashboardState): DrifterState[] {
  return [...state.fleet.drifters.values()].sort((a, b) => a.name.localeCompare(b.name, undefined, { numeric: true }));
}

/** The open alerts of this fleet's drifters, most urgent first (`openAlerts`). */
export function alertList(state: DashboardState): FleetEvent[] {
  return openAlerts(state.events).filter((e) => state.fleet.drifters.has(e.drifterId));
}

/** The policy `drifter` runs by its last fix, as far as its manifest is loaded. */
export function policyOf(state: DashboardState, drifter: DrifterState): ManifestPolicy | null {
  return policyInUse(state.manifests.get(drifter.pathChoice) ?? [], drifter.last);
}

/** The manifests to load: one drifter of each path choice that has none yet (loaded, loading
 * or failed since the last summary). */
export function manifestsToLoad(state: DashboardState): { pathChoice: string; drifterId: number }[] {
  const out = new Map<string, number>();
  for (const d of state.fleet.drifters.values()) if (!state.manifests.has(d.pathChoice) && !out.has(d.pathChoice)) out.set(d.pathChoice, d.id);
  return [...out].map(([pathChoice, drifterId]) => ({ pathChoice, drifterId }));
}

export interface ContourView {
  /** the loaded contours of the policies the drifters run, by policy id */
  shown: Map<number, ContoursOut>;
  /** the selected drifter's policy */
  focus: number | null;
  /** policies in use whose contours are neither loaded nor loading */
  missing: number[];
}

export function contourView(state: DashboardState): ContourView {
  const shown = new Map<number, ContoursOut>();
  const missing = new Set<number>();
  let focus: number | null = null;
  for (const d of state.fleet.drifters.values()) {
    const p = policyOf(state, d);
    if (!p) continue;
    if (d.id === state.selected) focus = p.policyId;
    const geo = state.contours.get(p.policyId);
    if (geo) shown.set(p.policyId, geo);
    else if (!state.contours.has(p.policyId)) missing.add(p.policyId);
  }
  return { shown, focus, missing: [...missing] };
}
