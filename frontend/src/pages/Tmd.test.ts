import { describe, expect, it } from "vitest";
import { tmdRequest } from "./Tmd";

const form = { body_mass_kg: "", height_m: "", n: "3", mass_ratio_pct: "2", segment: "palm" as const, position_pct: "45" };

describe("the TMD form", () => {
  it("accepts the model's own ranges, as the API and the CLI do", () => {
    // before, it refused over 250 kg, 2.3 m, 8 TMDs or 10% of the arm, which the model accepts
    const edge = tmdRequest({ ...form, body_mass_kg: "300", height_m: "2.5", n: "10", mass_ratio_pct: "20", position_pct: "100" });
    expect(edge).toEqual({ body_mass_kg: 300, height_m: 2.5, n: 10, mass_ratio: 0.2, segment: "palm", position: 1 });
    expect(tmdRequest({ ...form, body_mass_kg: "20", height_m: "1.0" })).toMatchObject({ body_mass_kg: 20, height_m: 1 });
  });

  it("says in one sentence what is out of range", () => {
    expect(tmdRequest({ ...form, body_mass_kg: "301" })).toBe("Body mass must be between 20 and 300 kg.");
    expect(tmdRequest({ ...form, height_m: "0.9" })).toBe("Height must be between 1.0 and 2.5 m.");
    expect(tmdRequest({ ...form, n: "11" })).toBe("The number of TMDs must be a whole number from 1 to 10.");
    expect(tmdRequest({ ...form, mass_ratio_pct: "21" })).toBe("The mass ratio must be more than 0% and at most 20% of the arm.");
    expect(tmdRequest({ ...form, position_pct: "0" })).toBe("The position must be more than 0% and at most 100% of the segment's length.");
  });
});
