// The e-stop strip on the other pages while a live session runs: a poll of the running
// sessions that fails (the database unavailable: 503, which an e-stop does not need) must not
// take the strip, or the Esc key, away.

import { expect, test } from "@playwright/test";
import { api, signIn, startVirtualSession } from "./helpers";

test("a failed poll of the running sessions keeps the e-stop strip and the Esc key", async ({ page }) => {
  await signIn(page);
  const { id } = await startVirtualSession(page, "STRIP-0001");
  try {
    await page.goto("/#/patients");
    const strip = page.getByRole("region", { name: "Running live sessions and emergency stop" });
    await expect(strip.getByRole("link", { name: `session ${id}` })).toBeVisible();

    const isList = (url: string | URL) => new URL(url).pathname === "/api/v1/live/sessions";
    await page.route(isList, (route) =>
      route.fulfill({
        status: 503,
        contentType: "application/json",
        headers: { "Retry-After": "5" },
        body: JSON.stringify({ detail: "the database is unavailable for the moment: try again in a few seconds" }),
      }),
    );
    // Two failed polls: the first one's answer has been handled once the second is sent.
    await page.waitForResponse((r) => isList(r.url()) && r.status() === 503, { timeout: 10_000 });
    await page.waitForRequest((r) => isList(r.url()), { timeout: 10_000 });

    await expect(strip.getByTestId("estop")).toBeVisible();
    const sent = page.waitForRequest((r) => r.method() === "POST" && r.url().endsWith(`/live/sessions/${id}/estop`), { timeout: 5_000 });
    await page.getByLabel("Search by code").focus();
    await page.keyboard.press("Escape");
    await sent;
  } finally {
    await page.unrouteAll();
    await api(page, "POST", `live/sessions/${id}/stop`, {});
  }
});

test("a narrow window and the longest patient code: the page does not scroll sideways, the e-stop stays on screen", async ({ page }) => {
  await page.setViewportSize({ width: 360, height: 740 });
  await signIn(page);
  const code = `${"L".repeat(32)}${"0".repeat(32)}`; // 64 characters, the most a code may have
  const { id, patientId } = await startVirtualSession(page, code);
  try {
    for (const url of [`/#/patients/${patientId}`, `/#/live/${id}?arm=0`]) {
      await page.goto(url);
      await expect(page.getByText(code).first()).toBeVisible(); // the code is on the page
      const widths = await page.evaluate(() => ({ page: document.documentElement.scrollWidth, window: window.innerWidth }));
      expect(widths.page, `${url} is wider than the window`).toBeLessThanOrEqual(widths.window);
      await page.evaluate(() => window.scrollTo(10_000, 0));
      const box = (await page.getByTestId("estop").boundingBox())!;
      expect(box.x, `${url}: the e-stop is off the screen's left edge`).toBeGreaterThanOrEqual(0);
      expect(box.x + box.width, `${url}: the e-stop is off the screen's right edge`).toBeLessThanOrEqual(widths.window);
    }
  } finally {
    await api(page, "POST", `live/sessions/${id}/stop`, {});
  }
});

test("the strip's e-stop says what it did, in red when it failed", async ({ page }) => {
  const FES = { current_ma: [20, 20], pw_min_us: [100, 100], pw_max_us: [300, 300], frequency_hz: 30 };
  await signIn(page);
  const { id } = await startVirtualSession(page, "STRIP-0003", FES);
  const fesState = async () => (await api<{ fes: { state: string } }>(page, "GET", `live/sessions/${id}`)).fes.state;
  try {
    await expect.poll(async () => (await api<{ tracking?: boolean }>(page, "GET", `live/sessions/${id}`)).tracking, { timeout: 30_000 }).toBe(true);
    await api(page, "POST", `live/sessions/${id}/fes/enable`, {});
    await page.goto("/#/patients");
    const strip = page.getByRole("region", { name: "Running live sessions and emergency stop" });
    // the e-stop cannot reach the server (a network fault): before, nothing on screen changed
    await page.route((url) => url.pathname.endsWith(`/live/sessions/${id}/estop`), (route) => route.abort());
    await strip.getByTestId("estop").click();
    const result = strip.getByTestId("strip-estop-result");
    await expect(result.locator(".alert.error")).toContainText(new RegExp(`^E-stop FAILED at .+ for session ${id} `));
    expect(await fesState()).toBe("armed");
    await page.unrouteAll();
    await strip.getByTestId("estop").click();
    await expect(result.locator(".alert.ok")).toContainText("E-stop sent at");
    expect(await fesState()).toBe("estopped");
  } finally {
    await page.unrouteAll();
    await api(page, "POST", `live/sessions/${id}/stop`, {});
  }
});

test("the live page of another session is that session's, not what the last one left", async ({ page }) => {
  await signIn(page);
  const a = await startVirtualSession(page, "SWAP-0001");
  const b = await startVirtualSession(page, "SWAP-0002");
  try {
    await page.goto(`/#/live/${a.id}?arm=0`);
    await expect(page.getByTestId("live-state")).toHaveText("previewing");
    await page.getByRole("button", { name: "End session" }).click();
    await page.getByRole("button", { name: "Yes, end the preview" }).click();
    await expect(page.getByTestId("live-state")).toHaveText("completed");
    // to the other session from the header's link (a change of the address, not a new page)
    await page.evaluate((id) => (window.location.hash = `#/live/${id}?arm=0`), b.id);
    await expect(page.getByTestId("live-state")).toHaveText("previewing");
    await expect(page.getByRole("button", { name: "End session" })).toBeVisible();
    await expect(page.getByText("Session saved")).toHaveCount(0);
  } finally {
    await api(page, "POST", `live/sessions/${b.id}/stop`, {}).catch(() => undefined);
  }
});
