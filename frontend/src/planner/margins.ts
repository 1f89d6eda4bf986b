/** The margins of a policy set (one tidal window's policies, one per path choice), issue 12:
 * the design margins the solves assume, from the mission's values, and the robustness margin
 * measured on the operator's request (the largest worst-case wind at which no simulated drifter
 * beaches, `POST …/simulations` with `robustness_margin`). Pure view model and the planner's
 * per-window store of measured margins, which drops a margin once the window's policies (or
 * what the simulation is built from) change, so a stale margin is never shown as current. */
import type { Mission, Policy, Window } from "../api/client";
import { latestPolicies } from "./policySet";
import type { Robustness } from "./simulation";

/** The mission's values the design margins come from. */
export type DesignValues = Pick<Mission, "a_max" | "b_max" | "a_push" | "model_error">;

export interface DesignMargins {
  /** the bank push the solves use for V_shore: ā_push + δ, m/s */
  push_m_s: number;
  /** the drifter's speed over wind and model error for V_center: ā − b̄ − δ, m/s */
  advantage_m_s: number;
  pushText: string;
  advantageText: string;
  /** said when the advantage is not above 0 (the centre cannot be reached against the wind) */
  warning: string | null;
}

/** Speeds to the centimetre per second, as the mission form takes them: 0.45, 0.1. */
const v = (x: number): string => String(+x.toFixed(3));
const ms = (x: number): string => `${x.toFixed(3)} m/s`;

export function designMargins(m: DesignValues): DesignMargins {
  const push = m.a_push + m.model_error;
  const advantage = m.a_max - m.b_max - m.model_error;
  return {
    push_m_s: push,
    advantage_m_s: advantage,
    pushText: `${v(push)} m/s (ā_push ${v(m.a_push)} + δ ${v(m.model_error)})`,
    advantageText: `${v(advantage)} m/s (ā ${v(m.a_max)} − b̄ ${v(m.b_max)} − δ ${v(m.model_error)})`,
    warning: advantage > 0 ? null : "No speed advantage: the drifter cannot make headway against the design wind plus the model error.",
  };
}

export interface MarginView {
  /** "0.112 m/s worst-case wind (design b̄ 0.1 m/s)" */
  text: string;
  /** ok: at or above the design b̄; warn: below it; bad: a drifter beaches without wind */
  level: "ok" | "warn" | "bad";
  /** what else the operator must know (below the design, capped, zero), or null */
  note: string | null;
}

/** The measured robustness margin next to the design b̄, in words. */
export function marginView(r: Robustness, designB: number): MarginView {
  const design = `(design b̄ ${v(designB)} m/s)`;
  if (r.beached_without_wind) {
    return { text: `0 m/s worst-case wind ${design}`, level: "bad", note: "Zero margin: a drifter beaches even without wind, below the design b̄." };
  }
  if (r.capped) {
    return {
      text: `at least ${ms(r.upper_m_s)} worst-case wind ${design}`,
      level: r.upper_m_s >= designB ? "ok" : "warn",
      note: `Capped: no drifter beached at the strongest worst-case wind tried (${ms(r.upper_m_s)}); the margin may be larger.`,
    };
  }
  const text = `${ms(r.margin_m_s)} worst-case wind ${design}`;
  const above = r.beached_above_m_s === null ? "" : `; a drifter beached at ${ms(r.beached_above_m_s)}`;
  if (r.margin_m_s < designB) {
    const bracket = r.beached_above_m_s !== null && r.beached_above_m_s >= designB ? ` (the bisection's bracket, to ${r.tolerance_m_s} m/s, contains b̄)` : "";
    return { text, level: "warn", note: `Below the design b̄: a weaker worst-case wind than the policies were designed for beaches a drifter${above}${bracket}.` };
  }
  return { text, level: "ok", note: `No drifter beached up to ${ms(r.margin_m_s)}${above} (${r.rollouts} rollouts, to ${r.tolerance_m_s} m/s).` };
}

/** What a measurement gives back (from the simulation's answer). */
export interface Measured {
  robustness: Robustness;
  design_b_max_m_s: number;
  /** the policies the simulation served, e.g. "main #3, side #4" */
  policies: string;
  /** the fleet it was measured with, in words */
  fleet: string;
}

export type MarginEntry =
  | { state: "measuring"; key: string }
  | { state: "measured"; key: string; result: Measured }
  | { state: "error"; key: string; message: string };

/** What a window's margin depends on: the newest policy of each of its path choices, the
 * window's current and validity and the mission's speeds. null: no such window. */
export function marginKey(window: string, policies: readonly Policy[], mission: DesignValues | undefined, windows: readonly Window[] | undefined): string | null {
  const w = windows?.find((x) => x.name === window);
  if (windows && !w) return null;
  const ids = [...latestPolicies(policies.filter((p) => p.window === window)).values()].map((p) => `${p.path_choice}#${p.id}`).sort();
  const speeds = mission ? [mission.a_max, mission.b_max, mission.a_push, mission.model_error] : null;
  return JSON.stringify([ids, speeds, w ? [w.flow, w.validity] : null]);
}

/** The measured margins of one planner, per window. `keyOf` says what a window's margin
 * depends on now (`marginKey`); `revalidate` drops every margin whose key has changed. A
 * measurement running when its key changes is kept running, and its answer is refused. */
export class MarginStore {
  private entries = new Map<string, MarginEntry>();
  private listeners = new Set<() => void>();

  constructor(private readonly keyOf: (window: string) => string | null) {}

  get(window: string): MarginEntry | undefined {
    return this.entries.get(window);
  }

  /** Whether any window's margin is being measured (one at a time: each is ~8 rollouts). */
  busy(): boolean {
    return [...this.entries.values()].some((e) => e.state === "measuring");
  }

  /** Start measuring a window; false (nothing changes) while another measurement runs. */
  start(window: string): boolean {
    const key = this.keyOf(window);
    if (this.busy() || key === null) return false;
    this.entries.set(window, { state: "measuring", key });
    this.emit();
    return true;
  }

  /** The measurement's answer, kept only if the window's margin still depends on what it was
   * measured from; otherwise the entry says so. */
  finish(window: string, result: Measured): void {
    const e = this.entries.get(window);
    if (!e || e.state !== "measuring") return;
    const now = this.keyOf(window);
    if (now === null) this.entries.delete(window);
    else if (now !== e.key) this.entries.set(window, { state: "error", key: now, message: "The policies or the mission changed while the margin was measured: measure again." });
    else this.entries.set(window, { state: "measured", key: e.key, result });
    this.emit();
  }

  fail(window: string, message: string): void {
    const e = this.entries.get(window);
    if (!e || e.state !== "measuring") return;
    this.entries.set(window, { state: "error", key: e.key, message });
    this.emit();
  }

  /** Drop the margins (and errors) of every window whose key has changed. */
  revalidate(): void {
    let changed = false;
    for (const [window, e] of this.entries) {
      if (e.state === "measuring" || this.keyOf(window) === e.key) continue;
      this.entries.delete(window);
      changed = true;
    }
    if (changed) this.emit();
  }

  /** Call `fn` on every change; returns the unsubscribe function. */
  onChange(fn: () => void): () => void {
    this.listeners.add(fn);
    return () => this.listeners.delete(fn);
  }

  private emit(): void {
    this.listeners.forEach((fn) => fn());
  }
}
