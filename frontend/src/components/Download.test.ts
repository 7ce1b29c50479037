// @vitest-environment jsdom
import { describe, expect, it, vi } from "vitest";
import { dispositionName, download } from "./Download";

describe("downloads", () => {
  it("reads the server's file name, RFC 6266's filename* first", () => {
    expect(dispositionName('attachment; filename="r-3.edf"')).toBe("r-3.edf");
    expect(dispositionName("attachment; filename=r-3.csv")).toBe("r-3.csv");
    expect(dispositionName("attachment; filename=\"x.pdf\"; filename*=UTF-8''%C3%A9t%C3%A9.pdf")).toBe("été.pdf");
    expect(dispositionName(null)).toBeNull();
  });

  it("gives the server's sentence for a refused download and saves nothing", async () => {
    const refused = vi.fn(
      async () =>
        new Response(JSON.stringify({ detail: "EDF cannot store 99.81871 Hz: resample the recording first" }), {
          status: 422,
          headers: { "content-type": "application/json" },
        }),
    );
    const click = vi.spyOn(HTMLAnchorElement.prototype, "click").mockImplementation(() => undefined);
    try {
      expect(await download("/api/v1/recordings/5.edf", "recording-5.edf", refused as unknown as typeof fetch)).toBe(
        "EDF cannot store 99.81871 Hz: resample the recording first",
      );
      expect(click).not.toHaveBeenCalled();
      // a good answer is saved under the server's name
      globalThis.URL.createObjectURL = vi.fn(() => "blob:x");
      globalThis.URL.revokeObjectURL = vi.fn();
      const ok = vi.fn(async () => new Response("a,b\n", { status: 200, headers: { "content-disposition": 'attachment; filename="rec.csv"' } }));
      let saved = "";
      click.mockImplementation(function (this: HTMLAnchorElement) {
        saved = this.download;
      });
      expect(await download("/api/v1/recordings/5.csv", "fallback.csv", ok as unknown as typeof fetch)).toBeNull();
      expect(saved).toBe("rec.csv");
    } finally {
      click.mockRestore();
    }
  });
});
