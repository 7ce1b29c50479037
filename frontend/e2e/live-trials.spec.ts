// The live page's trial controls with FES: the condition offered for the next trial follows
// the stimulation, so that a trial started after "Enable FES" is not stored as a baseline.

import { expect, test } from "@playwright/test";
import { api, signIn, startVirtualSession } from "./helpers";

const FES = { current_ma: [20, 20], pw_min_us: [100, 100], pw_max_us: [300, 300], frequency_hz: 30 };

test("the next trial's condition follows FES on and off, unless the clinician typed one", async ({ page }) => {
  await signIn(page);
  const { id } = await startVirtualSession(page, "COND-0001", FES);
  try {
    await api(page, "POST", `live/sessions/${id}/record`, {});
    await page.goto(`/#/live/${id}?arm=0`);
    const condition = page.getByLabel("Condition");
    await expect(condition).toHaveValue("baseline");
    await expect
      .poll(async () => (await api<{ tracking?: boolean }>(page, "GET", `live/sessions/${id}`)).tracking, { timeout: 30_000 })
      .toBe(true);
    await page.getByRole("button", { name: "Enable FES" }).click();
    await expect(page.getByTestId("fes-state")).toHaveText("armed");
    await expect(condition).toHaveValue("fes");
    await page.getByRole("button", { name: "Start trial" }).click();
    await expect(page.getByRole("list", { name: "Trials so far" })).toContainText("1. postural, right, fes");

    await page.getByRole("button", { name: "Disable FES" }).click();
    await expect(page.getByTestId("fes-state")).not.toHaveText("armed");
    await expect(condition).toHaveValue("baseline");

    await condition.fill("medication on");
    await page.getByRole("button", { name: "Enable FES" }).click();
    await expect(page.getByTestId("fes-state")).toHaveText("armed");
    await expect(condition).toHaveValue("medication on"); // the clinician's own word stays
  } finally {
    await api(page, "POST", `live/sessions/${id}/stop`, {});
  }
});
