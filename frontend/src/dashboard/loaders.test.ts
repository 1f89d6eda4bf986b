import { describe, expect, it, vi } from "vitest";
import { createApi } from "../api/client";
import { MemoryStore, TokenStore } from "../api/token";
import { HISTORY_S, Loader } from "./loaders";
import { alertList, contourView, initialState, reduce, type DashboardEvent, type DashboardState } from "./reducer";

const T0 = Date.parse("2026-12-16T12:00:00Z");
const iso = (s: number) => new Date(T0 + s * 1000).toISOString();
const fixJson = (s: number, sha: string | null = null) => ({ t: iso(s), lat: 38.24, lon: -121.52, mode: "drift", seq: s, policy_sha: sha, battery_v: 12.1, hdop: null, sats: null });
const json = (body: unknown, status = 200) => new Response(JSON.stringify(body), { status, headers: { "Content-Type": "application/json" } });

/** A server answering what the dashboard asks, today's response shapes; records the requests. */
function server(overrides: Record<string, () => Response> = {}) {
  const seen: string[] = [];
  const auth = new Set<string | null>();
  const routes: Record<string, () => Response> = {
    "GET /api/v1/config": () => json({ stale_after_s: 120, version: "x", tile_url: "" }),
    "GET /api/v1/missions/1/path-choices": () => json([{ name: "side" }, { name: "main" }]),
    "GET /api/v1/fleet": () =>
      json([
        { drifter_id: 2, name: "e-002", mission_id: 1, path_choice: "main", fixes: 1, last_fix: fixJson(0, "aaaa"), mode: "drift", battery_v: 12.1, branch_reached: null, actuated_fraction: 0, alerts: { stale: 1 } },
        { drifter_id: 3, name: "e-003", mission_id: 1, path_choice: "main", fixes: 0, last_fix: null, mode: null, battery_v: null, branch_reached: null, actuated_fraction: 0, alerts: {} },
      ]),
    "GET /api/v1/events": () => json([{ id: 7, drifter_id: 2, kind: "stale", t: iso(0), detail: {}, acknowledged_at: null, acknowledged_by: null }]),
    "GET /api/v1/drifters/2/fixes": () => json([fixJson(-20, "aaaa"), fixJson(-10, "aaaa"), fixJson(0, "aaaa")]),
    "GET /api/v1/drifters/2/manifest": () =>
      json({ drifter: "e-002", mission: "demo", path_choice: "main", missing: [], publication_id: 1, tidal_reference: { epoch: iso(0), epoch_unix_s: 0, period_s: 44714 },
        policies: [{ window: "ebb", validity: { kind: "time_of_day", start: 0, end: 3600 }, policy_id: 4, sha256: "AAAA", size: 1, url: "/x", created_at: iso(0), current: true, certified: true, feasible: true, overridden: false }] }), // prettier-ignore
    "GET /api/v1/policies/4/contours": () => new Response('{"type":"FeatureCollection","features":[]}', { headers: { "Content-Type": "application/geo+json" } }),
    ...overrides,
  };
  const fetch = async (input: RequestInfo | URL, init?: RequestInit) => {
    const request = input instanceof Request ? input : new Request(new URL(String(input), "http://test"), init);
    const url = new URL(request.url);
    const key = `${request.method} ${url.pathname}`;
    seen.push(`${key}${url.search}`);
    auth.add(request.headers.get("Authorization"));
    const route = routes[key];
    return route ? route() : json({ title: "Not Found", status: 404 }, 404);
  };
  return { fetch, seen, auth };
}

function mount(s: ReturnType<typeof server>) {
  const tokens = new TokenStore(new MemoryStore());
  tokens.set("dn_test");
  const api = createApi({ tokens, baseUrl: "http://test", fetch: s.fetch });
  const errors: string[] = [];
  const notes: string[] = [];
  const store = {
    state: initialState() as DashboardState,
    dispatch(event: DashboardEvent) {
      this.state = reduce(this.state, event);
    },
  };
  const loader = new Loader({ api, signal: new AbortController().signal }, 1, store, (err) => errors.push(String(err)), (m) => notes.push(m));
  return { loader, store, errors, notes };
}

describe("the dashboard's loader", () => {
  it("loads the settings, the fleet, its events, then each drifter's history and manifest", async () => {
    const s = server();
    const { loader, store, errors } = mount(s);
    await loader.start();
    expect(store.state.staleAfterS).toBe(120);
    expect(store.state.choiceOrder).toEqual(["side", "main"]);
    expect(alertList(store.state).map((e) => e.id)).toEqual([7]);
    await vi.waitFor(() => expect(store.state.fleet.drifters.get(2)!.track).toHaveLength(3));
    await vi.waitFor(() => expect(store.state.manifests.get("main")).toHaveLength(1));
    expect(s.seen).toContain(`GET /api/v1/fleet?mission_id=1`);
    expect(s.seen).toContain(`GET /api/v1/drifters/2/fixes?since=${encodeURIComponent(new Date(T0 - HISTORY_S * 1000).toISOString())}&limit=4000`);
    expect(s.seen.filter((r) => r.includes("/manifest"))).toEqual(["GET /api/v1/drifters/2/manifest"]); // one per path choice
    expect(s.seen.some((r) => r.includes("/drifters/3/"))).toBe(false); // no fix, no history
    // The contours of the policy in use, asked for once.
    loader.contours(contourView(store.state).missing);
    loader.contours(contourView(store.state).missing);
    await vi.waitFor(() => expect(contourView(store.state).shown.size).toBe(1));
    expect(s.seen.filter((r) => r.includes("/contours"))).toHaveLength(1);
    expect([...s.auth]).toEqual(["Bearer dn_test"]); // every request through the client with the token
    expect(errors).toEqual([]);
  });

  it("keeps the defaults when the settings cannot be read", async () => {
    const { loader, store, errors } = mount(server({ "GET /api/v1/config": () => json({}, 503), "GET /api/v1/missions/1/path-choices": () => json({}, 500) }));
    await loader.settings();
    expect(store.state.staleAfterS).toBe(600);
    expect(store.state.choiceOrder).toEqual([]);
    expect(errors).toEqual([]);
  });

  it("acknowledges an alert", async () => {
    const s = server({ "POST /api/v1/events/7/acknowledge": () => json({ id: 7, drifter_id: 2, kind: "stale", t: iso(0), detail: {}, acknowledged_at: iso(5), acknowledged_by: "me" }) });
    const { loader, store, notes, errors } = mount(s);
    await loader.start();
    await loader.acknowledge(alertList(store.state)[0]!);
    expect(s.seen).toContain("POST /api/v1/events/7/acknowledge");
    expect(alertList(store.state)).toEqual([]);
    expect(store.state.fleet.drifters.get(2)!.alerts).toEqual({});
    expect(store.state.acknowledging.size).toBe(0);
    expect(notes).toEqual(["Stale alert of e-002 acknowledged."]);
    expect(errors).toEqual([]);
  });

  it("drops an alert the server no longer has, keeps one it refused to acknowledge", async () => {
    const gone = mount(server()); // no such event: 404
    await gone.loader.start();
    await gone.loader.acknowledge(alertList(gone.store.state)[0]!);
    expect(alertList(gone.store.state)).toEqual([]);
    expect(gone.store.state.fleet.drifters.get(2)!.alerts).toEqual({ stale: 1 }); // the summary will say
    expect(gone.errors).toEqual([]);
    gone.loader.close(); // the coalesced reload of the events it asked for
    const refused = mount(server({ "POST /api/v1/events/7/acknowledge": () => json({ title: "Internal Server Error", status: 500 }, 500) }));
    await refused.loader.start();
    await refused.loader.acknowledge(alertList(refused.store.state)[0]!);
    expect(alertList(refused.store.state).map((e) => e.id)).toEqual([7]);
    expect(refused.store.state.acknowledging.size).toBe(0);
    expect(refused.errors).toHaveLength(1);
    expect(refused.notes).toEqual([]);
  });
});
