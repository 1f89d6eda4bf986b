import { describe, expect, it } from "vitest";
import { arrowLines, bearingDeg, compass } from "./arrows";
import { distanceM } from "./geo";

describe("arrows", () => {
  it("bearings are clockwise from north", () => {
    expect(bearingDeg(0, 1)).toBeCloseTo(0);
    expect(bearingDeg(1, 0)).toBeCloseTo(90);
    expect(bearingDeg(0, -1)).toBeCloseTo(180);
    expect(bearingDeg(-1, 0)).toBeCloseTo(270);
    expect(compass(44)).toBe("NE");
    expect(compass(359)).toBe("N");
    expect(compass(-90)).toBe("W");
  });
  it("draws a shaft of the scaled length centred on the point, tip downstream", () => {
    const at: [number, number] = [-121.52, 38.24];
    const lines = arrowLines(at, 0.5, 0, { lengthM: 40, refSpeed: 1 });
    expect(lines).toHaveLength(2);
    const [[tail, tip]] = lines as [[number, number][], [number, number][]];
    expect(distanceM([tail![1], tail![0]], [tip![1], tip![0]])).toBeCloseTo(20, 1);
    expect(tip![1]).toBeGreaterThan(tail![1]); // eastward: tip has larger longitude
    expect(tip![0]).toBeCloseTo(tail![0], 9);
    const head = lines[1]!;
    expect(head[1]).toEqual(tip); // barbs meet at the tip
    expect(head[0]![1]).toBeLessThan(tip![1]); // barbs point back upstream
  });
  it("keeps a minimum length and skips still water", () => {
    const lines = arrowLines([0, 0], 0, 0.001, { lengthM: 40, refSpeed: 1, minLengthM: 6 });
    const [[tail, tip]] = lines as [[number, number][]];
    expect(distanceM([tail![1], tail![0]], [tip![1], tip![0]])).toBeCloseTo(6, 1);
    expect(arrowLines([0, 0], 0, 0, { lengthM: 40, refSpeed: 1 })).toEqual([]);
    expect(arrowLines([0, 0], NaN, 1, { lengthM: 40, refSpeed: 1 })).toEqual([]);
  });
});
