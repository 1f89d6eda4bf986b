/** Hash routes: `#/missions/1/plan[/section]`, `#/missions/1/fleet`, `#/missions/new`, `#/`. */

export const PLAN_SECTIONS = ["mission", "regions", "paths", "windows", "solve", "results", "simulate", "publish"] as const;
export type PlanSection = (typeof PLAN_SECTIONS)[number];

export type Route =
  | { view: "home" }
  | { view: "new" }
  | { view: "plan"; missionId: number; section: PlanSection }
  | { view: "fleet"; missionId: number };

export function parseRoute(hash: string): Route {
  const parts = hash.replace(/^#\/?/, "").split("?")[0]!.split("/").filter(Boolean);
  if (parts[0] !== "missions") return { view: "home" };
  if (parts[1] === "new" && parts.length === 2) return { view: "new" };
  const id = Number(parts[1]);
  if (!Number.isInteger(id) || id <= 0 || !/^\d+$/.test(parts[1] ?? "")) return { view: "home" };
  if (parts[2] === "fleet") return { view: "fleet", missionId: id };
  const section = (PLAN_SECTIONS as readonly string[]).includes(parts[3] ?? "") ? (parts[3] as PlanSection) : "mission";
  return { view: "plan", missionId: id, section };
}

export function formatRoute(route: Route): string {
  switch (route.view) {
    case "home":
      return "#/";
    case "new":
      return "#/missions/new";
    case "plan":
      return route.section === "mission" ? `#/missions/${route.missionId}/plan` : `#/missions/${route.missionId}/plan/${route.section}`;
    case "fleet":
      return `#/missions/${route.missionId}/fleet`;
  }
}

/** True when two routes show the same view of the same mission (a section change only). */
export function sameView(a: Route, b: Route): boolean {
  if (a.view !== b.view) return false;
  if ((a.view === "plan" || a.view === "fleet") && (b.view === "plan" || b.view === "fleet")) return a.missionId === b.missionId;
  return true;
}
