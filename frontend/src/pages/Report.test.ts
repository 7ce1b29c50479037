import { describe, expect, it } from "vitest";
import { frequencyRange, remakeBody, trialSpanText } from "./Report";

describe("the frequency over time's y axis", () => {
  it("is at least 1 Hz wide, so that a steady tremor looks steady", () => {
    const [lo, hi] = frequencyRange(5.196, 5.199);
    expect(hi - lo).toBeCloseTo(1, 9);
    expect(lo).toBeCloseTo(4.6975, 9);
    expect(frequencyRange(6.1, 6.1)).toEqual([5.6, 6.6]);
    expect(frequencyRange(0.2, 0.3)).toEqual([0, 1]); // not below 0 Hz
    const wide = frequencyRange(4, 8);
    expect(wide[0]).toBeCloseTo(3.8, 9);
    expect(wide[1]).toBeCloseTo(8.2, 9);
    expect(frequencyRange(null, null)).toEqual([0, 1]);
  });
});

describe("making an outdated report again", () => {
  it("asks with its parameters: a trial's for the trial, without its span", () => {
    const params = { nperseg: 256, channels: null, start_s: 2, end_s: 30 };
    expect(remakeBody({ params, trial_id: null })).toEqual(params);
    expect(remakeBody({ params, trial_id: 7 })).toEqual({ nperseg: 256, channels: null, trial_id: 7 });
  });
});

describe("a trial's span on its report", () => {
  it("says what was asked and what is covered when it ends after the recording", () => {
    expect(trialSpanText({ start_s: 5, end_s: 50 }, 20)).toBe("5–50 s asked, 5–20 s covered (the recording ends there)");
    expect(trialSpanText({ start_s: 5, end_s: 15 }, 20)).toBe("5–15 s of the recording");
    expect(trialSpanText({ start_s: null, end_s: null }, 20)).toBe("0–the end of the recording");
  });
});
