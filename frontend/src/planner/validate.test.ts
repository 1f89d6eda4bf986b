import { describe, expect, it } from "vitest";
import { checkMission, checkPathChoice, checkSynthetic, estimateCells, formatTimeOfDay, parseNumber, parseTimeOfDay } from "./validate";

const ok = { name: "demo", title: "", resolution_m: "4", padding_m: "0", a_max: "0.45", b_max: "0.1", a_push: "0.1", model_error: "0", center_s: "8", shore_s: "300" };

describe("checkMission", () => {
  it("accepts the demo's parameters", () => {
    const r = checkMission(ok);
    expect(r.errors).toEqual({});
    expect(r.values).toMatchObject({ resolution_m: 4, a_max: 0.45, b_max: 0.1 });
  });
  it("takes the tidal epoch as an ISO-8601 instant with its UTC offset", () => {
    expect(checkMission(ok).values).toMatchObject({ tidal_epoch: "1970-01-01T00:00:00Z" });
    expect(checkMission({ ...ok, tidal_epoch: " 2026-12-01T05:30:00+01:00 " }).values).toMatchObject({ tidal_epoch: "2026-12-01T05:30:00+01:00" });
    for (const bad of ["2026-12-01T05:30:00", "high water", "", "2026-13-01T00:00Z"]) {
      const r = checkMission({ ...ok, tidal_epoch: bad });
      expect(r.values, bad).toBeNull();
      expect(Object.keys(r.errors), bad).toEqual(["tidal_epoch"]);
    }
  });
  it("requires b̄ below ā, as the server does", () => {
    const r = checkMission({ ...ok, b_max: "0.45" });
    expect(r.values).toBeNull();
    expect(Object.keys(r.errors)).toEqual(["b_max"]);
    expect(r.errors.b_max).toMatch(/must be below ā/);
  });
  it("requires b̄ + δ below ā, as the server does", () => {
    expect(checkMission({ ...ok, model_error: "0.3" }).values).toMatchObject({ model_error: 0.3 });
    const r = checkMission({ ...ok, model_error: "0.36" });
    expect(r.values).toBeNull();
    expect(Object.keys(r.errors)).toEqual(["model_error"]);
    expect(r.errors.model_error).toMatch(/b̄ \+ δ .* must be below ā/);
    expect(checkMission({ ...ok, model_error: "-0.1" }).errors.model_error).toBe("Cannot be negative.");
  });
  it("names each bad field", () => {
    const r = checkMission({ ...ok, name: " ", resolution_m: "", padding_m: "-1", a_push: "x", shore_s: "0" });
    expect(Object.keys(r.errors).sort()).toEqual(["a_push", "name", "padding_m", "resolution_m", "shore_s"]);
    expect(r.errors.resolution_m).toBe("Required.");
    expect(r.errors.a_push).toBe("Enter a number.");
  });
  it("does not check the name when editing", () => {
    expect(checkMission({ ...ok, name: "" }, { creating: false }).errors).toEqual({});
  });
  it("warns before the server when the grid would exceed the cell limit", () => {
    const limit = { widthM: 1200, heightM: 1552, maxCells: 4_000_000 };
    expect(checkMission({ ...ok, resolution_m: "4" }, { limit }).errors).toEqual({});
    const r = checkMission({ ...ok, resolution_m: "0.6" }, { limit });
    expect(r.errors.resolution_m).toMatch(/^About 5,17\d,\d{3} cells, more than the server's limit of 4,000,000; use about 0\.6\d m or coarser\.$/);
  });
  it("accepts a decimal comma", () => {
    expect(parseNumber("0,45")).toBe(0.45);
    expect(parseNumber("")).toBeNull();
    expect(parseNumber("1e400")).toBeNaN();
  });
});

describe("checkPathChoice", () => {
  const labels = ["R1", "R2", "R3"];
  it("needs a centre region and refuses overlaps and unknown labels", () => {
    expect(checkPathChoice({ name: "main", shore: ["R1"], center: ["R2"] }, labels)).toEqual({});
    expect(checkPathChoice({ name: "main", shore: ["R1"], center: [] }, labels).center).toMatch(/at least one/);
    expect(checkPathChoice({ name: "main", shore: ["R2"], center: ["R2"] }, labels).center).toMatch(/both shore and centre/);
    expect(checkPathChoice({ name: "main", shore: ["R9"], center: ["R2"] }, labels).shore).toMatch(/R9/);
    expect(checkPathChoice({ name: "side", shore: [], center: ["R2"] }, labels, ["side"]).name).toMatch(/exists/);
  });
});

describe("checkSynthetic", () => {
  it("mirrors the SyntheticFlow schema", () => {
    expect(checkSynthetic({ discharge: "360", tidal_amplitude: "120", phase: "270", depth: "4" }).values).toEqual({ discharge: 360, tidal_amplitude: 120, phase: 270, depth: 4 });
    expect(checkSynthetic({ discharge: "360", tidal_amplitude: "120", phase: "359.5", depth: "4" }).errors).toEqual({});
    const bad = checkSynthetic({ discharge: "", tidal_amplitude: "-1", phase: "360", depth: "0" });
    expect(Object.keys(bad.errors).sort()).toEqual(["depth", "discharge", "phase", "tidal_amplitude"]);
  });
});

describe("times of day and grid size", () => {
  it("parses and formats HH:MM", () => {
    expect(parseTimeOfDay("08:00")).toBe(28800);
    expect(parseTimeOfDay("24:00")).toBe(86400);
    expect(parseTimeOfDay("24:01")).toBeNull();
    expect(parseTimeOfDay("7:5")).toBeNull();
    expect(formatTimeOfDay(57600)).toBe("16:00");
    expect(formatTimeOfDay(86400)).toBe("00:00");
  });
  it("estimates cells", () => {
    expect(estimateCells(1200, 1556, 4, 0)).toBe(301 * 390);
    expect(estimateCells(100, 100, 0, 0)).toBe(Infinity);
  });
});
