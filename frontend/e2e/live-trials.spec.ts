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
    // (the page's poll shows the tracking a moment after the API: until then it waits)
    await expect(page.getByRole("button", { name: "Enable FES" })).not.toHaveAttribute("aria-disabled", "true");
    await page.getByRole("button", { name: "Enable FES" }).click();
    await expect(page.getByTestId("fes-state")).toHaveText("armed");
    await expect(condition).toHaveValue("fes");
    await page.getByRole("button", { name: "Start trial" }).click();
    await expect(page.getByRole("list", { name: "Trials so far" })).toContainText("1. postural, right, fes");
    await expect(page.getByText(/trial 1\s*postural, right, fes since [\d.]+ s into the recording/i)).toBeVisible();
    await expect(page.getByTestId("trials-clock")).toContainText("the charts and events count from the session's start");

    await page.getByRole("button", { name: "Disable FES" }).click();
    // the clinician's own stop is said plainly, not as a fault in red
    await expect(page.getByTestId("fes-state")).toHaveText("off");
    await expect(page.getByTestId("stimulation-off")).toBeVisible();
    await expect(page.locator(".alert.info", { hasText: "Stimulation off: FES disabled by the clinician." })).toBeVisible();
    await expect(page.locator(".alert.error")).toHaveCount(0);
    await expect(page.getByTestId("stimulation-stopped")).toHaveCount(0);
    await expect(page.getByRole("region", { name: "Live session status and emergency stop" }).getByText(/^stimulation /i)).toHaveText("stimulation off");
    await expect(condition).toHaveValue("baseline");

    await condition.fill("medication on");
    await page.getByRole("button", { name: "Enable FES" }).click();
    await expect(page.getByTestId("fes-state")).toHaveText("armed");
    await expect(condition).toHaveValue("medication on"); // the clinician's own word stays
  } finally {
    await api(page, "POST", `live/sessions/${id}/stop`, {});
  }
});

test("FES waits, and says so, until the tracker has chosen the sensor's axis", async ({ page }) => {
  // The session's status says it is not tracking yet until `hold` is released (the REST
  // status and the stream's hello), whatever the virtual patient's speed.
  let hold = true;
  const enables: string[] = [];
  page.on("request", (r) => {
    if (r.method() === "POST" && r.url().endsWith("/fes/enable")) enables.push(r.url());
  });
  await page.route(/\/api\/v1\/live\/sessions\/\d+$/, async (route) => {
    if (route.request().method() !== "GET" || !hold) return route.fallback();
    const response = await route.fetch();
    await route.fulfill({ response, json: { ...(await response.json()), tracking: false } });
  });
  await page.routeWebSocket(/\/api\/v1\/live\/\d+\/stream$/, (ws) => {
    const server = ws.connectToServer();
    server.onMessage((m) => {
      const msg = JSON.parse(String(m));
      if (msg.type === "hello" && hold) msg.status.tracking = false;
      ws.send(JSON.stringify(msg));
    });
  });
  await signIn(page);
  const { id } = await startVirtualSession(page, "TRACK-0001", FES);
  try {
    await page.goto(`/#/live/${id}?arm=0`);
    await expect(page.getByTestId("fes-waiting")).toContainText("FES can be enabled once it tracks");
    const enable = page.getByRole("button", { name: "Enable FES" });
    await expect(enable).toHaveAttribute("aria-disabled", "true");
    await enable.click({ force: true }); // (aria-disabled: Playwright would wait for it)
    await page.waitForTimeout(300);
    expect(enables).toEqual([]); // nothing sent to be refused
    hold = false;
    await expect
      .poll(async () => (await api<{ tracking?: boolean }>(page, "GET", `live/sessions/${id}`)).tracking, { timeout: 30_000 })
      .toBe(true);
    await expect(page.getByTestId("fes-waiting")).toHaveCount(0, { timeout: 5_000 }); // the next status poll
    await enable.click();
    await expect(page.getByTestId("fes-state")).toHaveText("armed");
  } finally {
    await page.unrouteAll({ behavior: "ignoreErrors" });
    await api(page, "POST", `live/sessions/${id}/stop`, {});
  }
});
