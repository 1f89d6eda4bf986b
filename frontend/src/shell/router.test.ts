import { describe, expect, it } from "vitest";
import { formatRoute, parseRoute, sameView } from "./router";

describe("routes", () => {
  it("parses the planner, its sections and the dashboard", () => {
    expect(parseRoute("#/missions/3/plan")).toEqual({ view: "plan", missionId: 3, section: "mission" });
    expect(parseRoute("#/missions/3/plan/results")).toEqual({ view: "plan", missionId: 3, section: "results" });
    expect(parseRoute("#/missions/3/fleet")).toEqual({ view: "fleet", missionId: 3 });
    expect(parseRoute("#/missions/new")).toEqual({ view: "new" });
  });
  it("falls back to home or the first section on anything else", () => {
    expect(parseRoute("")).toEqual({ view: "home" });
    expect(parseRoute("#/missions/abc/plan")).toEqual({ view: "home" });
    expect(parseRoute("#/missions/0/plan")).toEqual({ view: "home" });
    expect(parseRoute("#/missions/1e2/plan")).toEqual({ view: "home" });
    expect(parseRoute("#/missions/2/plan/nope")).toEqual({ view: "plan", missionId: 2, section: "mission" });
  });
  it("round-trips", () => {
    for (const h of ["#/", "#/missions/new", "#/missions/5/plan", "#/missions/5/plan/simulate", "#/missions/5/fleet"]) {
      expect(formatRoute(parseRoute(h))).toBe(h);
    }
  });
  it("knows when only the section changed", () => {
    expect(sameView(parseRoute("#/missions/1/plan"), parseRoute("#/missions/1/plan/solve"))).toBe(true);
    expect(sameView(parseRoute("#/missions/1/plan"), parseRoute("#/missions/2/plan"))).toBe(false);
    expect(sameView(parseRoute("#/missions/1/plan"), parseRoute("#/missions/1/fleet"))).toBe(false);
  });
});
