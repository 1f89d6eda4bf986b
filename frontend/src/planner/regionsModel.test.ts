import { describe, expect, it } from "vitest";
import { labelProblems, nextLabel, regionInError, regionsFromGeoJSON, regionsToKml } from "./regionsModel";

const poly = { type: "Polygon", coordinates: [[[0, 0], [1, 0], [1, 1], [0, 0]]] };

describe("labels", () => {
  it("continues the R-numbering", () => {
    expect(nextLabel([])).toBe("R1");
    expect(nextLabel(["R1", "R2", "R10", "bank"])).toBe("R11");
  });
  it("finds empty and duplicate labels", () => {
    const p = labelProblems(["R1", "", "R1", "R3"]);
    expect([...p.keys()].sort()).toEqual([0, 1, 2]);
    expect(p.get(2)).toMatch(/twice/);
  });
});

describe("GeoJSON import", () => {
  it("keeps labels, falls back to name, numbers the rest, skips non-polygons", () => {
    const fc = regionsFromGeoJSON(JSON.stringify({
      type: "FeatureCollection",
      features: [
        { type: "Feature", properties: { label: "R4" }, geometry: poly },
        { type: "Feature", properties: { name: "mouth" }, geometry: poly },
        { type: "Feature", properties: {}, geometry: poly },
        { type: "Feature", properties: { label: "R4" }, geometry: poly },
        { type: "Feature", properties: {}, geometry: { type: "Point", coordinates: [0, 0] } },
      ],
    }));
    expect(fc.features.map((f) => f.properties.label)).toEqual(["R4", "mouth", "R5", "R6"]);
  });
  it("says what is wrong with a bad file", () => {
    expect(() => regionsFromGeoJSON("{nope")).toThrow(/not JSON/);
    expect(() => regionsFromGeoJSON('{"type":"Point","coordinates":[0,0]}')).toThrow(/FeatureCollection/);
    expect(() => regionsFromGeoJSON('{"type":"FeatureCollection","features":[]}')).toThrow(/no Polygon/);
  });
});

describe("KML export", () => {
  it("writes one escaped placemark per region, multipolygons as MultiGeometry", () => {
    const kml = regionsToKml({
      type: "FeatureCollection",
      features: [
        { type: "Feature", properties: { label: "R<1>" }, geometry: { type: "Polygon", coordinates: poly.coordinates } },
        { type: "Feature", properties: { label: "R2" }, geometry: { type: "MultiPolygon", coordinates: [poly.coordinates, poly.coordinates] } },
      ],
    });
    expect(kml.match(/<Placemark>/g)).toHaveLength(2);
    expect(kml).toContain("<name>R&lt;1&gt;</name>");
    expect(kml).toContain("<MultiGeometry><Polygon>");
    expect(kml).toContain("<coordinates>0,0 1,0 1,1 0,0</coordinates>");
  });
});

describe("regionInError", () => {
  it("finds the feature index or label in a server sentence", () => {
    expect(regionInError("feature 1: the label must be a non-empty string", ["R1", "R2"])).toBe("R2");
    expect(regionInError("region 'R7' lies entirely outside the water outline", ["R7"])).toBe("R7");
    expect(regionInError("something else", ["R1"])).toBeNull();
  });
});
