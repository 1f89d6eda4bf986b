import { describe, expect, it } from "vitest";
import type { Policy, Window } from "../api/client";
import { designMargins, MarginStore, marginKey, marginView, type Measured } from "./margins";
import { defaultCounts, simulationBody } from "./simulation";

const demo = { a_max: 0.45, b_max: 0.1, a_push: 0.1, model_error: 0.05 };
const base = { margin_m_s: 0.11171875, beached_above_m_s: 0.116015625, tolerance_m_s: 0.005, upper_m_s: 0.55, capped: false, beached_without_wind: false, rollouts: 8 };

describe("designMargins", () => {
  it("gives the push ā_push + δ and the advantage ā − b̄ − δ from the mission's values", () => {
    const d = designMargins(demo);
    expect(d.push_m_s).toBeCloseTo(0.15, 12);
    expect(d.advantage_m_s).toBeCloseTo(0.3, 12);
    expect(d.pushText).toBe("0.15 m/s (ā_push 0.1 + δ 0.05)");
    expect(d.advantageText).toBe("0.3 m/s (ā 0.45 − b̄ 0.1 − δ 0.05)");
    expect(d.warning).toBeNull();
  });
  it("warns when there is no speed advantage", () => {
    expect(designMargins({ ...demo, b_max: 0.4 }).warning).toMatch(/No speed advantage/);
  });
});

describe("marginView", () => {
  it("gives the margin next to the design b̄", () => {
    const m = marginView(base, 0.1);
    expect(m.text).toBe("0.112 m/s worst-case wind (design b̄ 0.1 m/s)");
    expect(m.level).toBe("ok");
    expect(m.note).toMatch(/a drifter beached at 0.116 m\/s \(8 rollouts, to 0.005 m\/s\)/);
  });
  it("warns plainly when the margin is below the design b̄", () => {
    const m = marginView({ ...base, margin_m_s: 0.0859375, beached_above_m_s: 0.08984375 }, 0.1);
    expect(m.text).toBe("0.086 m/s worst-case wind (design b̄ 0.1 m/s)");
    expect(m.level).toBe("warn");
    expect(m.note).toMatch(/^Below the design b̄: .* beached at 0.090 m\/s\.$/);
    // a bracket around b̄ is said to contain it
    expect(marginView({ ...base, margin_m_s: 0.0977, beached_above_m_s: 0.1016 }, 0.1).note).toMatch(/bracket, to 0.005 m\/s, contains b̄/);
  });
  it("says when the margin is capped", () => {
    const m = marginView({ ...base, margin_m_s: 0.55, beached_above_m_s: null, capped: true, rollouts: 1 }, 0.1);
    expect(m.text).toBe("at least 0.550 m/s worst-case wind (design b̄ 0.1 m/s)");
    expect(m.level).toBe("ok");
    expect(m.note).toMatch(/^Capped: no drifter beached at the strongest worst-case wind tried \(0.550 m\/s\)/);
  });
  it("says when a drifter beaches without wind", () => {
    const m = marginView({ ...base, margin_m_s: 0, beached_above_m_s: 0, beached_without_wind: true }, 0.1);
    expect(m.text).toBe("0 m/s worst-case wind (design b̄ 0.1 m/s)");
    expect(m.level).toBe("bad");
    expect(m.note).toMatch(/Zero margin: a drifter beaches even without wind/);
  });
});

const policy = (id: number, window: string, path_choice: string) => ({ id, window, path_choice }) as Policy;
const windows = [{ name: "ebb", flow: { kind: "synthetic", discharge: 100 }, validity: { kind: "time_of_day" } }, { name: "flood", flow: { kind: "synthetic", discharge: -50 }, validity: { kind: "time_of_day" } }] as unknown as Window[];
const result: Measured = { robustness: base, design_b_max_m_s: 0.1, policies: "main #1, side #2", fleet: "10 drifters" };

describe("MarginStore", () => {
  const setup = () => {
    const state = { policies: [policy(1, "ebb", "main"), policy(2, "ebb", "side"), policy(3, "flood", "main")], mission: { ...demo }, windows };
    const store = new MarginStore((w) => marginKey(w, state.policies, state.mission, state.windows));
    return { state, store };
  };

  it("keeps a window's margin while its policies stay, and drops it on a new solve", () => {
    const { state, store } = setup();
    expect(store.start("ebb")).toBe(true);
    expect(store.busy()).toBe(true);
    expect(store.start("flood")).toBe(false); // one at a time
    store.finish("ebb", result);
    expect(store.get("ebb")).toMatchObject({ state: "measured", result });
    expect(store.busy()).toBe(false);
    expect(store.start("flood")).toBe(true);
    store.finish("flood", result);

    state.policies = [...state.policies, policy(4, "flood", "side")]; // another window's solve
    store.revalidate();
    expect(store.get("ebb")?.state).toBe("measured");
    expect(store.get("flood")).toBeUndefined();

    state.policies = [...state.policies, policy(5, "ebb", "main")]; // a new solve of ebb
    let told = 0;
    store.onChange(() => told++);
    store.revalidate();
    expect(store.get("ebb")).toBeUndefined();
    expect(told).toBe(1);
  });

  it("drops the margins when the mission's speeds or the window's current change", () => {
    const { state, store } = setup();
    store.start("ebb");
    store.finish("ebb", result);
    state.mission = { ...demo, model_error: 0.1 };
    store.revalidate();
    expect(store.get("ebb")).toBeUndefined();
    store.start("ebb");
    store.finish("ebb", result);
    state.windows = [{ ...windows[0]!, flow: { kind: "synthetic", discharge: 120 } } as unknown as Window, windows[1]!];
    store.revalidate();
    expect(store.get("ebb")).toBeUndefined();
  });

  it("refuses an answer measured on policies replaced meanwhile", () => {
    const { state, store } = setup();
    store.start("ebb");
    state.policies = [...state.policies, policy(5, "ebb", "side")];
    store.revalidate(); // the running measurement is kept running
    expect(store.get("ebb")?.state).toBe("measuring");
    store.finish("ebb", result);
    expect(store.get("ebb")).toMatchObject({ state: "error", message: expect.stringMatching(/changed while the margin was measured/) });
    state.policies = [...state.policies, policy(6, "ebb", "side")];
    store.revalidate();
    expect(store.get("ebb")).toBeUndefined();
  });

  it("keeps the server's refusal in words", () => {
    const { store } = setup();
    store.start("ebb");
    store.fail("ebb", "no policy yet for (window, path choice) (ebb, west) of mission 'demo': run a solve first");
    expect(store.get("ebb")).toMatchObject({ state: "error", message: expect.stringMatching(/no policy yet/) });
    expect(store.busy()).toBe(false);
  });
});

describe("simulationBody", () => {
  it("builds the request the Simulate step sends, with its defaults", () => {
    const counts = defaultCounts(["main", "side", "west"]);
    expect(counts).toEqual({ main: 6, side: 4, west: 4 });
    const body = simulationBody({ window: "ebb", launch: [[-121.5, 38.2], [-121.49, 38.2]], counts: { ...counts, west: 0 }, seed: 2.7, durationS: 3600, disturbance: "constant", comparePassive: false, stress: {}, robustnessMargin: true });
    expect(body).toEqual({
      window: "ebb", launch: [[-121.5, 38.2], [-121.49, 38.2]], counts: { main: 6, side: 4 }, seed: 2, duration_s: 3600, disturbance: "constant", controlled: true, compare_passive: false,
      wind_speed_m_s: null, current_error: 0, gps_sigma_m: 2, control_period_s: 2, actuator_response_s: 0, robustness_margin: true, through_tide: false,
    });
  });
});
