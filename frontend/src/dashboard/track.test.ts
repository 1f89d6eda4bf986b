import { describe, expect, it } from "vitest";
import { offsetM } from "../map/geo";
import { parseFix, type Fix, type Mode } from "./model";
import { insertFix } from "./model";
import { appendedSince, headingOf, segmentTrack } from "./track";

const T0 = Date.parse("2026-12-16T12:00:00Z");
function at(s: number, east: number, north: number, mode: Mode = "drift"): Fix {
  const [lon, lat] = offsetM([-121.52, 38.24], east, north);
  return parseFix({ t: new Date(T0 + s * 1000).toISOString(), lat, lon, mode, seq: s })!;
}

describe("segmentTrack", () => {
  it("groups mode runs, each leg in the mode of the fix it starts from", () => {
    const modes: Mode[] = ["drift", "drift", "actuate", "actuate", "drift"];
    const fixes = modes.map((m, k) => at(2 * k, 0, k, m));
    const segs = segmentTrack(fixes);
    // the final drift fix starts no leg yet: it ends the actuate run
    expect(segs.map((s) => [s.mode, s.points.length])).toEqual([["drift", 3], ["actuate", 3]]);
    // connected: each run ends where the next begins
    expect(segs[0]!.points.at(-1)).toEqual(segs[1]!.points[0]);
    expect(segs[1]!.points.at(-1)).toEqual([fixes[4]!.lat, fixes[4]!.lon]);
  });

  it("breaks the line across a long silence", () => {
    const fixes = [at(0, 0, 0), at(2, 0, 1), at(1000, 0, 50), at(1002, 0, 51)];
    const segs = segmentTrack(fixes, 300);
    expect(segs.map((s) => s.points.length)).toEqual([2, 2]);
    expect(segs[0]!.points.at(-1)).toEqual([fixes[1]!.lat, fixes[1]!.lon]);
  });

  it("shows a lone fix as a one-point run and nothing for no fixes", () => {
    expect(segmentTrack([at(0, 0, 0)]).map((s) => s.points.length)).toEqual([1]);
    expect(segmentTrack([])).toEqual([]);
  });
});

describe("headingOf", () => {
  it("points along recent movement, ignoring jitter closer than the minimum distance", () => {
    const south = [at(0, 0, 0), at(10, 0, -5), at(20, 0, -10), at(22, 1, -11)];
    // the fixes 5 m and 10 m back are within 8 m of the last one (1 m east of the line)
    expect(headingOf(south)).toBeCloseTo(180 - (Math.atan2(1, 11) * 180) / Math.PI, 1);
    const east = [at(0, 0, 0), at(30, 20, 0)];
    expect(headingOf(east)).toBeCloseTo(90, 3);
    const northWest = [at(0, 0, 0), at(30, -20, 20)];
    expect(headingOf(northWest)).toBeCloseTo(315, 3);
  });
  it("is null when the drifter has not moved far enough recently", () => {
    expect(headingOf([])).toBeNull();
    expect(headingOf([at(0, 0, 0), at(2, 1, 1)])).toBeNull();
    expect(headingOf([at(0, 0, 0), at(500, 0, 100), at(502, 0, 101)], 8, 180)).toBeNull();
  });
});

describe("appendedSince", () => {
  it("gives the fixes appended since a track was drawn, or null when it changed otherwise", () => {
    let track: Fix[] = [];
    for (const s of [0, 2, 4]) track = insertFix(track, at(s, 0, s));
    const drawn = track;
    const appended = insertFix(insertFix(track, at(6, 0, 6)), at(8, 0, 8));
    expect(appendedSince(appended, drawn)?.map((f) => f.seq)).toEqual([6, 8]);
    expect(appendedSince(drawn, drawn)).toEqual([]);
    expect(appendedSince(insertFix(drawn, at(3, 0, 3)), drawn)).toBeNull(); // a late fix
    expect(appendedSince(insertFix(drawn, at(6, 0, 6), 3), drawn)).toBeNull(); // the oldest dropped
    expect(appendedSince(drawn, null)).toBeNull();
    expect(appendedSince(drawn.slice(0, 2), drawn)).toBeNull();
  });

  it("runs follow mode changes and break at a silence", () => {
    const modes: Mode[] = ["drift", "actuate", "actuate", "drift", "drift", "drift", "actuate", "drift"];
    const fixes = modes.map((m, k) => at(k < 5 ? 2 * k : 2 * k + 400, k, 2 * k, m));
    const whole = segmentTrack(fixes);
    expect(whole.map((s) => [s.mode, s.points.length])).toEqual([["drift", 2], ["actuate", 3], ["drift", 2], ["drift", 2], ["actuate", 2]]);
    expect(whole[2]!.points.at(-1)).toEqual([fixes[4]!.lat, fixes[4]!.lon]); // no leg over the gap
    expect(whole[3]!.points[0]).toEqual([fixes[5]!.lat, fixes[5]!.lon]);
  });
});
