import { describe, expect, it } from "vitest";
import type { ChannelResult, ReportResult } from "../api/types";
import { markedChannel, spectrumGroups } from "./spectra";

const ch = (name: string, kind: string, extra: Partial<ChannelResult> = {}): ChannelResult => ({
  name,
  unit: kind === "gyro" ? "deg/s" : "g",
  si_unit: kind === "gyro" ? "rad/s" : "m/s²",
  kind,
  peak_frequency_hz: 5,
  peak_power: 1,
  peak_power_unit: kind === "gyro" ? "(rad/s)²" : "(m/s²)²",
  peak_snr_db: 10,
  peak_prominence_db: 3,
  tremor_detected: false,
  half_power_band_hz: [4.8, 5.2],
  damping_ratio: 0.04,
  damping_ratio_corrected: null,
  harmonics_hz: [],
  band_power: 1,
  band_power_unit: "(m/s²)²",
  rms: 1,
  rms_unit: "m/s²",
  amplitude: 1,
  amplitude_unit: "cm",
  ...extra,
});

describe("spectrum groups", () => {
  it("marks the principal axis, else the best detected tremor", () => {
    const a = ch("acc_x", "acc", { peak_snr_db: 20 });
    const b = ch("acc_y", "acc", { peak_snr_db: 15, tremor_detected: true });
    const p = ch("acc_principal", "acc");
    expect(markedChannel([a, b], [p])).toBe(p);
    expect(markedChannel([a, b], [])).toBe(b);
    expect(markedChannel([a], [])).toBe(a);
    expect(markedChannel([ch("x", "acc", { peak_frequency_hz: null })], [])).toBeNull();
    // two wrists: the axis the report names dominant, else the one with the most band power
    // (the first was marked, while the figures above were the other's)
    const left = ch("acc_left_principal", "acc", { band_power: 1 });
    const right = ch("acc_right_principal", "acc", { band_power: 3 });
    expect(markedChannel([a, b], [left, right])).toBe(right);
    expect(markedChannel([a, b], [left, right], "acc_left_principal")).toBe(left);
    expect(markedChannel([a, b], [left, right], "gyro_principal")).toBe(right);
  });

  it("groups by sensor, the dominant one first, and keeps a log axis positive", () => {
    const result = {
      channels: [ch("acc_x", "acc"), ch("gyro_x", "gyro")],
      principal_axes: [ch("gyro_principal", "gyro")],
      dominant: { channel: "gyro_principal" },
      spectra: {
        frequency_hz: [2, 3],
        psd: { acc_x: [1, 0], gyro_x: [1, 2], gyro_principal: [3, 4] },
        psd_unit: { acc_x: "(m/s²)²/Hz", gyro_x: "(rad/s)²/Hz", gyro_principal: "(rad/s)²/Hz" },
      },
    } as unknown as ReportResult;
    const groups = spectrumGroups(result);
    expect(groups.map((g) => g.title)).toEqual(["Gyroscope", "Accelerometer"]);
    expect(groups[0].lines.map((l) => [l.name, l.principal])).toEqual([
      ["gyro_principal", true],
      ["gyro_x", false],
    ]);
    expect(groups[0].unit).toBe("(rad/s)²/Hz");
    expect(groups[0].marked?.name).toBe("gyro_principal");
    expect(groups[1].lines[0].psd).toEqual([1, null]);
  });
});
