import { describe, expect, it } from "vitest";
import { countsProblem, launchProblem, marginText, metricsRows, simulationBody, STRESS_FIELDS, stressOptions, tideText, trackStyle } from "./simulation";

describe("trackStyle", () => {
  it("draws actuated segments solid and thicker than dashed drift", () => {
    const a = trackStyle("actuate"), d = trackStyle("drift");
    expect(a.dashArray).toBeUndefined();
    expect(d.dashArray).toBeDefined();
    expect(a.weight).toBeGreaterThan(d.weight);
    expect(a.color).not.toBe(d.color);
  });
});

describe("launch line and counts", () => {
  it("needs two ends some metres apart", () => {
    expect(launchProblem([])).toMatch(/click its two ends/);
    expect(launchProblem([[-121.52, 38.24], [-121.52, 38.24]])).toMatch(/only 0.0 m/);
    expect(launchProblem([[-121.52, 38.24], [-121.519, 38.24]])).toBeNull();
  });
  it("checks counts against the server's limit", () => {
    expect(countsProblem({ main: 0, side: 0 }, 100)).toMatch(/at least one/);
    expect(countsProblem({ main: 1.5 }, 100)).toMatch(/whole numbers/);
    expect(countsProblem({ main: 60, side: 50 }, 100)).toMatch(/At most 100/);
    expect(countsProblem({ main: 20, side: 10 }, null)).toBeNull();
  });
});

describe("metricsRows", () => {
  const m = { drifters: 5, reached_assigned: 5, beached: 0, entered_shore: 0, motors_off_fraction: 0.856, per_path: { main: { drifters: 3, reached_assigned: 3, beached: 0 } } };
  const p = { drifters: 5, reached_assigned: 1, beached: 2, entered_shore: 4, motors_off_fraction: 1, per_path: { main: { drifters: 3, reached_assigned: 1, beached: 1 } } };
  it("puts controlled and passive side by side", () => {
    const rows = metricsRows(m, p);
    expect(rows.find((r) => r.label === "Reached their branch")).toEqual({ label: "Reached their branch", controlled: "5 of 5 (100 %)", passive: "1 of 5 (20 %)" });
    expect(rows.find((r) => r.label === "Time with motors off")?.controlled).toBe("86 %");
    expect(rows.find((r) => r.label === "Path main")?.passive).toBe("1 of 3 reached, 1 beached");
  });
  it("leaves the passive column out without a baseline", () => {
    expect(metricsRows(m, null).every((r) => r.passive === null)).toBe(true);
  });
});

describe("stress options", () => {
  it("starts at the API's defaults and leaves the wind speed to the mission's b̄", () => {
    const { options, errors } = stressOptions({});
    expect(errors).toEqual({});
    expect(options).toEqual({ current_error: 0, gps_sigma_m: 2, control_period_s: 2, actuator_response_s: 0 });
    expect("wind_speed_m_s" in options).toBe(false);
  });
  it("passes the issue's stress run through", () => {
    const { options, errors } = stressOptions({ wind_speed_m_s: "0.15", current_error: "0.2", gps_sigma_m: "5", control_period_s: "10", actuator_response_s: " 3 " }, 3600);
    expect(errors).toEqual({});
    expect(options).toEqual({ wind_speed_m_s: 0.15, current_error: 0.2, gps_sigma_m: 5, control_period_s: 10, actuator_response_s: 3 });
  });
  it("names each bad field and its range", () => {
    const { options, errors } = stressOptions({ wind_speed_m_s: "-0.1", current_error: "1.5", gps_sigma_m: "NaN", control_period_s: "0.1", actuator_response_s: "" });
    expect(Object.keys(options)).toEqual([]);
    expect(errors.wind_speed_m_s).toMatch(/Wind speed must be between 0 and 5 m\/s/);
    expect(errors.current_error).toMatch(/between 0 and 1/);
    expect(errors.gps_sigma_m).toMatch(/GPS sigma must be a number/);
    expect(errors.control_period_s).toMatch(/between 0.5 and 600/);
    expect(errors.actuator_response_s).toMatch(/Actuator response is needed/);
    expect(stressOptions({ control_period_s: "120" }, 60).errors.control_period_s).toMatch(/must not exceed the duration \(60 s\)/);
    expect(stressOptions({ gps_sigma_m: "Infinity" }).errors.gps_sigma_m).toMatch(/must be a number/);
  });
  it("has one field per API option, each with a unit and a range", () => {
    expect(STRESS_FIELDS.map((f) => f.name)).toEqual(["wind_speed_m_s", "current_error", "gps_sigma_m", "control_period_s", "actuator_response_s"]);
    for (const f of STRESS_FIELDS) expect(f.min).toBeLessThan(f.max);
  });
});

describe("marginText", () => {
  const base = { margin_m_s: 0.11171875, beached_above_m_s: 0.116015625, tolerance_m_s: 0.005, upper_m_s: 0.55, capped: false, beached_without_wind: false, rollouts: 8 };
  it("gives the margin and the bracket above it", () => {
    expect(marginText(base)).toBe("Robustness margin: 0.112 m/s worst-case wind with no drifter beached; one beached at 0.116 m/s (8 rollouts, to 0.005 m/s).");
  });
  it("says when a drifter beaches without wind, when none does at the top, and when not asked", () => {
    expect(marginText({ ...base, margin_m_s: 0, beached_above_m_s: 0, beached_without_wind: true })).toMatch(/0 m\/s — a drifter beaches even without wind/);
    expect(marginText({ ...base, margin_m_s: 0.55, beached_above_m_s: null, capped: true, rollouts: 1 })).toMatch(/at least 0.550 m\/s .* \(1 rollout\)/);
    expect(marginText(null)).toMatch(/not computed/);
  });
});

describe("through the tide", () => {
  const request = { window: "ebb", launch: [[-121.5, 38.2], [-121.49, 38.2]] as [number, number][], counts: { main: 2 }, seed: 0, durationS: 900, disturbance: "constant" as const, comparePassive: false, stress: {}, robustnessMargin: false };
  it("is off unless asked, and sent as through_tide", () => {
    expect(simulationBody(request).through_tide).toBe(false);
    expect(simulationBody({ ...request, throughTide: true }).through_tide).toBe(true);
  });
  it("says when the run started and where the drifters switched policy", () => {
    expect(tideText(null)).toBe("");
    const t = { start_utc: "2026-12-01T01:23:09Z", start_phase_deg: 40.169, start_window: "ebb", switches: 6, switch_times_s: [600], switched: [["ebb", "falling"]] };
    expect(tideText(t)).toBe("Through the tide from 2026-12-01T01:23:09Z (phase 40.2°, window ebb): 6 policy switches (ebb → falling) at 600 s.");
    expect(tideText({ ...t, switches: 0, switch_times_s: [], switched: [] })).toBe("Through the tide from 2026-12-01T01:23:09Z (phase 40.2°, window ebb): 0 policy switches.");
  });
});
