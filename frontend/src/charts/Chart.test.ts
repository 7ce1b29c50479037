import { describe, expect, it } from "vitest";
import { tickLabel } from "./Chart";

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
