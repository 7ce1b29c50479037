// A live session with the virtual patient and its emulated stimulator, through the real server:
// the data check, the charts moving, the frequency settling near the simulated one, the 3D arm
// moving, the e-stop from the keyboard (with focus in the 3D view), stop, and the trial's report.

import { expect, type Locator, type Page, test } from "@playwright/test";
import { api, armReady, SCREENSHOTS, shoot, signIn } from "./helpers";

const SIMULATED_HZ = 6;

async function changes(target: Locator, waitMs = 600): Promise<boolean> {
  const a = await target.screenshot();
  await target.page().waitForTimeout(waitMs);
  const b = await target.screenshot();
  return !a.equals(b);
}

/** The number of a figure ("Frequency\n6.02Hz" -> 6.02). */
function figure(text: string): number {
  const m = /-?\d+(\.\d+)?/.exec(text);
  return m ? Number(m[0]) : Number.NaN;
}

async function diagnostics(page: Page) {
  return page.evaluate(() => {
    const d = window.__tremorlabLive;
    return d ? { received: d.received, points: d.points, draws: d.draws, fps: d.fps, state: d.state } : null;
  });
}

test("virtual patient: data check, live charts, e-stop from the keyboard, stop and report", async ({ page }) => {
  test.setTimeout(150_000);
  await signIn(page);
  const patient = await api<{ id: number }>(page, "POST", "patients", { code: "LIVE-0001", body_mass_kg: 70, height_m: 1.7 });

  // New session: the virtual patient with a 6 Hz tremor and an emulated stimulator.
  await page.goto(`/#/live/new?patient=${patient.id}`);
  await expect(page.getByLabel("Patient", { exact: true })).toHaveValue(String(patient.id));
  await page.getByLabel("Virtual patient (a simulated wrist with tremor, for training and tests)").check();
  await page.getByLabel("Simulated tremor (Hz)").fill(String(SIMULATED_HZ));
  await page.getByLabel(/Closed-loop FES available/).check();
  await expect(page.getByLabel("Flexor current (mA)")).toHaveValue("20");
  // the stimulation frequency asked for; the status says what the stimulator's timing gives
  await page.getByLabel("Stimulation frequency (Hz)").fill("33");
  await shoot(page, "new-session");
  await page.getByRole("button", { name: "Connect and check the data" }).click();

  // The data check passes before recording can start.
  await expect(page.getByRole("heading", { name: "Checking the data" })).toBeVisible();
  await expect(page.getByTestId("flow-check")).toContainText("Data flow:", { timeout: 30_000 });
  await expect(page.getByRole("button", { name: "Start recording" })).toBeEnabled();
  await shoot(page, "data-check");
  await page.getByRole("button", { name: "Start recording" }).click();

  // The live page: recording, the stream flowing into the charts; a baseline trial at once.
  await expect(page.getByTestId("live-state")).toHaveText("● recording");
  await page.getByLabel("Condition").fill("baseline");
  await page.getByRole("button", { name: "Start trial" }).click();
  await expect(page.getByText(/trial 1/)).toBeVisible();
  await expect.poll(async () => (await diagnostics(page))?.points ?? 0, { timeout: 20_000 }).toBeGreaterThan(200);
  const before = (await diagnostics(page))!;
  await page.waitForTimeout(1000);
  const after = (await diagnostics(page))!;
  expect(after.received).toBeGreaterThan(before.received + 15); // ~30 updates a second
  expect(after.draws).toBeGreaterThan(before.draws + 15);
  expect(await changes(page.getByTestId("chart-signal"))).toBe(true);
  expect(await changes(page.getByTestId("chart-frequency"))).toBe(true);

  // The tracked frequency settles near the simulated one.
  await expect
    .poll(async () => figure(await page.getByTestId("fig-frequency").innerText()), {
      timeout: 45_000,
      message: "the tracked frequency should settle near the virtual patient's 6 Hz",
    })
    .toBeGreaterThan(SIMULATED_HZ - 0.5);
  const f = figure(await page.getByTestId("fig-frequency").innerText());
  expect(Math.abs(f - SIMULATED_HZ)).toBeLessThan(0.5);
  await page.waitForTimeout(1500); // the baseline trial long enough for its report (> 5.1 s)

  // FES on (the stimulator arms) for a second trial, compared with the baseline at the stop.
  await page.getByRole("button", { name: "Enable FES" }).click();
  await expect(page.getByTestId("fes-state")).toHaveText("armed");
  await expect(page.getByTestId("fes-frequency")).toHaveText("33 Hz asked; the stimulator gives 32.79 Hz.");
  await page.getByLabel("Condition").fill("fes");
  await page.getByRole("button", { name: "Next trial" }).click();
  await expect(page.getByText(/trial 2/)).toBeVisible();

  // The 3D arm follows the session: its wrist moves. (Without a GPU the live page starts with
  // the 3D view paused, to keep the charts smooth; this machine has none, so show it.)
  const show = page.getByRole("button", { name: "Show the 3D arm" });
  if (await show.count()) await show.click();
  await armReady(page);
  await expect(page.getByText("Live", { exact: true })).toBeVisible({ timeout: 15_000 }); // the scene's status
  const canvas = page.getByTestId("arm-frame").contentFrame().locator("canvas").first();
  // polled: on a loaded machine the scene draws a few frames a second, and with FES on the
  // tremor is small (a CI run saw two frames alike 400 ms apart, once)
  await expect.poll(() => changes(canvas, 800), { timeout: 20_000 }).toBe(true);
  await page.getByTestId("arm-frame").screenshot({ path: `${SCREENSHOTS}/live-3d-arm.png` });
  await page.evaluate(() => window.scrollTo(0, 0));
  await page.screenshot({ path: `${SCREENSHOTS}/live-viewport-1280x800.png` });

  // E-stop from the keyboard, with the keyboard focus first taken into the 3D view.
  await page.getByTestId("arm-frame").click({ position: { x: 40, y: 200 } });
  expect(await page.evaluate(() => document.activeElement?.tagName)).not.toBe("IFRAME"); // focus came back
  // The e-stop goes to the stop listener (its own port: across origins, with the session
  // cookie and the CSRF token) as well as to the main port; the listener must take it.
  const viaListener = page.waitForResponse(
    (r) => new URL(r.url()).port === process.env.E2E_STOP_PORT && r.request().method() === "POST",
  );
  await page.keyboard.press("Escape");
  expect((await viaListener).status()).toBe(200);
  await expect(page.getByTestId("stimulation-stopped")).toBeVisible({ timeout: 10_000 });
  await expect(page.getByTestId("fes-state")).toHaveText("e-stopped");
  await expect(page.getByText(/E-stop sent at/)).toBeVisible();
  // The rest without the CPU-drawn 3D view (its own screenshot is above).
  await page.getByRole("button", { name: "Pause the 3D arm" }).click();
  await shoot(page, "live-estopped");

  // Stop: the recording, the trials, their reports and the FES attenuation are stored.
  await page.getByRole("button", { name: "Stop recording" }).click();
  await page.getByRole("button", { name: "Yes, stop and save" }).click();
  await expect(page.getByRole("heading", { name: "Session saved" })).toBeVisible({ timeout: 60_000 });
  await expect.poll(async () => (await diagnostics(page))?.state, { timeout: 10_000 }).toBe("ended");
  await expect(page.getByTestId("result-attenuation")).toContainText("Trial 2 (postural) against trial 1");
  await expect(page.getByTestId("live-state")).toHaveText("completed");
  await expect(page.getByRole("button", { name: "Next trial" })).toHaveCount(0);
  await shoot(page, "live-saved");
  await page.getByRole("link", { name: /Report of trial 1/ }).click();
  await expect(page.getByRole("heading", { name: /Tremor report \d+/ })).toBeVisible();
  const peak = figure(await page.getByTestId("report-peak").innerText());
  expect(Math.abs(peak - SIMULATED_HZ)).toBeLessThan(0.5);
  // The baseline trial's report shows the FES trial's attenuation against it.
  await expect(page.getByRole("heading", { name: "FES attenuation" })).toBeVisible();
  await shoot(page, "live-report");
});
