/** The dashboard's view of the fleet: drifters with their tracks, fleet events, and the
 * messages of the live stream, built from the typed API responses (`types.ts`). Only what
 * arrives over the stream is validated here (`parseStreamMessage`): it is parsed from text. */
import type { SseMessage } from "./sse";
import type { EventOut, FixOut, FleetEntryOut } from "./types";

export type Mode = "drift" | "actuate";

export interface Fix {
  t: string;
  /** fix time, ms since the epoch */
  tMs: number;
  lat: number;
  lon: number;
  mode: Mode;
  seq: number | null;
  policySha: string | null;
  batteryV: number | null;
}

export interface DrifterState {
  id: number;
  name: string;
  pathChoice: string;
  /** fixes stored on the server (the summary's count, plus those streamed since) */
  fixCount: number;
  last: Fix | null;
  /** the newest fixes in fix-time order (a window of the track, not all of it) */
  track: Fix[];
  branchReached: string | null;
  actuatedFraction: number | null;
  /** open alerts by kind, as the fleet summary counts them */
  alerts: Record<string, number>;
}

export interface FleetState {
  /** by drifter id, in the summary's order */
  drifters: Map<number, DrifterState>;
}

export interface FleetEvent {
  id: number;
  drifterId: number;
  kind: string;
  t: string;
  detail: Record<string, unknown>;
  acknowledgedAt: string | null;
}

export type StreamMessage =
  | { type: "fix"; drifterId: number; name: string; fix: Fix }
  | { type: "event"; drifterId: number; name: string; kind: string; t: string; detail: Record<string, unknown> };

/** How many fixes of each track the dashboard keeps in memory. */
export const TRACK_LIMIT = 4000;

const isRecord = (x: unknown): x is Record<string, unknown> => typeof x === "object" && x !== null && !Array.isArray(x);
const num = (x: unknown): number | null => (typeof x === "number" && Number.isFinite(x) ? x : null);
const str = (x: unknown): string | null => (typeof x === "string" ? x : null);

/** A fix of the API (`fix_json`, typed): fix time parsed, camelCase. */
export function fixFromApi(f: FixOut): Fix {
  return {
    t: f.t,
    tMs: Date.parse(f.t),
    lat: f.lat,
    lon: f.lon,
    mode: f.mode,
    seq: f.seq,
    policySha: f.policy_sha,
    batteryV: f.battery_v,
  };
}

/** A fix as the stream sends it (`fix_json` in the message's data), or null if it is not one. */
export function parseFix(x: unknown): Fix | null {
  if (!isRecord(x)) return null;
  const t = str(x.t);
  const tMs = t === null ? NaN : Date.parse(t);
  const lat = num(x.lat);
  const lon = num(x.lon);
  if (t === null || !Number.isFinite(tMs) || lat === null || lon === null) return null;
  if (Math.abs(lat) > 90 || Math.abs(lon) > 180) return null;
  if (x.mode !== "drift" && x.mode !== "actuate") return null;
  return {
    t,
    tMs,
    lat,
    lon,
    mode: x.mode,
    seq: num(x.seq),
    policySha: str(x.policy_sha),
    batteryV: num(x.battery_v),
  };
}

/** The fleet summary (`GET /fleet`) as dashboard state. `previous` keeps the tracks already
 * loaded. */
export function fleetFromSummary(summary: readonly FleetEntryOut[], previous?: FleetState): FleetState {
  const drifters = new Map<number, DrifterState>();
  for (const item of summary) {
    const last = item.last_fix ? fixFromApi(item.last_fix) : null;
    const old = previous?.drifters.get(item.drifter_id);
    const alerts: Record<string, number> = {};
    for (const [kind, count] of Object.entries(item.alerts)) if (count > 0) alerts[kind] = count;
    let state: DrifterState = {
      id: item.drifter_id,
      name: item.name,
      pathChoice: item.path_choice,
      fixCount: item.fixes,
      last: null,
      track: old?.track ?? [],
      branchReached: item.branch_reached,
      actuatedFraction: item.actuated_fraction,
      alerts,
    };
    state.last = newest(state.track.at(-1) ?? null, last);
    if (last) state = { ...state, track: insertFix(state.track, last) };
    drifters.set(state.id, state);
  }
  return { drifters };
}

function newest(a: Fix | null, b: Fix | null): Fix | null {
  if (!a) return b;
  if (!b) return a;
  return compareFixes(b, a) > 0 ? b : a;
}

/** Fix-time order; the sequence number breaks ties (a fix without one sorts first). */
export function compareFixes(a: Fix, b: Fix): number {
  return a.tMs - b.tMs || (a.seq ?? -1) - (b.seq ?? -1);
}

/** `track` with `fix` inserted in fix-time order; the same fix (time and seq) twice is kept
 * once, and at most `limit` of the newest fixes are kept. Returns `track` itself when nothing
 * changed. */
export function insertFix(track: readonly Fix[], fix: Fix, limit = TRACK_LIMIT): Fix[] {
  let lo = 0;
  let hi = track.length;
  while (lo < hi) {
    const mid = (lo + hi) >> 1;
    if (compareFixes(track[mid]!, fix) < 0) lo = mid + 1;
    else hi = mid;
  }
  const at = track[lo];
  if (at && compareFixes(at, fix) === 0) return track as Fix[];
  if (track.length >= limit && lo === 0) return track as Fix[]; // older than everything kept
  const out = [...track.slice(0, lo), fix, ...track.slice(lo)];
  return out.length > limit ? out.slice(out.length - limit) : out;
}

/** Merge a loaded history (`GET /drifters/{id}/fixes`) into a drifter's track. */
export function withHistory(drifter: DrifterState, fixes: readonly FixOut[], limit = TRACK_LIMIT): DrifterState {
  const merged = [...drifter.track, ...fixes.map(fixFromApi)].sort(compareFixes);
  const track: Fix[] = [];
  for (const f of merged) {
    const prev = track.at(-1);
    if (!prev || compareFixes(prev, f) !== 0) track.push(f);
  }
  const kept = track.length > limit ? track.slice(track.length - limit) : track;
  return { ...drifter, track: kept, last: newest(drifter.last, kept.at(-1) ?? null) };
}

/** A stream message (`event: fix` / `event: event`), or null for anything else. */
export function parseStreamMessage(message: SseMessage): StreamMessage | null {
  let data: unknown;
  try {
    data = JSON.parse(message.data);
  } catch {
    return null;
  }
  if (!isRecord(data)) return null;
  const drifterId = num(data.drifter_id);
  if (drifterId === null) return null;
  const name = str(data.drifter) ?? `#${drifterId}`;
  if (message.event === "fix") {
    const fix = parseFix(data);
    return fix ? { type: "fix", drifterId, name, fix } : null;
  }
  if (message.event === "event") {
    const kind = str(data.kind);
    const t = str(data.t);
    if (!kind || !t) return null;
    return { type: "event", drifterId, name, kind, t, detail: isRecord(data.detail) ? data.detail : {} };
  }
  return null;
}

export interface Applied {
  state: FleetState;
  /** the drifter the message was about is not in the state (a new drifter: reload the summary) */
  unknown: boolean;
  /** the drifter that changed, if any */
  changed: number | null;
}

/** Apply one stream message. A fix moves the drifter only if it is its newest by fix time (a
 * late fix joins the track where it belongs); an event adds to its open alerts. */
export function applyMessage(state: FleetState, message: StreamMessage): Applied {
  const drifter = state.drifters.get(message.drifterId);
  if (!drifter) return { state, unknown: true, changed: null };
  let next: DrifterState;
  if (message.type === "fix") {
    const track = insertFix(drifter.track, message.fix);
    if (track === drifter.track) return { state, unknown: false, changed: null }; // a duplicate
    next = { ...drifter, track, fixCount: drifter.fixCount + 1, last: newest(drifter.last, message.fix) };
  } else {
    next = { ...drifter, alerts: { ...drifter.alerts, [message.kind]: (drifter.alerts[message.kind] ?? 0) + 1 } };
  }
  const drifters = new Map(state.drifters);
  drifters.set(drifter.id, next);
  return { state: { drifters }, unknown: false, changed: drifter.id };
}

/** An event of the API (`GET /events`) as a dashboard object. */
export function eventFromApi(e: EventOut): FleetEvent {
  return { id: e.id, drifterId: e.drifter_id, kind: e.kind, t: e.t, detail: e.detail, acknowledgedAt: e.acknowledged_at };
}
