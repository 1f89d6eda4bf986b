import { describe, expect, it } from "vitest";
import { freshness } from "./format";
import { parseStreamMessage, type StreamMessage } from "./model";
import { alertList, contourView, DEFAULT_STALE_AFTER_S, drifterList, initialState, manifestsToLoad, policyOf, reduce, refreshDue, type DashboardEvent, type DashboardState } from "./reducer";
import type { ContoursOut, EventOut, FixOut, FleetEntryOut, Manifest, ManifestEntry } from "./types";

const T0 = Date.parse("2026-12-16T12:00:00Z");
const iso = (s: number) => new Date(T0 + s * 1000).toISOString();
const fix = (s: number, extra: Partial<FixOut> = {}): FixOut => ({ t: iso(s), lat: 38.24 + s * 1e-5, lon: -121.52, mode: "drift", seq: s, policy_sha: null, battery_v: 12.1, hdop: 1, sats: 9, ...extra });
const entry = (id: number, name: string, pathChoice: string, last: FixOut | null, alerts: Record<string, number> = {}): FleetEntryOut => ({
  drifter_id: id, name, mission_id: 1, path_choice: pathChoice, fixes: last ? 1 : 0, last_fix: last, mode: last?.mode ?? null,
  battery_v: last?.battery_v ?? null, branch_reached: null, actuated_fraction: 0, alerts,
});
const event = (id: number, drifterId: number, kind: string, s: number): EventOut => ({ id, drifter_id: drifterId, kind, t: iso(s), detail: {}, acknowledged_at: null, acknowledged_by: null });
const streamed = (drifterId: number, data: Record<string, unknown>, type: "fix" | "event"): StreamMessage =>
  parseStreamMessage({ event: type, data: JSON.stringify({ drifter_id: drifterId, drifter: `d${drifterId}`, ...data }), id: "" })!;
const run = (events: DashboardEvent[], from: DashboardState = initialState()) => events.reduce(reduce, from);

/** Two drifters on "main" (one has reported, one not) and one on "side". */
const fleet = (alerts: Record<string, number> = {}): DashboardEvent => ({
  type: "fleetLoaded",
  summary: [entry(2, "e-10", "main", fix(0), alerts), entry(1, "e-9", "main", null), entry(3, "e-2", "side", fix(5, { mode: "actuate" }))],
});

describe("the dashboard reducer", () => {
  it("builds the fleet from the summary and queues each reporting drifter's history once", () => {
    const state = run([fleet()]);
    expect(drifterList(state).map((d) => d.name)).toEqual(["e-2", "e-9", "e-10"]);
    expect(state.history.queue).toEqual([2, 3]);
    const again = run([{ type: "historyStarted", drifterId: 2 }, fleet()], state);
    expect(again.history.queue).toEqual([3]); // the summary reloaded: nothing asked twice
    expect([...again.history.asked]).toEqual([2, 3]);
    const loaded = reduce(again, { type: "historyLoaded", drifterId: 2, fixes: [fix(-20), fix(-10), fix(0)] });
    expect(loaded.fleet.drifters.get(2)!.track.map((f) => f.seq)).toEqual([-20, -10, 0]);
    expect(again.fleet.drifters.get(2)!.track.map((f) => f.seq)).toEqual([0]); // states are never changed
    expect(reduce(loaded, { type: "historyLoaded", drifterId: 99, fixes: [fix(1)] })).toBe(loaded);
  });

  it("moves a drifter when a fix arrives and reloads the summary while fixes come and twice after", () => {
    const before = run([fleet()]);
    expect(refreshDue(before)).toBe(false);
    const after = reduce(before, { type: "streamMessage", message: streamed(2, { ...fix(30), mode: "actuate" }, "fix") });
    const d = after.fleet.drifters.get(2)!;
    expect(d.last).toMatchObject({ seq: 30, mode: "actuate" });
    expect(d.fixCount).toBe(2);
    expect(before.fleet.drifters.get(2)!.last?.seq).toBe(0);
    expect(reduce(after, { type: "streamMessage", message: streamed(2, fix(30), "fix") })).toBe(after); // a resend
    // One reload per tick while fixes arrive, then two more, then none.
    const due: boolean[] = [];
    let state = after;
    for (let k = 0; k < 5; k++) {
      due.push(refreshDue(state));
      state = reduce(state, { type: "refreshTick" });
    }
    expect(due).toEqual([true, true, true, false, false]);
    expect(reduce(state, { type: "refreshTick" })).toBe(state);
  });

  it("ignores stream messages about drifters it does not show", () => {
    const state = run([fleet()]);
    expect(reduce(state, { type: "streamMessage", message: streamed(9, fix(1), "fix") })).toBe(state);
  });

  it("shows a drifter going stale: the threshold from /config, the stale alert from the stream and /events", () => {
    let state = run([fleet(), { type: "settingsLoaded", staleAfterS: 300, choiceOrder: ["side", "main"] }]);
    expect(state.staleAfterS).toBe(300);
    expect(state.choiceOrder).toEqual(["side", "main"]);
    const last = state.fleet.drifters.get(2)!.last!;
    expect(freshness((T0 + 200_000 - last.tMs) / 1000, state.staleAfterS)).toBe("late");
    expect(freshness((T0 + 301_000 - last.tMs) / 1000, state.staleAfterS)).toBe("stale");
    state = reduce(state, { type: "streamMessage", message: streamed(2, { kind: "stale", t: iso(301), detail: { age_s: 301 } }, "event") });
    expect(state.fleet.drifters.get(2)!.alerts).toEqual({ stale: 1 });
    expect(alertList(state)).toEqual([]); // the stream carries no event id: the list waits for /events
    state = reduce(state, { type: "eventsLoaded", events: [event(7, 2, "stale", 301), event(8, 99, "stale", 301), event(9, 3, "danger", 302)] });
    expect(alertList(state).map((e) => e.id)).toEqual([7]); // another mission's drifter, not an alert kind
  });

  it("keeps the default threshold when /config gives none", () => {
    expect(run([{ type: "settingsLoaded", staleAfterS: null }]).staleAfterS).toBe(DEFAULT_STALE_AFTER_S);
    expect(initialState(120).staleAfterS).toBe(120);
  });

  it("takes an acknowledged alert off the list and its drifter's count", () => {
    const start = run([fleet({ policy_mismatch: 1, stale: 2 }), { type: "eventsLoaded", events: [event(7, 2, "stale", 10), event(8, 2, "policy_mismatch", 11), event(9, 2, "stale", 12)] }]);
    const busy = reduce(start, { type: "ackStarted", eventId: 8 });
    expect([...busy.acknowledging]).toEqual([8]);
    const [mismatch] = alertList(busy);
    expect(mismatch?.id).toBe(8); // most urgent kind first
    const done = reduce(busy, { type: "ackDone", event: mismatch! });
    expect(alertList(done).map((e) => e.id)).toEqual([9, 7]);
    expect(done.fleet.drifters.get(2)!.alerts).toEqual({ stale: 2 });
    expect(done.acknowledging.size).toBe(0);
    const stale = reduce(reduce(done, { type: "ackStarted", eventId: 9 }), { type: "ackDone", event: alertList(done)[0]! });
    expect(stale.fleet.drifters.get(2)!.alerts).toEqual({ stale: 1 });
    // Withdrawn by the server meanwhile (404): off the list, the counts wait for the summary.
    const gone = reduce(reduce(start, { type: "ackStarted", eventId: 7 }), { type: "ackGone", eventId: 7 });
    expect(alertList(gone).map((e) => e.id)).toEqual([8, 9]);
    expect(gone.fleet.drifters.get(2)!.alerts).toEqual({ policy_mismatch: 1, stale: 2 });
    expect(gone.acknowledging.size).toBe(0);
    // Refused: the alert stays and can be acknowledged again.
    const refused = reduce(reduce(start, { type: "ackStarted", eventId: 7 }), { type: "ackFailed", eventId: 7 });
    expect(alertList(refused).map((e) => e.id)).toEqual([8, 9, 7]);
    expect(refused.acknowledging.size).toBe(0);
  });

  it("loads one manifest per path choice, again after a failure", () => {
    let state = run([fleet()]);
    expect(manifestsToLoad(state)).toEqual([{ pathChoice: "main", drifterId: 2 }, { pathChoice: "side", drifterId: 3 }]);
    state = run([{ type: "manifestRequested", pathChoice: "main" }, { type: "manifestRequested", pathChoice: "side" }], state);
    expect(manifestsToLoad(state)).toEqual([]);
    state = reduce(state, { type: "manifestFailed", pathChoice: "side" });
    expect(manifestsToLoad(state)).toEqual([{ pathChoice: "side", drifterId: 3 }]);
  });

  it("follows a change of policy: the contours of the one in use, loaded once", () => {
    const policy = (window: string, policyId: number, sha256: string): ManifestEntry => ({
      window, validity: { kind: "time_of_day", start: 0, end: 86_399 }, policy_id: policyId, sha256, size: 1, url: "/x", created_at: iso(0), current: true, certified: true, feasible: true, overridden: false,
    });
    const manifest: Manifest = {
      drifter: "e-10", mission: "demo", path_choice: "main", publication_id: 1, missing: [],
      tidal_reference: { constituent: "M2", epoch: iso(0), epoch_unix_s: T0 / 1000, period_s: 44_714 },
      policies: [policy("ebb", 4, "AAAA1111"), policy("flood", 5, "bbbb2222")],
    };
    const summary: DashboardEvent = { type: "fleetLoaded", summary: [entry(2, "e-10", "main", fix(0, { policy_sha: "aaaa" }))] };
    let state = run([summary, { type: "manifestRequested", pathChoice: "main" }]);
    expect(contourView(state)).toEqual({ shown: new Map(), focus: null, missing: [] }); // the manifest is loading
    state = run([{ type: "manifestLoaded", pathChoice: "main", manifest }, { type: "selected", drifterId: 2 }], state);
    expect(policyOf(state, state.fleet.drifters.get(2)!)?.window).toBe("ebb");
    expect(contourView(state)).toEqual({ shown: new Map(), focus: 4, missing: [4] });
    state = reduce(state, { type: "contoursRequested", policyId: 4 });
    expect(contourView(state).missing).toEqual([]);
    const ebb: ContoursOut = { type: "FeatureCollection", features: [] };
    state = reduce(state, { type: "contoursLoaded", policyId: 4, contours: ebb });
    expect(contourView(state)).toEqual({ shown: new Map([[4, ebb]]), focus: 4, missing: [] });
    // The drifter reports it runs the flood policy now: its contours are wanted instead.
    state = reduce(state, { type: "streamMessage", message: streamed(2, fix(60, { policy_sha: "BBBB" }), "fix") });
    expect(policyOf(state, state.fleet.drifters.get(2)!)?.window).toBe("flood");
    expect(contourView(state)).toEqual({ shown: new Map(), focus: 5, missing: [5] });
    // A failed load is asked for again.
    state = run([{ type: "contoursRequested", policyId: 5 }, { type: "contoursFailed", policyId: 5 }], state);
    expect(contourView(state).missing).toEqual([5]);
    // A fix naming a file the manifest does not serve: no contours.
    state = reduce(state, { type: "streamMessage", message: streamed(2, fix(90, { policy_sha: "0bad" }), "fix") });
    expect(contourView(state)).toEqual({ shown: new Map(), focus: null, missing: [] });
  });

  it("remembers that the stream was live, for catching up after a reconnect", () => {
    const states = (["connecting", "reconnecting", "live", "reconnecting", "live"] as const).map((s) => s);
    const seen: boolean[] = [];
    let state = initialState();
    for (const s of states) {
      state = reduce(state, { type: "streamState", state: s });
      seen.push(state.stream.wasLive);
    }
    expect(seen).toEqual([false, false, true, true, true]);
    expect(state.stream.state).toBe("live");
  });

  it("changes nothing on a selection that stays", () => {
    const state = run([fleet(), { type: "selected", drifterId: 3 }]);
    expect(state.selected).toBe(3);
    expect(reduce(state, { type: "selected", drifterId: 3 })).toBe(state);
    expect(reduce(state, { type: "selected", drifterId: null }).selected).toBeNull();
  });
});
