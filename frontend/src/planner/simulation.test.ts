import { describe, expect, it } from "vitest";
import { countsProblem, launchProblem, metricsRows, trackStyle } from "./simulation";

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
