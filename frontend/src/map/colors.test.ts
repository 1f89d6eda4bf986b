import { describe, expect, it } from "vitest";
import { VIRIDIS, formatDuration, niceTicks, viridisGradient, viridisRgb } from "./colors";

describe("viridisRgb matches the server's renderer", () => {
  it("hits the stops exactly and clips", () => {
    expect(viridisRgb(0, 1200)).toEqual([...VIRIDIS[0]!]);
    expect(viridisRgb(1200, 1200)).toEqual([...VIRIDIS[8]!]);
    expect(viridisRgb(5000, 1200)).toEqual([...VIRIDIS[8]!]);
    expect(viridisRgb(-3, 1200)).toEqual([...VIRIDIS[0]!]);
    expect(viridisRgb(600, 1200)).toEqual([...VIRIDIS[4]!]);
  });
  it("interpolates between stops as numpy rint does", () => {
    // 1/16 of the range: halfway between stop 0 (0x44,0x01,0x54) and stop 1 (0x47,0x2d,0x7b)
    expect(viridisRgb(75, 1200)).toEqual([70, 23, 104]); // 69.5, 23, 103.5
    // 5/16 of the range: halfway between stop 2 (0x3b,0x52,0x8b) and stop 3 (0x2c,0x72,0x8e),
    // 51.5, 98, 140.5: halves go to the even neighbour (Math.round would give 141 blue)
    expect(viridisRgb(375, 1200)).toEqual([52, 98, 140]);
  });
  it("gives a 9-stop CSS gradient", () => {
    expect(viridisGradient().match(/rgb\(/g)).toHaveLength(9);
  });
});

describe("niceTicks", () => {
  it("uses 1-2-5 steps inside the range", () => {
    expect(niceTicks(0, 1200, 5)).toEqual([0, 200, 400, 600, 800, 1000, 1200]);
    expect(niceTicks(0, 1.0559, 4)).toEqual([0, 0.2, 0.4, 0.6, 0.8, 1]);
    expect(niceTicks(3, 3)).toEqual([3]);
    expect(niceTicks(10, 0, 2)).toEqual([0, 5, 10]);
    expect(niceTicks(0, NaN)).toEqual([]);
  });
});

describe("formatDuration", () => {
  it("reads like a person would say it", () => {
    expect(formatDuration(8)).toBe("8 s");
    expect(formatDuration(300)).toBe("5 min");
    expect(formatDuration(150.4)).toBe("2 min 30 s");
    expect(formatDuration(3900)).toBe("1 h 5 min");
    expect(formatDuration(Infinity)).toBe("unreachable");
  });
});
