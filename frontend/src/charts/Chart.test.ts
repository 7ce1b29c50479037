import { describe, expect, it } from "vitest";
import { logRange, tickLabel } from "./Chart";

describe("axis tick labels", () => {
  it("keep small values (uPlot's own rounded them to 0)", () => {
    expect([0, 5e-5, 1e-4].map(tickLabel)).toEqual(["0", "5e-5", "1e-4"]);
    expect(tickLabel(0.00025)).toBe("2.5e-4");
    expect(tickLabel(0.005)).toBe("0.005");
    expect(tickLabel(0.25)).toBe("0.25");
    expect(tickLabel(-100)).toBe("-100");
    expect(tickLabel(0.1 + 0.2)).toBe("0.3"); // no float noise
    expect(tickLabel(2.5e6)).toBe("2.5e6");
    expect(tickLabel(null)).toBe("");
  });
});

describe("log axis range", () => {
  it("covers the data in whole decades, at most 12 below its top", () => {
    expect(logRange(2e-6, 1.4)).toEqual([1e-6, 10]);
    // a still accelerometer axis (PSD near 1e-39) beside a tremor at 1.4: 12 decades, not 40
    // (uPlot's log splits over 40 decades froze the report page for 7 s)
    const [lo, hi] = logRange(3.3e-39, 1.4);
    expect(hi).toBe(10);
    expect(Math.round(Math.log10(hi / lo))).toBe(13); // the floor 1.4e-12, down to its decade
    expect(logRange(null, null)).toEqual([1e-12, 1]);
  });
});
