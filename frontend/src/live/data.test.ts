import { describe, expect, it } from "vitest";
import { clinicalUnit, gapsIn, LiveData, lowerBound, yRange } from "./data";
import { update } from "./fixtures";

describe("clinical amplitude", () => {
  it("turns an angular rate into an angle and an acceleration into a displacement", () => {
    // |ω| = 2π f A_rad: a 5 Hz tremor of 2° has a rate amplitude 2π·5·(2π/180) rad/s.
    const gyro = clinicalUnit("rad/s");
    const rate = 2 * Math.PI * 5 * ((2 * Math.PI) / 180);
    expect(gyro.unit).toBe("deg");
    expect(gyro.convert(rate, 5)).toBeCloseTo(2, 9);
    // |a| = (2π f)² x: 1 cm at 6 Hz.
    const acc = clinicalUnit("m/s²");
    expect(acc.unit).toBe("cm");
    expect(acc.convert((2 * Math.PI * 6) ** 2 * 0.01, 6)).toBeCloseTo(1, 9);
    expect(acc.convert(1, 0)).toBeNaN();
    expect(clinicalUnit("mV").convert(3, 5)).toBe(3);
  });
});

describe("LiveData", () => {
  it("keeps every point of every update in order", () => {
    const d = new LiveData(100, "rad/s");
    d.push(update(1, [0.0, 0.01, 0.02]), 10);
    d.push(update(2, [0.03, 0.04]), 43);
    expect(Array.from(d.t.view())).toEqual([0, 0.01, 0.02, 0.03, 0.04]);
    expect(d.series.frequency_hz.view().length).toBe(5);
    // rad/s is shown in deg/s
    expect(d.series.raw.view()[1]).toBeCloseTo((Math.sin(0.01) * 180) / Math.PI, 12);
    expect(d.clinical.signalUnit).toBe("deg/s");
    expect(d.points).toBe(5);
    expect(d.version).toBe(2);
    expect(d.lastArrivalMs).toBe(43);
  });
  it("keeps nulls as gaps (NaN) and restarts when time goes back", () => {
    const d = new LiveData(100, "rad/s");
    d.push(update(1, [1, 2], { frequency_hz: [null as unknown as number, 5] }), 0);
    expect(d.series.frequency_hz.view()[0]).toBeNaN();
    d.push(update(2, [0.5]), 1);
    expect(Array.from(d.t.view())).toEqual([0.5]);
  });
  it("scrolls the x range with wall time between updates, at most 100 ms ahead", () => {
    const d = new LiveData(100);
    expect(d.xRange(0, 10)).toEqual([0, 10]);
    d.push(update(1, [20]), 1000);
    expect(d.xRange(1000, 10)).toEqual([10, 20]);
    expect(d.xRange(1050, 10)).toEqual([10.05, 20.05].map((x) => expect.closeTo(x, 9)));
    expect(d.xRange(5000, 10)).toEqual([10.1, 20.1].map((x) => expect.closeTo(x, 9)));
  });
  it("sizes its rings for a window of a stream", () => {
    expect(LiveData.capacityFor(30, 100)).toBe(3300);
    expect(LiveData.capacityFor(30, 5000, 30)).toBe(49500); // decimated to 50 points per update
  });
});

describe("yRange", () => {
  it("pads, widens to the minimum span and steps in half-decades", () => {
    expect(yRange([0.2, 0.8], 0, 2, 0.1)).toEqual([0.15, 0.85]);
    expect(yRange([5, 5], 0, 2, 1)).toEqual([4, 6]);
    expect(yRange([0, 3], 0, 2, 1, true)).toEqual([0, 3.5]);
    expect(yRange([Number.NaN], 0, 1, 2, true)).toEqual([0, 2]);
  });
});

describe("lowerBound", () => {
  it("finds the first index at or after x", () => {
    const xs = [0, 1, 2, 3];
    expect(lowerBound(xs, -1)).toBe(0);
    expect(lowerBound(xs, 1.5)).toBe(2);
    expect(lowerBound(xs, 3)).toBe(3);
    expect(lowerBound(xs, 9)).toBe(4);
  });
});

describe("gaps in a live line", () => {
  it("break it across an outage (no points) and around missing values, and nowhere else", () => {
    const t = [0, 0.01, 0.02, 5.3, 5.31, 5.32, 5.33, 5.34];
    const y = [1, 2, 3, 4, Number.NaN, Number.NaN, 7, 8];
    expect(gapsIn(t, y, 0, t.length)).toEqual([[0.02, 5.33]]); // one break: the outage, then the missing samples
    expect(gapsIn([0, 0.01, 0.02], [1, 2, 3], 0, 3)).toEqual([]);
    expect(gapsIn([0, 0.01, 0.02, 0.03], [Number.NaN, 1, Number.NaN, 2], 0, 4)).toEqual([[0.01, 0.03]]);
    expect(gapsIn([0, 1, 2], [1, 2, 3], 1, 3)).toEqual([[1, 2]]); // only inside [from, to)
  });
});
