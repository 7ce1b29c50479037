import { describe, expect, it } from "vitest";
import { dateScale, timeRange, valueRange } from "./Patient";

describe("longitudinal axes", () => {
  it("show one report a fortnight either side and values from zero", () => {
    expect(timeRange(1000, 1000)).toEqual([1000 - 14 * 86400, 1000 + 14 * 86400]);
    const year = 365 * 86400;
    expect(timeRange(0, 10 * year)).toEqual([-0.5 * year, 10.5 * year]);
    expect(valueRange(0.0726, 0.0726)[0]).toBe(0);
    expect(valueRange(0.0726, 0.0726)[1]).toBeCloseTo(0.0835, 4);
    expect(valueRange(0, 0)).toEqual([0, 1]);
    expect(valueRange(-2, 3)[0]).toBe(-2);
  });
  it("take the dates from the points, not from uPlot's range for one date (1000 days wide)", () => {
    const day = 86400;
    const at = Date.parse("2026-12-24T06:01:00Z") / 1000;
    // what uPlot passes for a single x on a time scale: min, min + 86400 / 1e-3
    const [lo, hi] = dateScale([at]).range();
    expect(lo).toBe(at - 14 * day);
    expect(hi).toBe(at + 14 * day);
    expect(dateScale([at, at + 30 * day]).range()).toEqual(timeRange(at, at + 30 * day));
  });
});
