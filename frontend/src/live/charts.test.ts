import { describe, expect, it } from "vitest";
import { labelRows } from "./charts";

describe("marker labels", () => {
  it("go to the first row free over their span, so that none overlaps another", () => {
    // a trial's start and a stop 2 px apart (their labels overlapped), then one far away
    expect(labelRows([[100, 160], [102, 190], [400, 450]])).toEqual([0, 1, 0]);
    // three close together: three rows; a fourth shares the last
    expect(labelRows([[0, 50], [10, 60], [20, 70], [30, 80]])).toEqual([0, 1, 2, 2]);
    // the gap between two labels in a row
    expect(labelRows([[0, 50], [52, 90]], 3, 4)).toEqual([0, 1]);
    expect(labelRows([[0, 50], [54, 90]], 3, 4)).toEqual([0, 0]);
  });
});
