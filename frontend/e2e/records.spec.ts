// The pages that need only the REST API: patients, upload, report, TMD, the 3D arm with TMDs.

import { readFileSync } from "node:fs";
import { expect, test } from "@playwright/test";
import { armReady, paradigmaZip, SCREENSHOTS, shoot, signIn } from "./helpers";

test.describe.configure({ mode: "serial" });

test("patients, upload of the ParaDigMa recording, its report and a TMD recommendation", async ({ page }, info) => {
  test.setTimeout(120_000);
  await signIn(page);

  // A new patient with a body mass and height (the TMD page takes them from here).
  await page.getByRole("button", { name: "New patient" }).click();
  await page.getByLabel("Code (pseudonym)").fill("PPP-0001");
  await page.getByLabel("Year of birth").fill("1956");
  await page.getByLabel("Sex", { exact: true }).selectOption("male");
  await page.getByLabel("Body mass (kg)").fill("78");
  await page.getByLabel("Height (m)").fill("1.76");
  await page.getByLabel("Diagnosis").fill("Parkinson's disease");
  await page.getByRole("button", { name: "Save patient" }).click();
  await expect(page.getByRole("heading", { name: "Patient PPP-0001" })).toBeVisible();
  await expect(page.getByText("No reports yet")).toBeVisible();

  // A file the server cannot read: its validation sentence is shown.
  await page.getByRole("link", { name: "Upload a recording" }).click();
  await expect(page.getByLabel("Patient")).toHaveValue(/\d+/);
  await page.getByLabel("Choose a file").setInputFiles({ name: "notes.csv", mimeType: "text/csv", buffer: Buffer.from("this,is\nnot,a recording\n") });
  await page.getByRole("button", { name: "Upload and report" }).click();
  const refusal = page.getByRole("alert");
  await expect(refusal).toBeVisible();
  await expect(refusal).not.toHaveText(/^$/);
  const sentence = await refusal.innerText();
  expect(sentence).not.toMatch(/Traceback|Internal Server Error|422/);
  await shoot(page, "upload-refused");

  // The ParaDigMa recording (TSDF, as a .zip), dropped on the drop zone (a real drop event
  // with the file), uploaded over a throttled link so that the progress bar shows its steps.
  const zip = paradigmaZip(info);
  const bytes = readFileSync(zip).toString("base64");
  const transfer = await page.evaluateHandle((b64) => {
    const raw = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
    const dt = new DataTransfer();
    dt.items.add(new File([raw], "paradigma_imu.zip", { type: "application/zip" }));
    return dt;
  }, bytes);
  await page.getByTestId("dropzone").dispatchEvent("dragover", { dataTransfer: transfer });
  await page.getByTestId("dropzone").dispatchEvent("drop", { dataTransfer: transfer });
  await expect(page.getByText("paradigma_imu.zip")).toBeVisible();
  const cdp = await page.context().newCDPSession(page);
  await cdp.send("Network.emulateNetworkConditions", { offline: false, latency: 0, downloadThroughput: -1, uploadThroughput: 800_000 }); // bytes/s
  await page.getByRole("button", { name: "Upload and report" }).click();
  const progress = page.getByText(/of \d+(\.\d)? MiB \((\d+)%\)/);
  await expect(progress).toBeVisible();
  await expect.poll(async () => Number(/\((\d+)%\)/.exec((await progress.innerText().catch(() => "")) || "")?.[1] ?? -1)).toBeGreaterThan(0);
  await shoot(page, "upload-progress");
  await cdp.send("Network.emulateNetworkConditions", { offline: false, latency: 0, downloadThroughput: -1, uploadThroughput: -1 });
  await expect(page.getByRole("heading", { name: /Tremor report \d+/ })).toBeVisible({ timeout: 60_000 });
  // Its dominant tremor: the gyroscope's principal axis at about 3.4 Hz (tests/reports check the number).
  await expect(page.getByTestId("report-peak")).toContainText("3.39");
  await expect(page.getByText("gyro_principal").first()).toBeVisible();
  await expect(page.getByRole("cell", { name: /\(rad\/s\)²/ }).first()).toBeVisible();
  await expect(page.getByRole("link", { name: "Report (PDF)" })).toHaveAttribute("href", /\.pdf$/);
  await expect(page.getByRole("link", { name: "Recording (EDF+)" })).toHaveAttribute("href", /\.edf$/);
  await expect(page.getByRole("img", { name: /Gyroscope power spectral density; peak of gyro_principal at 3\.39 Hz/ })).toBeVisible();
  await shoot(page, "report");
  const reportUrl = page.url();

  // The PDF download answers a PDF.
  const pdf = await page.request.get((await page.getByRole("link", { name: "Report (PDF)" }).getAttribute("href"))!);
  expect(pdf.headers()["content-type"]).toContain("application/pdf");
  // EDF cannot hold this recording's 99.82 Hz: the server's sentence is on the page (a plain
  // link saved it as a file "true.json" and showed nothing)
  await page.getByRole("link", { name: "Recording (EDF+)" }).click();
  await expect(page.getByTestId("download-error")).toContainText("EDF cannot");
  // a download that works is saved under the server's name
  const saved = page.waitForEvent("download");
  await page.getByRole("link", { name: "Recording (CSV)" }).click();
  expect((await saved).suggestedFilename()).toMatch(/\.csv$/);
  await expect(page.getByTestId("download-error")).toHaveCount(0);

  // TMD: the build comes from the patient; the recommendation has one row per TMD.
  await page.getByRole("link", { name: "TMD recommendation" }).click();
  await expect(page.getByLabel("Body mass (kg)")).toHaveValue("78");
  await expect(page.getByLabel("Height (m)")).toHaveValue("1.76");
  await page.getByLabel("Number of TMDs").fill("3");
  await page.getByRole("button", { name: "Recommend TMDs" }).click();
  const table = page.getByTestId("tmd-table");
  await expect(table).toBeVisible({ timeout: 60_000 });
  await expect(table.locator("tbody tr")).toHaveCount(3);
  await expect(page.getByTestId("tmd-reduction")).toContainText("%");
  await expect(page.getByRole("img", { name: /Wrist response before and after the TMDs/ })).toBeVisible();
  const frame = page.getByTestId("arm-frame");
  await expect(frame).toBeVisible();
  await expect(page.getByText("3 TMDs,")).toBeVisible();
  await armReady(page);
  await frame.screenshot({ path: `${SCREENSHOTS}/tmd-3d-arm.png` });
  await shoot(page, "tmd");

  // The patient's page now has the longitudinal plots.
  await page.goto(reportUrl);
  await page.getByRole("link", { name: "Patient PPP-0001" }).click();
  await expect(page.getByRole("img", { name: /Peak frequency per task over time/ })).toBeVisible();
  await shoot(page, "patient");
  await page.getByRole("link", { name: "Patients" }).first().click();
  await page.getByLabel("Search by code").fill("PPP");
  await expect(page.getByRole("link", { name: "PPP-0001" })).toBeVisible();
  await shoot(page, "patients");
});
