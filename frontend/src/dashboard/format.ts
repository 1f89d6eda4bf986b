/** Text the dashboard shows: fix ages, branch counts, battery and fractions. */
import type { DrifterState } from "./model";

/** Age of a fix for a glance: "now", "42 s", "7 min", "2 h 05 min", "3 d 4 h". Negative ages
 * (a fix stamped slightly ahead of this computer's clock) read as "now". */
export function formatAge(seconds: number): string {
  if (!Number.isFinite(seconds)) return "—";
  const s = Math.floor(Math.max(0, seconds));
  if (s < 1) return "now";
  if (s < 60) return `${s} s`;
  const min = Math.floor(s / 60);
  if (min < 60) return `${min} min`;
  const h = Math.floor(min / 60);
  if (h < 24) return `${h} h ${String(min % 60).padStart(2, "0")} min`;
  const d = Math.floor(h / 24);
  return `${d} d ${h % 24} h`;
}

export type Freshness = "fresh" | "late" | "stale" | "none";

/** "stale" past the server's threshold, "late" past half of it. */
export function freshness(ageS: number | null, staleAfterS: number): Freshness {
  if (ageS === null || !Number.isFinite(ageS)) return "none";
  if (ageS > staleAfterS) return "stale";
  if (ageS > staleAfterS / 2) return "late";
  return "fresh";
}

export interface BranchCount {
  pathChoice: string;
  assigned: number;
  /** drifters whose latest fix in a branch region is in their own path choice's branch */
  reached: number;
}

/** Per path choice: drifters assigned and how many reached their own branch, in `order`
 * (the mission's path choices) and then any other path choice by first appearance. */
export function branchCounts(drifters: Iterable<DrifterState>, order: readonly string[] = []): BranchCount[] {
  const counts = new Map<string, BranchCount>();
  for (const name of order) counts.set(name, { pathChoice: name, assigned: 0, reached: 0 });
  for (const d of drifters) {
    let c = counts.get(d.pathChoice);
    if (!c) counts.set(d.pathChoice, (c = { pathChoice: d.pathChoice, assigned: 0, reached: 0 }));
    c.assigned += 1;
    if (d.branchReached === d.pathChoice) c.reached += 1;
  }
  return [...counts.values()].filter((c) => c.assigned > 0);
}

/** "10 of 10 in side, 19 of 20 in main" */
export function branchCountText(counts: readonly BranchCount[]): string {
  if (!counts.length) return "no drifters assigned";
  return counts.map((c) => `${c.reached} of ${c.assigned} in ${c.pathChoice}`).join(", ");
}

export function formatBattery(volts: number | null): string {
  return volts === null ? "—" : `${volts.toFixed(2)} V`;
}

export function formatPercent(fraction: number | null): string {
  if (fraction === null || !Number.isFinite(fraction)) return "—";
  const p = Math.min(Math.max(fraction, 0), 1) * 100;
  return p > 0 && p < 1 ? "<1 %" : `${Math.round(p)} %`;
}

/** A fix time as UTC clock time, "14:03:07Z". */
export function formatClock(iso: string): string {
  const d = new Date(iso);
  return Number.isNaN(d.getTime()) ? iso : `${d.toISOString().slice(11, 19)}Z`;
}

/** The short form of a policy hash: its first 10 hex digits. */
export function shortSha(sha: string | null | undefined): string {
  return sha ? sha.slice(0, 10) : "—";
}
