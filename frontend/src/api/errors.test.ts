import { describe, expect, it } from "vitest";
import { ApiError, describeProblem, fieldNamedIn, fieldPath, problemOf } from "./errors";

describe("describeProblem", () => {
  it("maps request-validation errors to fields below the body", () => {
    const body = {
      detail: "a_max: Input should be greater than 0; flow.discharge: Field required",
      errors: [
        { loc: ["body", "a_max"], msg: "Input should be greater than 0", type: "greater_than" },
        { loc: ["body", "flow", "synthetic", "discharge"], msg: "Field required", type: "missing" },
      ],
    };
    const p = describeProblem(422, body);
    expect(p.message).toBe(body.detail);
    expect(p.fields).toEqual({ a_max: "Input should be greater than 0", "flow.synthetic.discharge": "Field required" });
  });
  it("puts a core sentence next to the field it names first", () => {
    const p = describeProblem(422, { detail: "b_max (0.5 m/s) must be below a_max (0.45 m/s): the drifter must outrun" }, ["a_max", "b_max"]);
    expect(p.fields).toEqual({ b_max: "b_max (0.5 m/s) must be below a_max (0.45 m/s): the drifter must outrun" });
  });
  it("files a sentence under an aliased field", () => {
    const p = describeProblem(422, { detail: "a grid of 2001 × 2584 cells exceeds the limit; use a resolution of about 0.682 m or coarser" }, ["name", "resolution=resolution_m"]);
    expect(Object.keys(p.fields)).toEqual(["resolution_m"]);
  });
  it("files a conflict about a name under that field", () => {
    const p = describeProblem(409, { detail: "a mission named 'demo' exists already" }, ["named=name", "water"]);
    expect(p.fields).toEqual({ name: "a mission named 'demo' exists already" });
    expect(describeProblem(404, { detail: "no mission named x" }, ["named=name"]).fields).toEqual({});
  });
  it("explains 401 and 403", () => {
    expect(describeProblem(401, { detail: "unknown or revoked token" }).message).toMatch(/^Not signed in: unknown or revoked token\. Paste/);
    expect(describeProblem(403, { detail: "this needs the planner role; token 'v' has viewer" }).message).toMatch(/^Not allowed with this token: this needs the planner role/);
  });
  it("copes with bodies that are not the usual shape", () => {
    expect(describeProblem(500, null).message).toBe("Server error (500): the server answered 500");
    expect(describeProblem(404, "plain text").message).toBe("plain text");
  });
});

describe("fieldNamedIn / fieldPath", () => {
  it("matches whole words only", () => {
    expect(fieldNamedIn("a_max_extra is wrong", ["a_max"])).toBeNull();
    expect(fieldNamedIn("shore_s must be a positive number", ["center_s", "shore_s"])).toBe("shore_s");
  });
  it("drops the location prefix", () => {
    expect(fieldPath(["query", "lon"])).toBe("lon");
    expect(fieldPath(["body", "banks", 0, "fraction"])).toBe("banks.0.fraction");
  });
});

describe("problemOf", () => {
  it("recognises network failures and ApiErrors", () => {
    expect(problemOf(new TypeError("Failed to fetch")).status).toBe(0);
    const e = new ApiError({ status: 409, message: "exists", fields: {} });
    expect(problemOf(e).message).toBe("exists");
    expect(e.status).toBe(409);
  });
});
