import { describe, expect, it } from "vitest";
import { branchCounts, branchCountText, formatAge, formatBattery, formatClock, formatPercent, freshness } from "./format";
import type { DrifterState } from "./model";

describe("formatAge", () => {
  it("reads at a glance", () => {
    const cases: [number, string][] = [[-5, "now"], [0, "now"], [0.9, "now"], [1, "1 s"], [59.9, "59 s"], [60, "1 min"], [3599, "59 min"], [3600, "1 h 00 min"], [3 * 3600 + 5 * 60, "3 h 05 min"], [86_400 + 4 * 3600, "1 d 4 h"], [Number.NaN, "—"]];
    for (const [s, text] of cases) expect(formatAge(s)).toBe(text);
  });
  it("grades freshness against the stale threshold", () => {
    expect([null, 10, 301, 601].map((a) => freshness(a, 600))).toEqual(["none", "fresh", "late", "stale"]);
  });
});

const d = (id: number, pathChoice: string, branchReached: string | null): DrifterState => ({
  id, name: `d${id}`, pathChoice, branchReached, fixCount: 0, last: null, track: [], actuatedFraction: null, alerts: {},
});

describe("branch counts", () => {
  it("counts drifters that reached their own branch, per path choice", () => {
    const fleet = [
      ...Array.from({ length: 20 }, (_, i) => d(i, "main", i < 19 ? "main" : "side")),
      ...Array.from({ length: 10 }, (_, i) => d(100 + i, "side", "side")),
    ];
    const counts = branchCounts(fleet, ["side", "main", "unused"]);
    expect(counts).toEqual([
      { pathChoice: "side", assigned: 10, reached: 10 },
      { pathChoice: "main", assigned: 20, reached: 19 },
    ]);
    expect(branchCountText(counts)).toBe("10 of 10 in side, 19 of 20 in main");
    expect(branchCountText(branchCounts([d(1, "x", null), d(2, "y", "y")]))).toBe("0 of 1 in x, 1 of 1 in y");
    expect(branchCountText([])).toBe("no drifters assigned");
  });
});

describe("small formats", () => {
  it("battery, percent, clock", () => {
    expect([formatBattery(null), formatBattery(12.345)]).toEqual(["—", "12.35 V"]);
    expect([null, 0, 0.004, 0.256, 1.2].map(formatPercent)).toEqual(["—", "0 %", "<1 %", "26 %", "100 %"]);
    expect(formatClock("2026-12-16T14:03:07.5+00:00")).toBe("14:03:07Z");
  });
});
