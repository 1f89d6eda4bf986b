import { describe, expect, it } from "vitest";
import { DEFAULT_CONFIG, loadConfig, parseConfig } from "./config";

describe("parseConfig", () => {
  it("keeps a http(s) or root-relative tile URL and the limits", () => {
    const c = parseConfig({ tile_url: "https://tiles.example/{z}/{x}/{y}.png", version: "0.1", max_cells: 4000000, stale_after_s: 120 });
    expect(c.tile_url).toBe("https://tiles.example/{z}/{x}/{y}.png");
    expect(c.max_cells).toBe(4000000);
    expect(c.stale_after_s).toBe(120);
    expect(parseConfig({ tile_url: "/tiles/{z}/{x}/{y}.png" }).tile_url).toBe("/tiles/{z}/{x}/{y}.png");
  });
  it("treats empty, odd or hostile values as absent", () => {
    expect(parseConfig({ tile_url: "" }).tile_url).toBeNull();
    expect(parseConfig({ tile_url: "javascript:alert(1)" }).tile_url).toBeNull();
    expect(parseConfig({ max_cells: "many", stale_after_s: -1 })).toMatchObject({ max_cells: null, stale_after_s: null });
    expect(parseConfig(null)).toEqual(DEFAULT_CONFIG);
  });
});

describe("loadConfig", () => {
  it("falls back to the defaults on 404 and network errors", async () => {
    const notFound = (async () => new Response("{}", { status: 404 })) as unknown as typeof fetch;
    const down = (async () => { throw new TypeError("Failed to fetch"); }) as unknown as typeof fetch;
    expect(await loadConfig(notFound)).toEqual(DEFAULT_CONFIG);
    expect(await loadConfig(down)).toEqual(DEFAULT_CONFIG);
    const ok = (async () => new Response(JSON.stringify({ tile_url: "", version: "1" }), { status: 200 })) as unknown as typeof fetch;
    expect((await loadConfig(ok)).version).toBe("1");
  });
});
