// A trial whose span another tool changed after its report was made: the session page says the
// report it shows is of the earlier span and makes it again; the patient's trend leaves the old
// one out and says so.

import { expect, test } from "@playwright/test";
import { api, signIn, uploadCsv } from "./helpers";

/** 20 s of a 5 Hz, 0.1 g accelerometer sine at 100 Hz, as TremorLab's CSV reader takes it. */
function sineCsv(): Buffer {
  const rows = ["time_s,acc_x[g],acc_y[g],acc_z[g]"];
  for (let i = 0; i < 2000; i++) {
    const t = i / 100;
    // a little deterministic ripple keeps the spectrum's floor finite
    rows.push(`${t.toFixed(2)},${(0.1 * Math.sin(2 * Math.PI * 5 * t) + 1e-4 * Math.sin(2 * Math.PI * 37.3 * t)).toFixed(6)},${(1e-4 * Math.cos(2 * Math.PI * 23.1 * t)).toFixed(6)},1.000000`);
  }
  return Buffer.from(rows.join("\n") + "\n");
}

test("a trial's report made before its span changed is marked, made again, and left out of the trend", async ({ page }) => {
  await signIn(page);
  const patient = await api<{ id: number }>(page, "POST", "patients", { code: "SPAN-0001" });
  const session = await api<{ id: number }>(page, "POST", "sessions", { patient_id: patient.id });
  const rec = await uploadCsv(page, "wrist.csv", sineCsv(), { session_id: session.id });
  const trial = await api<{ id: number }>(page, "POST", "trials", { session_id: session.id, task: "postural", recording_id: rec.id, start_s: 0, end_s: 19 });
  const old = await api<{ id: number }>(page, "POST", `recordings/${rec.id}/reports`, { trial_id: trial.id });
  await api(page, "PATCH", `trials/${trial.id}`, { start_s: 5, end_s: 15 });

  await page.goto(`/#/sessions/${session.id}`);
  const note = page.getByTestId("superseded");
  await expect(note).toContainText("made before the trial's span changed");
  await page.getByRole("link", { name: /5\.0\d? Hz/ }).first().click();
  await expect(page.getByTestId("report-superseded")).toContainText("it describes 0–19 s of this recording, no longer the trial");
  await expect(page.getByTestId("report-trial")).toContainText("postural"); // its trial, not the span it no longer has
  await expect(page.getByTestId("report-trial")).not.toContainText("of the recording");

  await page.goto(`/#/patients/${patient.id}`);
  await expect(page.getByTestId("trend-superseded")).toHaveText(/One report is not plotted: made for a trial before its span or\s+recording changed, or by an older version of the analysis/);

  await page.goto(`/#/sessions/${session.id}`);
  const made = page.waitForResponse((r) => r.request().method() === "POST" && new URL(r.url()).pathname === `/api/v1/recordings/${rec.id}/reports`);
  await page.getByRole("button", { name: "Make the report again" }).click();
  expect((await made).status()).toBe(201);
  await expect(note).toHaveCount(0);
  const reports = await api<{ items: { id: number; superseded: boolean }[] }>(page, "GET", `reports?trial_id=${trial.id}`);
  expect(reports.items.map((r) => [r.id === old.id, r.superseded])).toEqual([
    [false, false],
    [true, true],
  ]);

  // The new report says which trial and span it describes, and leads back to the session.
  const current = reports.items.find((r) => !r.superseded)!;
  await page.goto(`/#/reports/${current.id}`);
  await expect(page.getByTestId("report-trial")).toContainText(/postural, .*, 5–15 s of the recording/);
  await page.getByTestId("report-trial").getByRole("link", { name: /the session of/ }).click();
  await expect(page.getByRole("heading", { name: /Session of/ })).toBeVisible();
});
