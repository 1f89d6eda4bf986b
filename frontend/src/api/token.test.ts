import { describe, expect, it } from "vitest";
import { MemoryStore, TOKEN_KEY, TokenStore, normalizeToken, takeTokenFromUrl } from "./token";

describe("takeTokenFromUrl", () => {
  it("takes #token= and leaves no fragment", () => {
    expect(takeTokenFromUrl("http://h:8000/#token=dn_abc")).toEqual({ token: "dn_abc", url: "http://h:8000/" });
  });
  it("keeps the route after #token=…&", () => {
    expect(takeTokenFromUrl("http://h/#token=dn_x&/missions/2/plan")).toEqual({ token: "dn_x", url: "http://h/#/missions/2/plan" });
  });
  it("takes ?token= and keeps other parameters and the route", () => {
    const r = takeTokenFromUrl("http://h/?a=1&token=dn_q#/missions/1/fleet");
    expect(r.token).toBe("dn_q");
    expect(r.url).toBe("http://h/?a=1#/missions/1/fleet");
  });
  it("removes a lone ?token= completely", () => {
    expect(takeTokenFromUrl("http://h/?token=dn_q").url).toBe("http://h/");
  });
  it("leaves a URL without a token untouched", () => {
    const href = "http://h/#/missions/1/plan/regions";
    expect(takeTokenFromUrl(href)).toEqual({ token: null, url: href });
  });
  it("treats an empty token as none but still strips it", () => {
    expect(takeTokenFromUrl("http://h/#token=").token).toBeNull();
  });
});

describe("normalizeToken", () => {
  it("trims and drops a Bearer prefix", () => {
    expect(normalizeToken("  Bearer dn_abc \n")).toBe("dn_abc");
  });
  it("refuses empty text and inner whitespace", () => {
    expect(normalizeToken("   ")).toBeNull();
    expect(normalizeToken("dn_a b")).toBeNull();
    expect(normalizeToken("dn_a\u0000")).toBeNull();
  });
});

describe("TokenStore", () => {
  it("adopts a URL token into storage and returns the clean URL", () => {
    const mem = new MemoryStore();
    const store = new TokenStore(mem);
    expect(store.adoptFromUrl("http://h/#token=dn_1")).toBe("http://h/");
    expect(mem.getItem(TOKEN_KEY)).toBe("dn_1");
    expect(store.adoptFromUrl("http://h/#/missions/1/plan")).toBeNull();
    expect(store.get()).toBe("dn_1");
    store.clear();
    expect(store.get()).toBeNull();
  });
  it("survives storage that throws (private browsing)", () => {
    const broken = { getItem: () => { throw new Error("x"); }, setItem: () => { throw new Error("x"); }, removeItem: () => { throw new Error("x"); } };
    const store = new TokenStore(broken);
    expect(() => store.set("dn_1")).not.toThrow();
    expect(store.get()).toBeNull();
  });
});
