import { describe, expect, it } from "vitest";
import { cornerMatrix, imagePointLonLat } from "./corners";

describe("cornerMatrix", () => {
  it("maps the image corners onto the given points", () => {
    const nw = { x: 10, y: 20 }, ne = { x: 110, y: 25 }, sw = { x: 5, y: 220 };
    const [a, b, c, d, e, f] = cornerMatrix(nw, ne, sw, 50, 100);
    const apply = (x: number, y: number) => [a * x + c * y + e, b * x + d * y + f];
    expect(apply(0, 0)).toEqual([10, 20]);
    expect(apply(50, 0)).toEqual([110, 25]);
    expect(apply(0, 100)).toEqual([5, 220]);
    // the fourth corner follows (a parallelogram)
    expect(apply(50, 100)).toEqual([105, 225]);
  });
});

describe("imagePointLonLat", () => {
  const corners: [number, number][] = [[0, 0], [2, 0.1], [2.1, 1.1], [0.1, 1]]; // SW SE NE NW
  it("returns the corners at the image corners and interpolates inside", () => {
    expect(imagePointLonLat(corners, 0, 0)).toEqual([0.1, 1]);
    expect(imagePointLonLat(corners, 1, 0)).toEqual([2.1, 1.1]);
    expect(imagePointLonLat(corners, 0, 1)).toEqual([0, 0]);
    const [lon, lat] = imagePointLonLat(corners, 0.5, 0.5);
    expect(lon).toBeCloseTo(1.05);
    expect(lat).toBeCloseTo(0.55);
  });
});
