/** The response shapes the dashboard reads, in the API's own field names.
 *
 * Where `frontend/openapi.json` has a schema, the type is the generated one. The telemetry
 * operations below answer untyped JSON in today's schema (`additionalProperties: true`), so
 * their shapes are written here against what the server sends (`app/services/telemetry.py`:
 * `fix_json`, `fleet_summary`; `app/api/routes/telemetry.py`: `_event_json`). When the schema
 * types them, each becomes one line, `export type FixOut = Schemas["…"];`, and nothing else
 * changes. */
import type { Schemas } from "../api/client";

export type Manifest = Schemas["Manifest"];
export type ManifestEntry = Schemas["ManifestEntry"];

/** A stored fix (`GET /drifters/{id}/fixes`, the fleet summary's `last_fix`). */
export type FixOut = {
  t: string;
  lat: number;
  lon: number;
  mode: "drift" | "actuate";
  seq: number | null;
  policy_sha: string | null;
  battery_v: number | null;
  hdop: number | null;
  sats: number | null;
};

/** One drifter of the fleet summary (`GET /fleet`). */
export type FleetEntryOut = {
  drifter_id: number;
  name: string;
  mission_id: number;
  path_choice: string;
  /** fixes stored */
  fixes: number;
  last_fix: FixOut | null;
  mode: "drift" | "actuate" | null;
  battery_v: number | null;
  branch_reached: string | null;
  /** share of its tracked time actuated (0 while none is tracked) */
  actuated_fraction: number;
  /** open (unacknowledged) events by kind */
  alerts: { [kind: string]: number };
};

/** A fleet event (`GET /events`, `POST /events/{id}/acknowledge`). */
export type EventOut = {
  id: number;
  drifter_id: number;
  kind: string;
  t: string;
  detail: { [key: string]: unknown };
  acknowledged_at: string | null;
  acknowledged_by: string | null;
};

/** A policy's danger and target lines and its failing cells (`GET /policies/{id}/contours`,
 * GeoJSON served as application/geo+json, outside openapi-fetch's JSON model). */
export type ContoursOut = {
  type: "FeatureCollection";
  features: {
    type: "Feature";
    geometry: { type: "MultiLineString" | "MultiPolygon"; coordinates: unknown[] };
    properties: { role: "danger" | "target" | "infeasible" | "cut_off"; level?: number | null };
  }[];
};
