/** The response shapes the dashboard reads, in the API's own field names: the schemas of the
 * generated `src/api/schema.d.ts` (from `frontend/openapi.json`). */
import type { Schemas } from "../api/client";

export type Manifest = Schemas["Manifest"];
export type ManifestEntry = Schemas["ManifestEntry"];
/** A stored fix (`GET /drifters/{id}/fixes`, the fleet summary's `last_fix`). */
export type FixOut = Schemas["FixOut"];
/** One drifter of the fleet summary (`GET /fleet`). */
export type FleetEntryOut = Schemas["FleetDrifter"];
/** A fleet event (`GET /events`, `POST /events/{id}/acknowledge`). */
export type EventOut = Schemas["EventOut"];
/** A policy's danger and target lines and its failing cells (`GET /policies/{id}/contours`,
 * served as application/geo+json). */
export type ContoursOut = Schemas["Contours"];
