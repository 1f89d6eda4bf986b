/** Public server settings the app needs before anything else (`GET /api/v1/config`). */

export interface AppConfig {
  /** XYZ tile URL template ({z}/{x}/{y}); null: no base map, the plain water-on-land look. */
  tile_url: string | null;
  tile_attribution: string | null;
  version: string | null;
  /** a drifter silent this long is stale, s */
  stale_after_s: number | null;
  max_cells: number | null;
  max_body_bytes: number | null;
  max_upload_bytes: number | null;
  max_flow_arrows: number | null;
  max_sim_drifters: number | null;
  max_sim_duration_s: number | null;
}

export const DEFAULT_CONFIG: AppConfig = {
  tile_url: null,
  tile_attribution: null,
  version: null,
  stale_after_s: null,
  max_cells: null,
  max_body_bytes: null,
  max_upload_bytes: null,
  max_flow_arrows: null,
  max_sim_drifters: null,
  max_sim_duration_s: null,
};

const NUMBERS = ["stale_after_s", "max_cells", "max_body_bytes", "max_upload_bytes", "max_flow_arrows", "max_sim_drifters", "max_sim_duration_s"] as const;

/** Accept what a server sends, dropping anything that is not what we expect (an empty or
 * non-http tile URL means no base map). */
export function parseConfig(body: unknown): AppConfig {
  const out: AppConfig = { ...DEFAULT_CONFIG };
  if (typeof body !== "object" || body === null) return out;
  const b = body as Record<string, unknown>;
  const text = (x: unknown) => (typeof x === "string" && x.trim() ? x.trim() : null);
  const tile = text(b.tile_url);
  out.tile_url = tile && (/^https?:\/\//.test(tile) || tile.startsWith("/")) ? tile : null;
  out.tile_attribution = text(b.tile_attribution);
  out.version = text(b.version);
  for (const k of NUMBERS) {
    const v = b[k];
    out[k] = typeof v === "number" && Number.isFinite(v) && v > 0 ? v : null;
  }
  return out;
}

/** Read the config; a server without the endpoint (or unreachable) gives the defaults. */
export async function loadConfig(fetchImpl: typeof fetch = fetch): Promise<AppConfig> {
  try {
    const r = await fetchImpl("/api/v1/config", { headers: { Accept: "application/json" } });
    if (!r.ok) return { ...DEFAULT_CONFIG };
    return parseConfig(await r.json());
  } catch {
    return { ...DEFAULT_CONFIG };
  }
}
