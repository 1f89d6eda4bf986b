import { describe, expect, it } from "vitest";
import { applyMessage, eventFromApi, fixFromApi, fleetFromSummary, insertFix, parseFix, parseStreamMessage, withHistory, type Fix, type FleetState } from "./model";
import type { FixOut, FleetEntryOut } from "./types";

const T0 = Date.parse("2026-12-16T12:00:00+00:00");
function fix(s: number, extra: Partial<Record<keyof FixOut, unknown>> = {}): FixOut {
  return { t: new Date(T0 + s * 1000).toISOString(), lat: 38.24 + s * 1e-5, lon: -121.52, mode: "drift", seq: s, policy_sha: "abc", battery_v: 12.1, hdop: 1, sats: 9, ...extra } as FixOut; // extra may be wrong on purpose (the stream is checked)
}
const F = (s: number, extra = {}) => parseFix(fix(s, extra))!;

function summary(): FleetEntryOut[] {
  return [
    { drifter_id: 1, name: "e-001", mission_id: 1, path_choice: "main", fixes: 3, last_fix: fix(4), mode: "drift", battery_v: 12.1, branch_reached: null, actuated_fraction: 0.25, alerts: { stale: 1 } },
    { drifter_id: 2, name: "e-002", mission_id: 1, path_choice: "side", fixes: 0, last_fix: null, mode: null, battery_v: null, branch_reached: null, actuated_fraction: 0, alerts: {} },
  ];
}

describe("fixes", () => {
  it("are read from the API's fix_json", () => {
    expect(fixFromApi(fix(0))).toEqual({ t: fix(0).t, tMs: T0, lat: 38.24, lon: -121.52, mode: "drift", seq: 0, policySha: "abc", batteryV: 12.1 });
    expect(fixFromApi(fix(0, { mode: "actuate", seq: null, policy_sha: null, battery_v: null }))).toMatchObject({ mode: "actuate", seq: null, policySha: null, batteryV: null });
  });

  it("from the stream are checked: what is not a fix is refused", () => {
    expect(F(0)).toMatchObject({ tMs: T0, lat: 38.24, mode: "drift", seq: 0, policySha: "abc", batteryV: 12.1 });
    for (const bad of [null, [], fix(0, { mode: "sail" }), fix(0, { lat: 91 }), fix(0, { lon: "x" }), fix(0, { t: "yesterday" }), fix(0, { lat: Number.NaN })]) {
      expect(parseFix(bad)).toBeNull();
    }
    expect(parseFix(fix(0, { seq: null, policy_sha: null, battery_v: null }))).toMatchObject({ seq: null, policySha: null, batteryV: null });
  });
});

describe("fleet state", () => {
  it("is built from the summary", () => {
    const fleet = fleetFromSummary(summary());
    expect([...fleet.drifters.keys()]).toEqual([1, 2]);
    const d = fleet.drifters.get(1)!;
    expect(d).toMatchObject({ name: "e-001", pathChoice: "main", fixCount: 3, actuatedFraction: 0.25, alerts: { stale: 1 } });
    expect(d.last?.seq).toBe(4);
    expect(d.track.map((f) => f.seq)).toEqual([4]);
    expect(fleet.drifters.get(2)!.last).toBeNull();
    expect(fleetFromSummary([]).drifters.size).toBe(0);
  });

  it("keeps loaded tracks across a summary reload", () => {
    let fleet = fleetFromSummary(summary());
    fleet.drifters.set(1, withHistory(fleet.drifters.get(1)!, [fix(1), fix(2), fix(3), fix(4)]));
    fleet = fleetFromSummary(summary(), fleet);
    expect(fleet.drifters.get(1)!.track.map((f) => f.seq)).toEqual([1, 2, 3, 4]);
  });

  it("moves a drifter on its newest fix by fix time, not arrival order", () => {
    let state: FleetState = fleetFromSummary(summary());
    const msg = (s: number) => parseStreamMessage({ event: "fix", data: JSON.stringify({ drifter_id: 1, drifter: "e-001", ...fix(s) }), id: "" })!;
    let r = applyMessage(state, msg(6));
    expect(r.changed).toBe(1);
    state = r.state;
    r = applyMessage(state, msg(5)); // late: joins the track, does not move the marker back
    state = r.state;
    const d = state.drifters.get(1)!;
    expect(d.last?.seq).toBe(6);
    expect(d.track.map((f) => f.seq)).toEqual([4, 5, 6]);
    expect(d.fixCount).toBe(5);
    const again = applyMessage(state, msg(5)); // a resend
    expect(again.state).toBe(state);
    expect(again.changed).toBeNull();
  });

  it("counts an event as an open alert and flags unknown drifters", () => {
    const state = fleetFromSummary(summary());
    const event = parseStreamMessage({ event: "event", data: '{"drifter_id":2,"drifter":"e-002","kind":"policy_mismatch","t":"2026-12-16T12:00:00+00:00","detail":{"reported":"00"}}', id: "" })!;
    const r = applyMessage(state, event);
    expect(r.state.drifters.get(2)!.alerts).toEqual({ policy_mismatch: 1 });
    expect(state.drifters.get(2)!.alerts).toEqual({}); // the old state is untouched
    const stranger = parseStreamMessage({ event: "fix", data: JSON.stringify({ drifter_id: 9, ...fix(1) }), id: "" })!;
    expect(applyMessage(state, stranger)).toMatchObject({ unknown: true, state });
  });

  it("ignores stream messages it does not understand", () => {
    for (const m of [
      { event: "fix", data: "not json" },
      { event: "fix", data: "[1]" },
      { event: "fix", data: '{"drifter_id":1}' },
      { event: "event", data: '{"drifter_id":1,"kind":"stale"}' },
      { event: "message", data: '{"drifter_id":1}' },
    ]) {
      expect(parseStreamMessage({ ...m, id: "" })).toBeNull();
    }
  });
});

describe("insertFix", () => {
  it("keeps fix-time order, drops duplicates and keeps only the newest `limit`", () => {
    let track: Fix[] = [];
    for (const s of [5, 1, 3, 3, 9, 7, 1]) track = insertFix(track, F(s), 4);
    expect(track.map((f) => f.seq)).toEqual([3, 5, 7, 9]);
    expect(insertFix(track, F(0), 4)).toBe(track); // older than all kept
    const tie = insertFix(track, F(5, { seq: 6 }), 4); // same time, another seq: both kept
    expect(tie.map((f) => f.seq)).toEqual([5, 6, 7, 9]);
  });
});

describe("events", () => {
  it("are read from /events", () => {
    const event = eventFromApi({ id: 3, drifter_id: 1, kind: "stale", t: "2026-12-16T12:00:00+00:00", detail: { age_s: 700 }, acknowledged_at: null, acknowledged_by: null });
    expect(event).toEqual({ id: 3, drifterId: 1, kind: "stale", t: "2026-12-16T12:00:00+00:00", detail: { age_s: 700 }, acknowledgedAt: null });
  });
});
