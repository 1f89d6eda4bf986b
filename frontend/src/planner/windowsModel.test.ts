import { describe, expect, it } from "vitest";
import { describeFlow, describeValidity } from "./windowsModel";

describe("window descriptions", () => {
  it("reads validity as UTC times or phase degrees", () => {
    expect(describeValidity({ validity: { kind: "time_of_day", start: 57600, end: 0 } })).toBe("16:00–00:00 UTC");
    expect(describeValidity({ validity: { kind: "tidal_phase", start: 90, end: 180 } })).toBe("tidal phase 90°–180°");
  });
  it("summarises synthetic and file currents", () => {
    expect(describeFlow({ kind: "synthetic", discharge: 360, tidal_amplitude: 120, phase: 0.2, depth: 4 })).toBe("synthetic: Q 360 m³/s ± 120, phase 0.2, depth 4 m");
    expect(describeFlow({ kind: "synthetic", discharge: 360, tidal_amplitude: 0, phase: 0, depth: 4 })).toBe("synthetic: Q 360 m³/s, phase 0, depth 4 m");
    expect(describeFlow({ kind: "file", flow_file_id: 3, time: null }, [{ id: 3, filename: "adcp.csv" }])).toBe("file: adcp.csv");
    expect(describeFlow({ kind: "file", flow_file_id: 7, time: "2026-01-01T00:00" })).toBe("file: #7 at 2026-01-01T00:00");
  });
});
