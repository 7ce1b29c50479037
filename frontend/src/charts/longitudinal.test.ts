import { describe, expect, it } from "vitest";
import type { LongitudinalPoint } from "../api/types";
import { longitudinalSeries } from "./longitudinal";

const point = (at: string, task: LongitudinalPoint["task"], f: number | null, amp = 1, unit = "deg"): LongitudinalPoint => ({
  at,
  report_id: 1,
  recording_id: 1,
  session_id: 1,
  task,
  side: null,
  condition: null,
  channel: "gyro_principal",
  peak_frequency_hz: f,
  band_power: 0.01,
  band_power_unit: "(rad/s)²",
  amplitude: amp,
  amplitude_unit: unit,
  tremor_detected: true,
});

describe("longitudinal series", () => {
  it("aligns each task's points on the shared dates", () => {
    const s = longitudinalSeries(
      [
        point("2026-01-02T10:00:00Z", "rest", 5.0),
        point("2026-01-01T10:00:00Z", "postural", 6.0),
        point("2026-01-02T10:00:00Z", "postural", 6.4),
        point("2026-01-03T10:00:00Z", "rest", null),
      ],
      "peak_frequency_hz",
    );
    expect(s.xs).toEqual([Date.parse("2026-01-01T10:00:00Z") / 1000, Date.parse("2026-01-02T10:00:00Z") / 1000]);
    expect(s.tasks).toEqual(["postural", "rest"]);
    expect(s.ys).toEqual([
      [6.0, 6.4],
      [null, 5.0],
    ]);
    expect(s.units).toEqual(["Hz"]);
  });
  it("reports mixed units so the page can say so", () => {
    const s = longitudinalSeries([point("2026-01-01T00:00:00Z", "rest", 5, 2, "deg"), point("2026-01-02T00:00:00Z", "rest", 5, 0.3, "cm")], "amplitude");
    expect(s.units).toEqual(["deg", "cm"]);
  });
  it("averages several reports of one task at one instant, each counted once", () => {
    // three reports (trials, channel selections) of one session: the mean of 4, 5 and 9 is 6;
    // a running average of pairs had shown ((4 + 5) / 2 + 9) / 2 = 6.75
    const at = "2026-01-01T10:00:00Z";
    const s = longitudinalSeries([point(at, "rest", 4.0), point(at, "rest", 5.0), point(at, "rest", 9.0)], "peak_frequency_hz");
    expect(s.ys).toEqual([[6.0]]);
  });
  it("never averages or joins values of different units", () => {
    // the same session reported on its accelerometer (cm) and on an EMG channel alone (mV): one
    // value per unit, in a series of its own, not the mean (0.3 + 2) / 2 = 1.15 of cm and mV
    const s = longitudinalSeries(
      [
        point("2026-01-01T00:00:00Z", "rest", 5, 0.3, "cm"),
        point("2026-01-01T00:00:00Z", "rest", 5, 2.0, "mV"),
        point("2026-02-01T00:00:00Z", "rest", 5, 0.2, "cm"),
      ],
      "amplitude",
    );
    expect(s.tasks).toEqual(["rest", "rest"]);
    expect(s.seriesUnits).toEqual(["cm", "mV"]);
    expect(s.ys).toEqual([
      [0.3, 0.2],
      [2.0, null],
    ]);
  });
});

describe("longitudinalSeries and trial conditions", () => {
  it("keeps a session's baseline and FES trials of one task apart, never their mean", () => {
    // one session: a baseline postural trial at 6 Hz and an FES one at 5 Hz. Before, the trend
    // showed their mean, 5.5 Hz, as the session's one postural point: neither untreated nor treated
    const at = "2026-01-01T10:00:00Z";
    const base = { ...point(at, "postural", 6.0), condition: "baseline" };
    const fes = { ...point(at, "postural", 5.0), condition: "fes" };
    const s = longitudinalSeries([fes, base], "peak_frequency_hz");
    expect(s.tasks).toEqual(["postural", "postural"]);
    expect(s.conditions).toEqual(["baseline", "fes"]);
    expect(s.ys).toEqual([[6.0], [5.0]]);
  });
});
