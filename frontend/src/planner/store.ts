/** The planner's copy of one mission's server state, loaded per resource; sections subscribe
 * to the resources they show and reload them after a change. */
import { unwrap, type Drifter, type FlowFile, type Job, type Mission, type PathChoice, type Policy, type Schemas, type Window } from "../api/client";
import type { ViewContext } from "../context";
import type { Position } from "../map/geo";
import { MarginStore, marginKey } from "./margins";

export interface RegionFeature {
  type: "Feature";
  properties: { label: string; [k: string]: unknown };
  geometry: { type: "Polygon" | "MultiPolygon"; coordinates: unknown };
}
export interface RegionCollection {
  type: "FeatureCollection";
  features: RegionFeature[];
}

export interface Resources {
  mission: Mission;
  regions: RegionCollection;
  choices: PathChoice[];
  windows: Window[];
  flowFiles: FlowFile[];
  policies: Policy[];
  jobs: Job[];
  drifters: Drifter[];
  /** what publishing now would freeze and refuse (GET …/publication-check) */
  readiness: Schemas["PublicationCheckOut"];
}
export type ResourceName = keyof Resources;

type Listener<K extends ResourceName> = (value: Resources[K]) => void;

export class PlannerData {
  private values: Partial<Resources> = {};
  private listeners: { [K in ResourceName]?: Set<Listener<K>> } = {};
  private pending: Partial<Record<ResourceName, Promise<unknown>>> = {};
  /** The launch line picked in the Simulate step ([] until it has two ends): the Results
   * step measures robustness margins from it. Planner state, not the server's. */
  launch: Position[] = [];
  /** Robustness margins measured per window, dropped when what they depend on changes. */
  readonly margins = new MarginStore((w) => marginKey(w, this.get("policies") ?? [], this.get("mission"), this.get("windows")));

  constructor(readonly ctx: ViewContext) {
    this.values.mission = ctx.mission;
    for (const r of ["policies", "mission", "windows"] as const) this.watch(r, () => this.margins.revalidate());
  }

  get<K extends ResourceName>(name: K): Resources[K] | undefined {
    return this.values[name] as Resources[K] | undefined;
  }

  set<K extends ResourceName>(name: K, value: Resources[K]): void {
    this.values[name] = value;
    const set = this.listeners[name] as Set<Listener<K>> | undefined;
    set?.forEach((fn) => fn(value));
  }

  /** Call `fn` now (if loaded) and on every change; returns the unsubscribe function. */
  watch<K extends ResourceName>(name: K, fn: Listener<K>): () => void {
    const set = (this.listeners[name] ??= new Set() as never) as Set<Listener<K>>;
    set.add(fn);
    const v = this.values[name];
    if (v !== undefined) fn(v as Resources[K]);
    return () => set.delete(fn);
  }

  /** Fetch a resource again from the server (concurrent calls share one request). */
  async load<K extends ResourceName>(name: K): Promise<Resources[K]> {
    const running = this.pending[name];
    if (running) return running as Promise<Resources[K]>;
    const p = this.fetch(name).then(
      (v) => {
        delete this.pending[name];
        this.set(name, v);
        return v;
      },
      (err) => {
        delete this.pending[name];
        throw err;
      },
    );
    this.pending[name] = p;
    return p;
  }

  private async fetch<K extends ResourceName>(name: K): Promise<Resources[K]> {
    const { api, missionId: mission_id } = this.ctx;
    const path = { params: { path: { mission_id } } };
    const signal = this.ctx.signal;
    let v: unknown;
    switch (name) {
      case "mission":
        v = await unwrap(api.GET("/api/v1/missions/{mission_id}", { ...path, signal }));
        break;
      case "regions":
        v = await unwrap(api.GET("/api/v1/missions/{mission_id}/regions", { ...path, signal }));
        break;
      case "choices":
        v = await unwrap(api.GET("/api/v1/missions/{mission_id}/path-choices", { ...path, signal }));
        break;
      case "windows":
        v = await unwrap(api.GET("/api/v1/missions/{mission_id}/windows", { ...path, signal }));
        break;
      case "flowFiles":
        v = await unwrap(api.GET("/api/v1/missions/{mission_id}/flow-files", { ...path, signal }));
        break;
      case "policies":
        v = await unwrap(api.GET("/api/v1/missions/{mission_id}/policies", { ...path, signal }));
        break;
      case "jobs":
        v = await unwrap(api.GET("/api/v1/jobs", { params: { query: { mission_id, limit: 500 } }, signal }));
        break;
      case "drifters":
        v = await unwrap(api.GET("/api/v1/drifters", { signal }));
        break;
      case "readiness":
        v = await unwrap(api.GET("/api/v1/missions/{mission_id}/publication-check", { ...path, signal }));
        break;
    }
    return v as Resources[K];
  }
}

/** Region labels in their natural order: R1, R2, …, R10, then others alphabetically. */
export function sortLabels(labels: Iterable<string>): string[] {
  return [...labels].sort((a, b) => a.localeCompare(b, undefined, { numeric: true, sensitivity: "base" }));
}
