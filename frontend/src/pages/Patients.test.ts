import { describe, expect, it } from "vitest";
import { type PatientForm, patientBody } from "./Patients";

const form = (over: Partial<PatientForm> = {}): PatientForm => ({
  code: "PD-0042",
  year_of_birth: "",
  sex: "unknown",
  body_mass_kg: "",
  height_m: "",
  dominant_hand: "unknown",
  diagnosis: "",
  ...over,
});

describe("a new patient's form", () => {
  it("sends the numbers it reads, a decimal comma too, and null for an empty field", () => {
    expect(patientBody(form({ year_of_birth: "1956", body_mass_kg: "72,5", height_m: " 1.74 " }))).toMatchObject({
      code: "PD-0042",
      year_of_birth: 1956,
      body_mass_kg: 72.5,
      height_m: 1.74,
      diagnosis: null,
    });
    expect(patientBody(form())).toMatchObject({ year_of_birth: null, body_mass_kg: null, height_m: null });
  });
  it("names the field that does not read instead of saving the patient without it", () => {
    expect(patientBody(form({ body_mass_kg: "72 kg" }))).toMatch(/^The body mass must be in kilograms/);
    expect(patientBody(form({ height_m: "175" }))).toMatch(/1\.75, not 175/);
    expect(patientBody(form({ year_of_birth: "3000" }))).toMatch(/^The year of birth/);
    expect(patientBody(form({ year_of_birth: "56.5" }))).toMatch(/^The year of birth/);
    expect(patientBody(form({ code: "bad code!" }))).toMatch(/^The code takes letters/);
    expect(patientBody(form({ code: "-0042" }))).toMatch(/^The code/);
    expect(patientBody(form({ code: "P".repeat(65) }))).toMatch(/^The code/);
    expect(typeof patientBody(form({ code: "P".repeat(64) }))).toBe("object");
  });
});
