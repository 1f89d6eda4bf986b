import { describe, expect, it } from "vitest";
import { describeAlert, openAlerts } from "./alerts";
import type { FleetEvent } from "./model";

const ev = (id: number, kind: string, t: string, detail: Record<string, unknown> = {}, acknowledgedAt: string | null = null): FleetEvent => ({ id, drifterId: 1, kind, t, detail, acknowledgedAt });

describe("alerts", () => {
  it("lists open alert kinds only, most urgent first, newest first", () => {
    const events = [
      ev(1, "stale", "2026-12-16T12:00:00Z"),
      ev(2, "beached", "2026-12-16T11:00:00Z"),
      ev(3, "danger", "2026-12-16T12:30:00Z"),
      ev(4, "policy_mismatch", "2026-12-16T12:10:00Z"),
      ev(5, "policy_mismatch", "2026-12-16T12:20:00Z"),
      ev(6, "beached", "2026-12-16T12:40:00Z", {}, "2026-12-16T12:41:00Z"),
      ev(7, "target", "2026-12-16T12:40:00Z"),
    ];
    expect(openAlerts(events).map((e) => e.id)).toEqual([2, 5, 4, 1]);
  });

  it("says what happened in words", () => {
    expect(describeAlert(ev(1, "policy_mismatch", "t", { reported: "0000000000ffff", served: "9a8b7c6d5e4f3a2b", window: "ebb" }))).toBe(
      "Runs policy 0000000000, the manifest serves 9a8b7c6d5e (window ebb).",
    );
    expect(describeAlert(ev(1, "stale", "t", { age_s: 720, stale_after_s: 600 }))).toBe("No fix for 12 min.");
    expect(describeAlert(ev(1, "mode_disagreement", "t", { reported: "drift", expected: "actuate" }))).toBe("Reports drift, the reference controller says actuate.");
    expect(describeAlert(ev(1, "beached", "t", { window: "flood" }))).toBe("Ashore: retrieval needed (window flood).");
    expect(describeAlert(ev(1, "wrong_branch", "t"))).toBe("In a branch it was not assigned to.");
  });
});
