/** The dashboard's requests, one function per resource, through the typed client. Each
 * resolves to the response as `types.ts` types it or throws an `ApiError` (`unwrap`). */
import { rawRequest, unwrap, type Api } from "../api/client";
import type { TokenStore } from "../api/token";
import type { ContoursOut, EventOut, FixOut, FleetEntryOut, Manifest } from "./types";

export interface Source {
  api: Api;
  tokens: TokenStore;
  /** aborts every request when the dashboard unmounts */
  signal: AbortSignal;
}

/** Fix history loaded per drifter when the dashboard opens, s. */
export const HISTORY_S = 3 * 3600;
/** At most this many fixes of history per drifter (the track keeps `TRACK_LIMIT`). */
export const HISTORY_LIMIT = 4000;
/** Open events loaded at most. */
export const EVENTS_LIMIT = 1000;

// The casts below name the shape of operations today's schema leaves untyped (types.ts).

/** The fleet summary of one mission (`GET /fleet`). */
export async function loadFleet({ api, signal }: Source, missionId: number): Promise<FleetEntryOut[]> {
  return (await unwrap(api.GET("/api/v1/fleet", { params: { query: { mission_id: missionId } }, signal }))) as FleetEntryOut[];
}

/** Open events, newest first (`GET /events?open=true`). */
export async function loadOpenEvents({ api, signal }: Source): Promise<EventOut[]> {
  return (await unwrap(api.GET("/api/v1/events", { params: { query: { open: true, limit: EVENTS_LIMIT } }, signal }))) as EventOut[];
}

/** A drifter's fixes since `lastMs - HISTORY_S` (`GET /drifters/{id}/fixes`). */
export async function loadHistory({ api, signal }: Source, drifterId: number, lastMs: number): Promise<FixOut[]> {
  const since = new Date(lastMs - HISTORY_S * 1000).toISOString();
  return (await unwrap(api.GET("/api/v1/drifters/{drifter_id}/fixes", { params: { path: { drifter_id: drifterId }, query: { since, limit: HISTORY_LIMIT } }, signal }))) as FixOut[];
}

/** The manifest a drifter is served (`GET /drifters/{id}/manifest`). */
export function loadManifest({ api, signal }: Source, drifterId: number): Promise<Manifest> {
  return unwrap(api.GET("/api/v1/drifters/{drifter_id}/manifest", { params: { path: { drifter_id: drifterId } }, signal }));
}

/** A policy's danger and target lines (`GET /policies/{id}/contours`, GeoJSON). */
export async function loadContours({ tokens, signal }: Source, policyId: number): Promise<ContoursOut> {
  const r = await rawRequest(tokens, `/api/v1/policies/${policyId}/contours`, { signal });
  return (await r.json()) as ContoursOut;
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
export async function acknowledgeEvent({ api, signal }: Source, eventId: number): Promise<EventOut> {
  return (await unwrap(api.POST("/api/v1/events/{event_id}/acknowledge", { params: { path: { event_id: eventId } }, signal }))) as EventOut;
}
