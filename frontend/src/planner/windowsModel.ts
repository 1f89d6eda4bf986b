/** How a tidal window reads in the planner's lists (pure, tested). */
import type { Window } from "../api/client";
import { formatTimeOfDay } from "./validate";

export function describeValidity(w: Pick<Window, "validity">): string {
  const v = w.validity;
  return v.kind === "time_of_day" ? `${formatTimeOfDay(v.start)}–${formatTimeOfDay(v.end)} UTC` : `tidal phase ${v.start}°–${v.end}°`;
}

export function describeFlow(flow: Record<string, unknown>, files: { id: number; filename: string }[] = []): string {
  if (flow.kind === "synthetic") {
    const amp = Number(flow.tidal_amplitude ?? 0);
    return `synthetic: Q ${flow.discharge} m³/s${amp ? ` ± ${amp}` : ""}, phase ${flow.phase}, depth ${flow.depth} m`;
  }
  const f = files.find((x) => x.id === flow.flow_file_id);
  return `file: ${f ? f.filename : `#${flow.flow_file_id}`}${flow.time ? ` at ${flow.time}` : ""}`;
}

