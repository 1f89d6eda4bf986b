/** What a view (planner, dashboard) is given when it mounts. See frontend/README.md. */
import type { Api, Mission } from "./api/client";
import type { AppConfig } from "./api/config";
import type { TokenStore } from "./api/token";
import type { MissionMap, MissionMapOptions } from "./map";

export interface ViewContext {
  /** the typed API client (bearer token attached) */
  api: Api;
  /** the operator token store (e.g. for a streaming fetch of /api/v1/stream) */
  tokens: TokenStore;
  /** public server settings (tile URL …) */
  config: AppConfig;
  /** the mission shown */
  missionId: number;
  mission: Mission;
  /** a shared map in `el`, configured with the tile URL; call `.showMission(mission)` */
  createMap(el: HTMLElement, options?: MissionMapOptions): MissionMap;
  /** aborted when the view is unmounted: pass to fetches and timers */
  signal: AbortSignal;
  /** show a short status message in the app's notification area */
  notify(message: string, kind?: "info" | "error"): void;
}

/** A mounted view; the shell calls the returned function when it leaves the view. */
export type Unmount = () => void;
