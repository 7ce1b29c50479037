// The report page shows how closely the EMG drives the motion (its coherence table): the HTML
// and PDF reports had it, the page did not.

import { expect, test } from "@playwright/test";
import { api, signIn, uploadCsv } from "./helpers";

/** 20 s at 1 kHz: a 5 Hz tremor on a gyroscope, and an ECR EMG whose envelope follows it. */
function emgCsv(): Buffer {
  const rows = ["time_s,gyro_x[rad/s],emg_ecr[mV]"];
  let seed = 1;
  const noise = () => {
    seed = (seed * 16807) % 2147483647;
    return seed / 2147483647 - 0.5;
  };
  for (let i = 0; i < 20000; i += 1) {
    const t = i / 1000;
    const drive = Math.sin(2 * Math.PI * 5 * t);
    rows.push(`${t.toFixed(3)},${(0.5 * drive).toFixed(5)},${((1 + 0.8 * drive) * noise()).toFixed(5)}`);
  }
  return Buffer.from(`${rows.join("\n")}\n`);
}

test("the report page shows the EMG's coherence with the motion", async ({ page }) => {
  await signIn(page);
  const patient = await api<{ id: number }>(page, "POST", "patients", { code: "EMG-0001" });
  const recording = await uploadCsv(page, "emg.csv", emgCsv(), { patient_id: patient.id });
  const made = await api<{ id: number }>(page, "POST", `recordings/${recording.id}/reports`, {});
  await page.goto(`/#/reports/${made.id}`);
  const table = page.getByTestId("report-coherence");
  await expect(table).toBeVisible();
  const row = table.locator("tbody tr", { hasText: "emg_ecr" }).first();
  await expect(row).toContainText("gyro_x");
  const value = Number(await row.locator("td").nth(3).innerText());
  expect(value).toBeGreaterThan(0.5);
});
