import { describe, expect, it } from "vitest";
import { band, bytes, duration, hz, num, pct } from "./format";

describe("format", () => {
  it("shows missing values as an en dash", () => {
    for (const f of [num, hz, pct, duration, bytes]) expect(f(null)).toBe("–");
    expect(band([null, null])).toBe("–");
    expect(band([6.2, null])).toBe("above 6.20 Hz");
    expect(band([null, 4.7])).toBe("below 4.70 Hz");
  });
  it("formats numbers with units", () => {
    expect(num(6.6123, 3)).toBe("6.61");
    expect(num(0.00012, 3)).toBe("1.20e-4");
    expect(hz(6.6049)).toBe("6.60 Hz");
    expect(pct(0.028)).toBe("2.8%");
    expect(band([6.2, 7.0])).toBe("6.20–7.00 Hz");
    expect(duration(3725)).toBe("1:02:05");
    expect(duration(65)).toBe("1:05");
    expect(bytes(4_089_036)).toBe("3.9 MiB");
    expect(bytes(512)).toBe("512 bytes");
  });
});

describe("sentences and units", () => {
  it("shows a server sentence as a sentence", async () => {
    const { sentence, withUnit } = await import("./format");
    expect(sentence("wrong username or password")).toBe("Wrong username or password.");
    expect(sentence("the session has expired: sign in again")).toBe("The session has expired: sign in again.");
    expect(sentence("Done.")).toBe("Done.");
    // a name first stays as the server wrote it (before: "Inf.csv", "Empty.csv")
    expect(sentence("inf.csv could not be read")).toBe("inf.csv could not be read.");
    expect(sentence("empty.csv is empty")).toBe("empty.csv is empty.");
    expect(sentence("gyro_x has 3 NaN samples")).toBe("gyro_x has 3 NaN samples.");
    expect(sentence("another TremorLab server is running")).toBe("Another TremorLab server is running.");
    expect(sentence("")).toBe("");
    expect(withUnit(2.4133, "deg")).toBe("2.41 deg");
    expect(withUnit(null, "deg")).toBe("–");
  });
});
