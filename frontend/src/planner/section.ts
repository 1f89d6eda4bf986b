/** What each planner section gets, and what it gives back. */
import type { ViewContext } from "../context";
import type { MissionMap } from "../map";
import type { PlanSection } from "../shell/router";
import type { PlannerData } from "./store";
import type { RegionsLayer } from "./regionsLayer";

export interface SectionEnv {
  ctx: ViewContext;
  data: PlannerData;
  map: MissionMap;
  /** a box over the map's top-right corner for this section's legend/readout */
  overlay: HTMLElement;
  go(section: PlanSection): void;
  /** the regions drawn on the map (shared by the Regions and Paths steps) */
  regions: RegionsLayer;
  /** poll the jobs now (after enqueueing or retrying) */
  kickJobs(): void;
  hooks: PlannerHooks;
}

export interface PlannerHooks {
  missionChanged(mission: ViewContext["mission"]): void;
  missionDeleted(): void;
}

export interface Section {
  title: string;
  el: HTMLElement;
  /** the section became visible: show its map layers and overlay */
  show(): void;
  /** another section is shown */
  hide(): void;
  destroy?(): void;
}
