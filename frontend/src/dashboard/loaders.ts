/** The dashboard's requests: one function per resource through the typed client (each
 * resolves to the response as `types.ts` types it or throws an `ApiError`, `unwrap`), and the
 * `Loader` that makes them for a mounted dashboard and dispatches what they answer. */
import { problemOf, unwrap, type Api } from "../api/client";
import { alertLabel } from "./alertList";
import type { FleetEvent } from "./model";
import { manifestsToLoad, refreshDue, type DashboardEvent, type DashboardState } from "./reducer";
import type { ContoursOut, EventOut, FixOut, FleetEntryOut, Manifest } from "./types";

export interface Source {
  /** the typed client (the operator's token attached) */
  api: Api;
  /** aborts every request when the dashboard unmounts */
  signal: AbortSignal;
}

/** Fix history loaded per drifter when the dashboard opens, s. */
export const HISTORY_S = 3 * 3600;
/** At most this many fixes of history per drifter (the track keeps `TRACK_LIMIT`). */
export const HISTORY_LIMIT = 4000;
/** Open events loaded at most. */
export const EVENTS_LIMIT = 1000;

/** The fleet summary of one mission (`GET /fleet`). */
export function loadFleet({ api, signal }: Source, missionId: number): Promise<FleetEntryOut[]> {
  return unwrap(api.GET("/api/v1/fleet", { params: { query: { mission_id: missionId } }, signal }));
}

/** Open events, newest first (`GET /events?open=true`). */
export function loadOpenEvents({ api, signal }: Source): Promise<EventOut[]> {
  return unwrap(api.GET("/api/v1/events", { params: { query: { open: true, limit: EVENTS_LIMIT } }, signal }));
}

/** A drifter's fixes since `lastMs - HISTORY_S` (`GET /drifters/{id}/fixes`). */
export async function loadHistory({ api, signal }: Source, drifterId: number, lastMs: number): Promise<FixOut[]> {
  const since = new Date(lastMs - HISTORY_S * 1000).toISOString();
  return unwrap(api.GET("/api/v1/drifters/{drifter_id}/fixes", { params: { path: { drifter_id: drifterId }, query: { since, limit: HISTORY_LIMIT } }, signal }));
}

/** The manifest a drifter is served (`GET /drifters/{id}/manifest`). */
export function loadManifest({ api, signal }: Source, drifterId: number): Promise<Manifest> {
  return unwrap(api.GET("/api/v1/drifters/{drifter_id}/manifest", { params: { path: { drifter_id: drifterId } }, signal }));
}

/** A policy's danger and target lines (`GET /policies/{id}/contours`, GeoJSON). */
export function loadContours({ api, signal }: Source, policyId: number): Promise<ContoursOut> {
  return unwrap(api.GET("/api/v1/policies/{policy_id}/contours", { params: { path: { policy_id: policyId } }, signal }));
}

/** The mission's path-choice names in its order (`GET /missions/{id}/path-choices`). */
export async function loadChoiceOrder({ api, signal }: Source, missionId: number): Promise<string[]> {
  const choices = await unwrap(api.GET("/api/v1/missions/{mission_id}/path-choices", { params: { path: { mission_id: missionId } }, signal }));
  return choices.map((c) => c.name);
}

/** The server's stale threshold (`GET /config`), s. */
export async function loadStaleAfter({ api, signal }: Source): Promise<number> {
  const config = await unwrap(api.GET("/api/v1/config", { signal }));
  return config.stale_after_s;
}

/** Mark an event as seen to (`POST /events/{id}/acknowledge`). */
export function acknowledgeEvent({ api, signal }: Source, eventId: number): Promise<EventOut> {
  return unwrap(api.POST("/api/v1/events/{event_id}/acknowledge", { params: { path: { event_id: eventId } }, signal }));
}

// ------------------------------------------------------------------ the dashboard's loader

/** Where the loader reads the state and sends what it learnt. */
export interface Store {
  readonly state: DashboardState;
  dispatch(event: DashboardEvent): void;
}

/** Histories loaded at once. */
const HISTORY_WORKERS = 3;

/** The requests of one mounted dashboard: each answer (or failure) becomes a `DashboardEvent`,
 * what to load next is read from the state (`manifestsToLoad`, `contourView`). Reloads asked
 * for by stream messages are coalesced. Errors go to `failed`, but for the settings (their
 * defaults stand). */
export class Loader {
  private historyWorkers = 0;
  private readonly timers = new Set<number>();
  /** the open events again, soon (an event message: the stream does not carry the id) */
  readonly reloadEvents = this.later(300, () => this.events());
  /** the summary again, soon (a fix of a drifter not shown, a reconnect) */
  readonly reloadFleet = this.later(500, () => this.fleet());

  constructor(
    private readonly source: Source,
    private readonly missionId: number,
    private readonly store: Store,
    private readonly failed: (err: unknown) => void,
    private readonly notify: (message: string) => void,
  ) {}

  /** Settings, then the summary and the events (the histories load behind them). */
  async start(): Promise<void> {
    await this.settings();
    await Promise.all([this.fleet(), this.events()]);
  }

  async settings(): Promise<void> {
    let staleAfterS: number | null = null;
    let choiceOrder: string[] | undefined;
    try {
      staleAfterS = await loadStaleAfter(this.source);
    } catch {
      /* the default threshold */
    }
    try {
      choiceOrder = await loadChoiceOrder(this.source, this.missionId);
    } catch {
      /* order of appearance */
    }
    this.store.dispatch({ type: "settingsLoaded", staleAfterS, choiceOrder });
  }

  /** The summary; then the manifests of path choices new to it and the histories of
   * drifters seen for the first time. */
  async fleet(): Promise<void> {
    this.store.dispatch({ type: "fleetLoaded", summary: await loadFleet(this.source, this.missionId) });
    for (const { pathChoice, drifterId } of manifestsToLoad(this.store.state)) void this.manifest(pathChoice, drifterId);
    while (this.historyWorkers < HISTORY_WORKERS && this.store.state.history.queue.length && !this.source.signal.aborted) void this.historyWorker();
  }

  async events(): Promise<void> {
    this.store.dispatch({ type: "eventsLoaded", events: await loadOpenEvents(this.source) });
  }

  /** The contours of policies in use and not loaded yet (`contourView(state).missing`). */
  contours(policyIds: Iterable<number>): void {
    for (const policyId of policyIds) void this.policyContours(policyId);
  }

  async acknowledge(e: FleetEvent): Promise<void> {
    this.store.dispatch({ type: "ackStarted", eventId: e.id });
    try {
      await acknowledgeEvent(this.source, e.id);
      const name = this.store.state.fleet.drifters.get(e.drifterId)?.name ?? e.drifterId;
      this.store.dispatch({ type: "ackDone", event: e });
      this.notify(`${alertLabel(e.kind)} alert of ${name} acknowledged.`);
    } catch (err) {
      if (problemOf(err).status === 404) {
        this.store.dispatch({ type: "ackGone", eventId: e.id }); // withdrawn by the server meanwhile
        this.reloadEvents();
      } else {
        this.store.dispatch({ type: "ackFailed", eventId: e.id });
        this.failed(err);
      }
    }
  }

  /** The periodic reload: the summary and events while fixes arrive and a little after
   * (`refreshDue`). */
  refresh(): void {
    const due = refreshDue(this.store.state);
    this.store.dispatch({ type: "refreshTick" });
    if (!due) return;
    this.fleet().catch(this.failed);
    this.events().catch(this.failed);
  }

  /** Cancel the pending reloads. */
  close(): void {
    for (const t of this.timers) globalThis.clearTimeout(t);
  }

  private async historyWorker(): Promise<void> {
    this.historyWorkers += 1;
    try {
      for (let id = this.store.state.history.queue[0]; id !== undefined; id = this.store.state.history.queue[0]) {
        this.store.dispatch({ type: "historyStarted", drifterId: id }); // off the queue first
        if (this.source.signal.aborted) break;
        const last = this.store.state.fleet.drifters.get(id)?.last;
        if (!last) continue;
        try {
          this.store.dispatch({ type: "historyLoaded", drifterId: id, fixes: await loadHistory(this.source, id, last.tMs) });
        } catch (err) {
          this.failed(err);
        }
      }
    } finally {
      this.historyWorkers -= 1;
    }
  }

  private async manifest(pathChoice: string, drifterId: number): Promise<void> {
    this.store.dispatch({ type: "manifestRequested", pathChoice }); // once per path choice: the manifest depends only on it
    try {
      this.store.dispatch({ type: "manifestLoaded", pathChoice, manifest: await loadManifest(this.source, drifterId) });
    } catch (err) {
      this.store.dispatch({ type: "manifestFailed", pathChoice });
      this.failed(err);
    }
  }

  private async policyContours(policyId: number): Promise<void> {
    this.store.dispatch({ type: "contoursRequested", policyId });
    try {
      this.store.dispatch({ type: "contoursLoaded", policyId, contours: await loadContours(this.source, policyId) });
    } catch (err) {
      this.store.dispatch({ type: "contoursFailed", policyId });
      this.failed(err);
    }
  }

  private later(ms: number, fn: () => Promise<void>): () => void {
    let pending = 0;
    return () => {
      if (pending || this.source.signal.aborted) return;
      pending = globalThis.setTimeout(() => {
        this.timers.delete(pending);
        pending = 0;
        fn().catch(this.failed);
      }, ms);
      this.timers.add(pending);
    };
  }
}
