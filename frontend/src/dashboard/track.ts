/** Tracks for the map: mode runs as polylines, and a heading from recent movement. */
import { bearingDeg } from "../map/arrows";
import { distanceM } from "../map/geo";
import type { Fix, Mode } from "./model";

export interface TrackSegment {
  mode: Mode;
  /** [lat, lon] points, Leaflet order */
  points: [number, number][];
}

/** Split a track (fix-time order) into runs of one controller mode. The leg from a fix to the
 * next belongs to the earlier fix's mode (the mode it held until the next report), so a run
 * ends at the first fix of the next run and the line stays connected. A silence longer than
 * `gapS` breaks the line (no leg is drawn across it). */
export function segmentTrack(fixes: readonly Fix[], gapS = 300): TrackSegment[] {
  const out: TrackSegment[] = [];
  let current: TrackSegment | null = null;
  for (let k = 0; k < fixes.length; k++) {
    const f = fixes[k]!;
    const prev = k > 0 ? fixes[k - 1]! : null;
    const gap = prev !== null && (f.tMs - prev.tMs) / 1000 > gapS;
    if (current && !gap) current.points.push([f.lat, f.lon]); // the leg prev → f, prev's mode
    if (!current || gap || current.mode !== f.mode) {
      current = { mode: f.mode, points: [[f.lat, f.lon]] };
      out.push(current);
    }
  }
  return out.filter((s) => s.points.length > 1 || out.length === 1);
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
