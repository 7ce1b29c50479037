// The live page's controls with the keyboard: the focus stays on the control just used (a
// button disabled while its request ran dropped it to the page's body), and follows the stop's
// confirmation.

import { expect, type Page, test } from "@playwright/test";
import { api, signIn, startVirtualSession } from "./helpers";

const FES = { current_ma: [20, 20], pw_min_us: [100, 100], pw_max_us: [300, 300], frequency_hz: 30 };

/** Signed in, a recording virtual-patient session with FES, its live page open once it tracks. */
async function recordingLivePage(page: Page, code: string): Promise<number> {
  await signIn(page);
  const { id } = await startVirtualSession(page, code, FES);
  await api(page, "POST", `live/sessions/${id}/record`, {});
  await page.goto(`/#/live/${id}?arm=0`);
  await expect
    .poll(async () => (await api<{ tracking?: boolean }>(page, "GET", `live/sessions/${id}`)).tracking, { timeout: 30_000 })
    .toBe(true);
  return id;
}

test("keyboard: FES, trials and the stop's confirmation keep the focus where the work goes on", async ({ page }) => {
  const id = await recordingLivePage(page, "KEYS-0002");
  try {

    // the page's own poll shows the tracking a moment after the API does: until then the
    // button is disabled and Enter does nothing (a loaded run failed here so)
    await expect(page.getByRole("button", { name: "Enable FES" })).not.toHaveAttribute("aria-disabled", "true");
    await page.getByRole("button", { name: "Enable FES" }).focus();
    await page.keyboard.press("Enter");
    await expect(page.getByTestId("fes-state")).toHaveText("armed");
    await expect(page.getByRole("button", { name: "Disable FES" })).toBeFocused();

    await page.getByRole("button", { name: "Start trial" }).focus();
    await page.keyboard.press("Enter");
    await expect(page.getByRole("list", { name: "Trials so far" })).toContainText("1. postural");
    await expect(page.getByRole("button", { name: "Next trial" })).toBeFocused();

    await page.keyboard.press("Escape"); // the e-stop, from the focused button
    await expect(page.getByTestId("fes-state")).toHaveText("e-stopped");
    await page.getByRole("button", { name: "Release the e-stop" }).focus();
    await page.keyboard.press("Enter");
    await expect(page.getByTestId("fes-state")).not.toHaveText("e-stopped");
    await expect(page.getByRole("button", { name: "Enable FES" })).toBeFocused();

    await page.getByRole("button", { name: "Stop recording" }).focus();
    await page.keyboard.press("Enter");
    await expect(page.getByRole("button", { name: "Keep going" })).toBeFocused();
    await page.keyboard.press("Enter"); // a second Enter does not stop the recording
    await expect(page.getByRole("button", { name: "Stop recording" })).toBeFocused();
    await expect(page.getByTestId("live-state")).toHaveText("● recording");
  } finally {
    await api(page, "POST", `live/sessions/${id}/stop`, {});
  }
});

test("keyboard: Esc e-stops from every control of the live page (no native list to swallow it)", async ({ page }) => {
  const id = await recordingLivePage(page, "KEYS-0003");
  try {
    // an open <select> takes the keyboard: its first Esc closes the list and never reaches the
    // page (Chromium; the window's select did so). The live page's choices are buttons.
    await expect(page.locator("select")).toHaveCount(0);

    const windows = page.getByRole("radiogroup", { name: "Window" });
    await expect(windows.getByRole("radio", { name: "10 s" })).toHaveAttribute("aria-checked", "true");
    await windows.getByRole("radio", { name: "10 s" }).focus();
    await page.keyboard.press("ArrowRight"); // the arrows move the choice, and the focus with it
    await expect(windows.getByRole("radio", { name: "30 s" })).toHaveAttribute("aria-checked", "true");
    await expect(windows.getByRole("radio", { name: "30 s" })).toBeFocused();
    await page.keyboard.press("Home"); // and Home, End to the ends (a radio group's keys)
    await expect(windows.getByRole("radio", { name: "5 s" })).toHaveAttribute("aria-checked", "true");
    await page.keyboard.press("End");
    await expect(windows.getByRole("radio", { name: "30 s" })).toHaveAttribute("aria-checked", "true");

    const task = page.getByRole("radiogroup", { name: "Task" });
    await task.getByRole("radio", { name: "kinetic" }).click();
    await page.getByRole("button", { name: "Start trial" }).click();
    await expect(page.getByRole("list", { name: "Trials so far" })).toContainText("1. kinetic");

    for (const [name, focus] of [
      ["the window's choice", () => windows.getByRole("radio", { name: "5 s" }).click()],
      ["the task's choice", () => task.getByRole("radio", { name: "rest" }).click()],
      ["the condition's list", async () => {
        await page.locator("#trial-condition").click();
        await page.keyboard.press("ArrowDown"); // opens its suggestions
      }],
    ] as const) {
      await expect(page.getByRole("button", { name: "Enable FES" })).not.toHaveAttribute("aria-disabled", "true");
      await page.getByRole("button", { name: "Enable FES" }).click();
      await expect(page.getByTestId("fes-state")).toHaveText("armed");
      await focus();
      await page.keyboard.press("Escape");
      await expect(page.getByTestId("fes-state"), `Esc from ${name}`).toHaveText("e-stopped", { timeout: 3_000 });
      await page.getByRole("button", { name: "Release the e-stop" }).click();
      await expect(page.getByTestId("fes-state")).not.toHaveText("e-stopped");
    }
  } finally {
    await api(page, "POST", `live/sessions/${id}/stop`, {});
  }
});
