import { describe, expect, it } from "vitest";
import { certificateView, feasibilityView, placeShortfall, slackOf } from "./policyReport";

// `driftnav policy build --window ebb` on the demo at 4 m: the level-set policy of main, and
// the fast solver's, which the certificate catches and repairs.
const SLACK = { relative: 0.005, seconds: 1.0 };
const LEVELSET_MAIN = {
  ok: false, danger_cells: 9450, entry_cells: 809, failing_cells: 20, failing_fraction: 0.024721878862793572,
  unreachable_cells: 0, worst_deficit_s: 143.1990173065662, cut_off_cells: 14, center_unreachable_cells: 1423,
  places: [
    { cells: 11, unreachable_cells: 0, worst_deficit_s: 143.1990173065662, lon: -121.5196746, lat: 38.2407387, region: "R5" },
    { cells: 4, unreachable_cells: 0, worst_deficit_s: 5.152309737658413, lon: -121.5197535, lat: 38.2413525, region: "R5" },
    { cells: 4, unreachable_cells: 0, worst_deficit_s: 69.80447738514978, lon: -121.5196124, lat: 38.2438019, region: "R6" },
    { cells: 1, unreachable_cells: 0, worst_deficit_s: 2.06877159870559, lon: -121.5258474, lat: 38.2338232, region: "R1" },
  ],
  certificate: {
    ok: true, cells_checked: 17750, violations_before_repair: 0, repaired_cells: 0, worst_excess_s: 0.0,
    beachable_outside_danger: 0, strategies: 10, slack: SLACK, seconds: 3.2481242519997977,
  },
};
const FAST_CERTIFICATE = {
  ok: false, cells_checked: 17752, violations_before_repair: 1691, repaired_cells: 1946, worst_excess_s: 297.5487373355498,
  beachable_outside_danger: 31, strategies: 10, slack: SLACK, seconds: 3.086163223999847,
};
/** A report stored before the certificate and the new counts. */
const OLD = { ok: false, danger_cells: 40, entry_cells: 1200, failing_cells: 7, failing_fraction: 7 / 1200, worst_deficit_s: null };

const facts = (v: { facts: { key: string; value: string }[] }) => Object.fromEntries(v.facts.map((f) => [f.key, f.value]));

describe("certificateView", () => {
  it("says a passed certificate found no value above an achieved beaching time", () => {
    const v = certificateView(LEVELSET_MAIN);
    expect(v.state).toBe("passed");
    expect(v.text).toBe("V_shore was checked against 10 push strategies integrated in the current from 17,750 cells: the solver's value was never above an achieved beaching time.");
    expect(facts(v)).toEqual({ "cells-checked": "17,750", violations: "0", "worst-excess": "0.0 s", repaired: "0", beachable: "0" });
  });
  it("names the push speed it checked with: ā_push plus the mission's model error", () => {
    const v = certificateView({ ...LEVELSET_MAIN, certificate: { ...LEVELSET_MAIN.certificate, push_m_s: 0.15000000000000002 } });
    expect(v.text).toMatch(/^V_shore was checked against 10 push strategies pushing at 0\.15 m\/s integrated in the current from 17,750 cells: /);
  });
  it("counts violations, the worst excess, repairs and beachable cells outside D of a failed one", () => {
    const v = certificateView({ ...LEVELSET_MAIN, certificate: FAST_CERTIFICATE });
    expect(v.state).toBe("failed");
    expect(v.text).toBe("V_shore was checked against 10 push strategies integrated in the current from 17,752 cells: "
      + "the solver's value was above an achieved beaching time on 1,691 cells, by up to 297.5 s: 1,946 values (255 within the slack) were lowered to the achieved times. "
      + "31 cells could be beached within shore_s but were outside D: the motors would not have switched on there.");
    expect(facts(v)).toEqual({ "cells-checked": "17,752", violations: "1,691", "worst-excess": "297.5 s", repaired: "1,946", beachable: "31" });
  });
  it("tells repairs within the slack from violations, and fails on beachable cells alone", () => {
    const within = certificateView({ certificate: { ...FAST_CERTIFICATE, ok: true, violations_before_repair: 0, repaired_cells: 1, worst_excess_s: 0.74, beachable_outside_danger: 0 } });
    expect([within.state, within.text.split(": ")[1]]).toEqual(["passed", "the solver's value was never above an achieved beaching time by more than the slack; 1 value within it was lowered to the achieved times."]);
    const all = certificateView({ certificate: { ...FAST_CERTIFICATE, violations_before_repair: 78, repaired_cells: 78, worst_excess_s: 11.25, beachable_outside_danger: 1 } });
    expect(all.text).toContain("above an achieved beaching time on 78 cells, by up to 11.3 s: those values were lowered to the achieved times. 1 cell could be beached within shore_s but was outside D");
    const missedOnly = certificateView({ certificate: { ...LEVELSET_MAIN.certificate, ok: false, beachable_outside_danger: 2 } });
    expect(missedOnly.state).toBe("failed");
    expect(missedOnly.text).toMatch(/never above an achieved beaching time\. 2 cells could be beached within shore_s but were outside D/);
  });
  it("says a policy built before the certificate is not certified", () => {
    for (const report of [OLD, { ...OLD, certificate: null }, null, undefined, "x"]) {
      expect(certificateView(report)).toEqual({ state: "none", text: "not certified (built before the certificate; solve again)", facts: [] });
    }
  });
  it("refuses a malformed certificate, naming what is wrong, rather than showing undefined", () => {
    const missing = certificateView({ certificate: { ok: true, cells_checked: 17750 } });
    expect(missing.state).toBe("unreadable");
    expect(missing.text).toBe("the stored certificate cannot be read (no valid violations_before_repair, repaired_cells, beachable_outside_danger, strategies, worst_excess_s); solve again");
    expect(missing.facts).toEqual([]);
    expect(certificateView({ certificate: { ...FAST_CERTIFICATE, ok: "yes", cells_checked: -1, worst_excess_s: null } }).text).toContain("(no valid ok, cells_checked, worst_excess_s)");
    expect(certificateView({ certificate: { ...FAST_CERTIFICATE, repaired_cells: 2.5 } }).state).toBe("unreadable");
    expect(certificateView({ certificate: [1, 2] }).text).toContain("(not an object)");
  });
});

describe("slackOf", () => {
  it("writes the slack as a percentage plus seconds, or nothing", () => {
    expect(slackOf(LEVELSET_MAIN)).toBe("0.5 % + 1 s");
    expect(slackOf(OLD)).toBeNull();
    expect(slackOf({ certificate: { slack: { relative: "0.005" } } })).toBeNull();
  });
});

describe("feasibilityView", () => {
  it("keeps the verdict line and adds the worst deficit, unreachable and cut-off cells", () => {
    const v = feasibilityView(LEVELSET_MAIN);
    expect(v.text).toBe("20 of 809 entry cells fail (2.5 %)");
    expect(facts(v)).toEqual({
      "worst-deficit": "2 min 23 s",
      unreachable: "0 failing cells",
      "cut-off": "14 cells of safe water with no path to the centre target",
    });
  });
  it("lists the failing places by region and lon/lat in the report's order", () => {
    const { places } = feasibilityView(LEVELSET_MAIN);
    expect(places.map((p) => [p.region, p.cells, p.lon, p.lat])).toEqual([
      ["R5", 11, -121.5196746, 38.2407387], ["R5", 4, -121.5197535, 38.2413525], ["R6", 4, -121.5196124, 38.2438019], ["R1", 1, -121.5258474, 38.2338232],
    ]);
    expect(places.map(placeShortfall)).toEqual(["2 min 23 s", "5 s", "1 min 10 s", "2 s"]);
  });
  it("says a feasible policy passes, without a deficit or unreachable cells", () => {
    const v = feasibilityView({ ...LEVELSET_MAIN, ok: true, failing_cells: 0, failing_fraction: 0, worst_deficit_s: 0, cut_off_cells: 0, places: [] });
    expect(v.text).toBe("every entry cell can reach the centre in time");
    expect(facts(v)).toEqual({ "cut-off": "none: all safe water has a path to the centre target" });
    expect(v.places).toEqual([]);
  });
  it("reads an old report without the new counts and places", () => {
    const v = feasibilityView(OLD);
    expect(v.text).toBe("7 of 1,200 entry cells fail (0.6 %)");
    expect(v.facts).toEqual([]);
    expect(v.places).toEqual([]);
  });
  it("drops malformed places and values, and says when there is no report", () => {
    const v = feasibilityView({
      ...OLD, failing_fraction: "x", unreachable_cells: 3,
      places: [null, { cells: 2, lon: "x", lat: 38.2 }, { cells: 2, unreachable_cells: 2, worst_deficit_s: null, lon: -121.52, lat: 38.24, region: 5 }],
    });
    expect(v.text).toBe("7 of 1,200 entry cells fail");
    expect(facts(v)).toEqual({ unreachable: "3 failing cells" });
    expect(v.places).toEqual([{ cells: 2, unreachable_cells: 2, worst_deficit_s: null, lon: -121.52, lat: 38.24, region: null }]);
    expect(placeShortfall(v.places[0]!)).toBe("2 cannot reach L");
    expect(placeShortfall({ ...v.places[0]!, worst_deficit_s: 65 })).toBe("1 min 5 s; 2 cannot reach L");
    expect(feasibilityView({ places: "none" })).toEqual({ text: "no feasibility report", facts: [], places: [] });
    expect(feasibilityView(null).text).toBe("no feasibility report");
  });
});
