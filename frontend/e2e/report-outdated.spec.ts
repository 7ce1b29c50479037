// A report stored by an older version of the analysis (as a TremorLab before 2026-12-24 left
// it: no analysis_version): its page says so, and "Make it again" makes the report anew, with
// its parameters, and opens it.

import { execFileSync } from "node:child_process";
import { join } from "node:path";
import { expect, test } from "@playwright/test";
import { api, signIn, uploadCsv } from "./helpers";

function tremorCsv(): Buffer {
  const rows = ["time_s,gyro_x[deg/s]"];
  for (let i = 0; i < 2000; i += 1) rows.push(`${(i / 100).toFixed(2)},${(40 * Math.sin((2 * Math.PI * 5 * i) / 100)).toFixed(4)}`);
  return Buffer.from(`${rows.join("\n")}\n`);
}

test("an outdated report is said, and made again", async ({ page }) => {
  await signIn(page);
  const patient = await api<{ id: number }>(page, "POST", "patients", { code: "OLD-0001" });
  const recording = await uploadCsv(page, "old.csv", tremorCsv(), { patient_id: patient.id });
  const made = await api<{ id: number }>(page, "POST", `recordings/${recording.id}/reports`, { nperseg: 128 });
  // as an older TremorLab stored it: no analysis_version, the key without it
  const db = join(process.env.E2E_DATA_DIR!, "tremorlab.db");
  const sql = [
    "import json, sqlite3, sys",
    "c = sqlite3.connect(sys.argv[1])",
    "r = json.loads(c.execute('select result from reports where id = ?', (int(sys.argv[2]),)).fetchone()[0])",
    "r.pop('analysis_version')",
    "c.execute(\"update reports set result = ?, cache_key = 'old', params_hash = 'old' where id = ?\", (json.dumps(r), int(sys.argv[2])))",
    "c.commit()",
  ].join("\n");
  execFileSync(process.env.E2E_PYTHON ?? "python3", ["-c", sql, db, String(made.id)]);

  // marked in the patient's list too
  await page.goto(`/#/patients/${patient.id}`);
  await expect(page.getByTestId("report-outdated-mark")).toHaveText("(an older analysis)");
  await page.goto(`/#/reports/${made.id}`);
  await expect(page.getByTestId("report-outdated")).toContainText("older version of TremorLab's analysis (version 1)");
  await page.getByRole("button", { name: "Make it again" }).click();
  await expect(page).not.toHaveURL(new RegExp(`#/reports/${made.id}$`));
  await expect(page.getByTestId("report-peak")).toBeVisible();
  await expect(page.getByTestId("report-outdated")).toHaveCount(0);
  const again = Number(new URL(page.url()).hash.split("/").pop());
  const fresh = await api<{ params: { nperseg: number }; outdated: boolean }>(page, "GET", `reports/${again}`);
  expect(fresh.outdated).toBe(false);
  expect(fresh.params.nperseg).toBe(128); // its parameters, kept
});
