import { describe, expect, it } from "vitest";
import { boundsOf, distanceM, formatLatLon, inGeometry, inRing, offsetM, pointsAlong, positionsOf, ringArea } from "./geo";

const square = { type: "Polygon", coordinates: [[[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]]] };

describe("geo helpers", () => {
  it("collects positions of features, collections and multi-geometries", () => {
    const fc = { type: "FeatureCollection", features: [{ type: "Feature", geometry: square }, { type: "Feature", geometry: { type: "MultiPoint", coordinates: [[5, -2], [6, 3]] } }] };
    expect(positionsOf(fc)).toHaveLength(7);
    expect(boundsOf(fc)).toEqual([[-2, 0], [3, 6]]);
    expect(boundsOf({ type: "FeatureCollection", features: [] })).toBeNull();
  });
  it("measures and offsets consistently", () => {
    const a: [number, number] = [-121.52, 38.24];
    const b = offsetM(a, 300, 400);
    expect(distanceM(a, b)).toBeCloseTo(500, 0);
    expect(distanceM([0, 0], [0, 1])).toBeCloseTo(111195, -1);
  });
  it("tests points in rings and orientation", () => {
    const ring = square.coordinates[0] as [number, number][];
    expect(inRing([0.5, 0.5], ring)).toBe(true);
    expect(inRing([1.5, 0.5], ring)).toBe(false);
    expect(ringArea(ring)).toBeCloseTo(1);
    expect(ringArea([...ring].reverse())).toBeCloseTo(-1);
  });
  it("tests points in polygons with holes and multipolygons", () => {
    const holed = { type: "Polygon", coordinates: [[[0, 0], [4, 0], [4, 4], [0, 4], [0, 0]], [[1, 1], [3, 1], [3, 3], [1, 3], [1, 1]]] };
    expect(inGeometry([0.5, 0.5], holed)).toBe(true);
    expect(inGeometry([2, 2], holed)).toBe(false);
    const multi = { type: "Feature", properties: {}, geometry: { type: "MultiPolygon", coordinates: [square.coordinates, [[[10, 10], [11, 10], [11, 11], [10, 10]]]] } };
    expect(inGeometry([10.9, 10.5], multi)).toBe(true);
    expect(inGeometry([5, 5], multi)).toBe(false);
    expect(inGeometry([0.5, 0.5], { type: "Point", coordinates: [0, 0] })).toBe(false);
  });
  it("spreads launch points along a line", () => {
    expect(pointsAlong([0, 0], [10, 0], 3)).toEqual([[0, 0], [5, 0], [10, 0]]);
    expect(pointsAlong([0, 0], [10, 2], 1)).toEqual([[5, 1]]);
    expect(pointsAlong([0, 0], [1, 1], 0)).toEqual([]);
  });
  it("formats hemispheres", () => {
    expect(formatLatLon(38.24, -121.52)).toBe("38.24000° N  121.52000° W");
    expect(formatLatLon(-1, 2, 1)).toBe("1.0° S  2.0° E");
  });
});
