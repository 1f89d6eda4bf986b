/** Tracks for the map: mode runs as polylines, and a heading from recent movement. */
import { bearingDeg } from "../map/arrows";
import { distanceM } from "../map/geo";
import type { Fix, Mode } from "./model";

export interface TrackSegment {
  mode: Mode;
  /** [lat, lon] points, Leaflet order */
  points: [number, number][];
}

/** What drawing the next fix (in fix-time order) does: extend the open run to the fix's
 * point (the leg from the previous fix, drawn in that fix's mode), and/or start a new run at
 * the fix in its own mode (the first fix, a mode change, or after a silence longer than
 * `gapS`, across which no leg is drawn). The live map feeds it fix by fix. */
export class TrackBuilder {
  private prev: Fix | null = null;
  private mode: Mode | null = null;

  constructor(private readonly gapS = 300) {}

  push(f: Fix): { extend: [number, number] | null; start: Mode | null } {
    const gap = this.prev !== null && (f.tMs - this.prev.tMs) / 1000 > this.gapS;
    const extend: [number, number] | null = this.prev !== null && !gap ? [f.lat, f.lon] : null;
    const start = this.mode === null || gap || this.mode !== f.mode ? f.mode : null;
    if (start) this.mode = start;
    this.prev = f;
    return { extend, start };
  }
}

/** Split a track (fix-time order) into runs of one controller mode, as `TrackBuilder` draws
 * them: each run ends at the first fix of the next, so the line stays connected; runs of a
 * single point (nothing drawn) are left out unless that is all there is. */
export function segmentTrack(fixes: readonly Fix[], gapS = 300): TrackSegment[] {
  const out: TrackSegment[] = [];
  const builder = new TrackBuilder(gapS);
  for (const f of fixes) {
    const step = builder.push(f);
    if (step.extend) out.at(-1)?.points.push(step.extend);
    if (step.start) out.push({ mode: step.start, points: [[f.lat, f.lon]] });
  }
  return out.filter((s) => s.points.length > 1 || out.length === 1);
}

/** The fixes added at the end of `track` since it was `drawn` (an earlier state of the same
 * track), or null when it changed otherwise (a late fix inserted, old fixes dropped) and must
 * be drawn again from the start. Fixes are compared by identity, as `insertFix` keeps them. */
export function appendedSince(track: readonly Fix[], drawn: readonly Fix[] | null): Fix[] | null {
  if (!drawn || drawn.length === 0 || track.length < drawn.length) return null;
  if (track[0] !== drawn[0] || track[drawn.length - 1] !== drawn[drawn.length - 1]) return null;
  return track.slice(drawn.length);
}

/** Direction of travel, degrees clockwise from north: from the latest fix back to the most
 * recent earlier fix at least `minDistanceM` away (so 2 m of GPS noise between fixes does not
 * spin the arrow), looking back no more than `maxAgeS`. Null when it has not moved that far. */
export function headingOf(track: readonly Fix[], minDistanceM = 8, maxAgeS = 180): number | null {
  const last = track.at(-1);
  if (!last) return null;
  for (let k = track.length - 2; k >= 0; k--) {
    const f = track[k]!;
    if ((last.tMs - f.tMs) / 1000 > maxAgeS) break;
    const d = distanceM([f.lon, f.lat], [last.lon, last.lat]);
    if (d >= minDistanceM) {
      const rad = Math.PI / 180;
      const east = (last.lon - f.lon) * Math.cos(((last.lat + f.lat) / 2) * rad);
      const north = last.lat - f.lat;
      return bearingDeg(east, north);
    }
  }
  return null;
}
