import { describe, expect, it } from "vitest";
import { hueOf, sampleHeadings, strideFor } from "./heading";

describe("hueOf inverts the server's heading colours", () => {
  it("reads the compass points", () => {
    expect(hueOf(255, 0, 0)).toBe(0); // north: red
    expect(hueOf(128, 255, 0)).toBeCloseTo(89.9, 0); // east
    expect(hueOf(0, 255, 255)).toBe(180); // south: cyan
    expect(hueOf(128, 0, 255)).toBeCloseTo(270.1, 0); // west: violet
    expect(hueOf(255, 0, 64)).toBeCloseTo(344.9, 0);
    expect(hueOf(40, 40, 40)).toBeNull();
  });
});

describe("sampleHeadings", () => {
  it("samples block centres and skips transparent pixels", () => {
    const w = 4, h = 4;
    const px = new Uint8ClampedArray(w * h * 4);
    const set = (c: number, r: number, rgba: number[]) => px.set(rgba, (r * w + c) * 4);
    set(1, 1, [0, 255, 255, 255]);
    set(3, 1, [255, 0, 0, 0]); // transparent
    set(1, 3, [255, 0, 0, 255]);
    const s = sampleHeadings(px, w, h, 2);
    expect(s).toEqual([{ col: 1, row: 1, bearing: 180 }, { col: 1, row: 3, bearing: 0 }]);
  });
  it("chooses a stride for a target count", () => {
    expect(strideFor(300, 400, 1200)).toBe(10);
    expect(strideFor(10, 10, 1000)).toBe(1);
  });
});
