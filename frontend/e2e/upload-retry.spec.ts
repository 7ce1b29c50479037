// A stored upload whose report failed: the report is asked again for the stored recording.
// Before, the page offered only "Upload and report" again, which stored a second copy.

import { expect, test } from "@playwright/test";
import { api, signIn } from "./helpers";

function sineCsv(): Buffer {
  const rows = ["time_s,acc_x[g]"];
  for (let i = 0; i < 2000; i++) {
    const t = i / 100;
    rows.push(`${t.toFixed(2)},${(0.1 * Math.sin(2 * Math.PI * 5 * t) + 1e-4 * Math.cos(7 * i)).toFixed(6)}`);
  }
  return Buffer.from(rows.join("\n") + "\n");
}

test("a report that failed after its upload is made again without storing the file twice", async ({ page }) => {
  await signIn(page);
  const before = await api<{ total: number }>(page, "GET", "recordings");
  let refused = 0;
  await page.route(
    (url) => /\/api\/v1\/recordings\/\d+\/reports$/.test(url.pathname),
    async (route) => {
      if (route.request().method() === "POST" && refused === 0) {
        refused += 1; // the first report request fails (a worker gone, the database busy)
        await route.fulfill({ status: 503, contentType: "application/json", body: JSON.stringify({ detail: "the database is unavailable at the moment" }) });
        return;
      }
      await route.continue();
    },
  );
  await page.goto("/#/upload");
  await page.getByLabel("Choose a file").setInputFiles({ name: "retry.csv", mimeType: "text/csv", buffer: sineCsv() });
  await page.getByRole("button", { name: "Upload and report" }).click();
  await expect(page.getByRole("alert")).toContainText("The recording was stored, but its report could not be made");
  await expect(page.getByRole("button", { name: "Upload and report" })).toHaveCount(0);
  await page.getByRole("button", { name: "Make the report again" }).click();
  await expect(page).toHaveURL(/#\/reports\/\d+$/);
  const after = await api<{ total: number }>(page, "GET", "recordings");
  expect(after.total).toBe(before.total + 1); // one copy
  expect(refused).toBe(1);
});

test("a sampling rate that does not read is said in the page's words, and nothing is sent", async ({ page }) => {
  await signIn(page);
  const sent: string[] = [];
  page.on("request", (r) => {
    if (r.method() === "POST" && new URL(r.url()).pathname === "/api/v1/recordings") sent.push(r.url());
  });
  await page.goto("/#/upload");
  await page.getByLabel("Choose a file").setInputFiles({ name: "no-time.csv", mimeType: "text/csv", buffer: Buffer.from("acc_x[g]\n0.1\n0.2\n") });
  await page.getByLabel("Sampling rate (Hz)").fill("100 Hz");
  await page.getByRole("button", { name: "Upload and report" }).click();
  await expect(page.getByRole("alert")).toHaveText(/^The sampling rate must be a number of hertz \(100, not “100 Hz”\)/);
  expect(sent).toEqual([]);
});
