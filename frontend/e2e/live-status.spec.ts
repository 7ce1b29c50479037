// What the live page says about stimulation while its stream is down: the server's answer to
// the e-stop (and any other REST status) must win over the last update the stream delivered.

import { expect, test } from "@playwright/test";
import { api, signIn, startVirtualSession } from "./helpers";

test("an e-stop while the stream reconnects: the bar says e-stopped, not armed", async ({ page }) => {
  // The stream goes through the real server until `cut`; then the page's socket is closed
  // abnormally and its reconnection is answered by a socket that never says anything.
  let cut = false;
  let pageSide: { close: (o?: { code?: number; reason?: string }) => Promise<void> } | null = null;
  await page.routeWebSocket(/\/api\/v1\/live\/\d+\/stream$/, (ws) => {
    if (cut) return; // open, silent: the stream stays "reconnecting"
    pageSide = ws;
    const server = ws.connectToServer();
    server.onMessage((m) => {
      if (!cut) ws.send(m);
    });
  });
  await signIn(page);
  const { id } = await startVirtualSession(page, "STALE-0001", { current_ma: [20, 20], pw_min_us: [100, 100], pw_max_us: [300, 300], frequency_hz: 30 });
  try {
    await page.goto(`/#/live/${id}`);
    const bar = page.getByRole("region", { name: "Live session status and emergency stop" });
    await expect(bar.getByText(/^stimulation /i)).toHaveText("stimulation disarmed");
    await expect
      .poll(async () => (await api<{ tracking?: boolean }>(page, "GET", `live/sessions/${id}`)).tracking, { timeout: 30_000 })
      .toBe(true);
    expect((await api<{ fes: { state: string } }>(page, "POST", `live/sessions/${id}/fes/enable`, {})).fes.state).toBe("armed");
    await expect(bar.getByText(/^stimulation /i)).toHaveText("stimulation armed"); // from the stream's updates

    cut = true;
    await pageSide!.close({ code: 1011, reason: "test: connection lost" });
    await expect(page.getByText("Connection lost: reconnecting…")).toBeVisible();

    await bar.getByTestId("estop").click();
    await expect(page.getByTestId("fes-state")).toHaveText("e-stopped"); // the server's answer arrived
    await expect(bar.getByText(/^stimulation /i)).toHaveText("stimulation e-stopped");
    await expect(page.getByTestId("stimulation-stopped")).toBeVisible();
  } finally {
    await api(page, "POST", `live/sessions/${id}/stop`, {});
  }
});

test("the live page has its e-stop while its first status is still loading", async ({ page }) => {
  await signIn(page);
  const { id } = await startVirtualSession(page, "SLOW-0001");
  try {
    // A busy server: the session's status and its stream do not answer yet.
    await page.route((url) => url.pathname === `/api/v1/live/sessions/${id}`, () => undefined);
    await page.routeWebSocket(/\/api\/v1\/live\/\d+\/stream$/, () => undefined);
    await page.goto(`/#/live/${id}`);
    await expect(page.getByText("Connecting to the live session…")).toBeVisible();
    const estop = page.getByTestId("estop");
    await expect(estop).toBeVisible();
    const answered = page.waitForResponse((r) => r.request().method() === "POST" && new URL(r.url()).pathname === `/api/v1/live/sessions/${id}/estop`);
    await estop.click();
    expect((await answered).status()).toBe(200);
  } finally {
    await page.unrouteAll({ behavior: "ignoreErrors" });
    await api(page, "POST", `live/sessions/${id}/stop`, {});
  }
});

test("a device at another rate than the session's: the live page says so and what to do", async ({ page }) => {
  // The real server's status, with the warning a device at 200 Hz in a 100 Hz session gets
  // (the server side is tested in tests/api/test_live_api.py, with the virtual IMU's clock
  // made to run fast).
  const warning = "The IMU's own clock gives 200 Hz, not the 100 Hz this session was started with: its frequencies and times are off by a factor of 0.5.";
  await signIn(page);
  const { id } = await startVirtualSession(page, "RATE-0001");
  try {
    await page.goto(`/#/live/${id}`);
    await expect(page.getByTestId("source-state")).toBeVisible();
    await expect(page.getByTestId("rate-warning")).toHaveCount(0); // the virtual IMU's own rate
    await page.route(
      (url) => url.pathname === `/api/v1/live/sessions/${id}`,
      async (route) => {
        const response = await route.fetch();
        const status = await response.json();
        await route.fulfill({ response, json: { ...status, source: { ...status.source, device_rate_hz: 200, rate_warning: warning } } });
      },
    );
    await page.reload();
    await expect(page.getByTestId("rate-warning")).toHaveText(warning);
    await expect(page.getByText("Stop, and start a session at the device's rate.")).toBeVisible();
    // a clock that stands still: the server's own advice, not a session at another rate
    const still = "The IMU's own clock stands still while its sample counter runs (a firmware fault): its rate cannot be checked against the 100 Hz this session was started with.";
    await page.unrouteAll({ behavior: "ignoreErrors" });
    await page.route(
      (url) => url.pathname === `/api/v1/live/sessions/${id}`,
      async (route) => {
        const response = await route.fetch();
        const status = await response.json();
        const source = { ...status.source, device_rate_hz: null, rate_warning: still, rate_advice: "Check the device's firmware." };
        await route.fulfill({ response, json: { ...status, source } });
      },
    );
    await page.reload();
    await expect(page.getByTestId("rate-warning")).toHaveText(still);
    await expect(page.getByText("Check the device's firmware.")).toBeVisible();
    await expect(page.getByText("Stop, and start a session at the device's rate.")).toHaveCount(0);
  } finally {
    await page.unrouteAll({ behavior: "ignoreErrors" });
    await api(page, "POST", `live/sessions/${id}/stop`, {});
  }
});

test("the live page's recording time, samples and viewers keep up without any control pressed", async ({ page }) => {
  await signIn(page);
  const { id } = await startVirtualSession(page, "TIMER-0001");
  try {
    await api(page, "POST", `live/sessions/${id}/record`, {});
    await page.goto(`/#/live/${id}?arm=0`);
    const panel = page.getByRole("region", { name: "Recording" });
    await expect(panel).toContainText(/● recording \d+:\d\d · \d+ samples/i);
    const seconds = async () => {
      const m = /(\d+):(\d\d) · (\d+) samples/.exec(await panel.innerText());
      return m ? { s: 60 * Number(m[1]) + Number(m[2]), samples: Number(m[3]) } : { s: -1, samples: -1 };
    };
    const first = await seconds();
    await expect.poll(async () => (await seconds()).s, { timeout: 10_000 }).toBeGreaterThanOrEqual(first.s + 3);
    expect((await seconds()).samples).toBeGreaterThan(first.samples + 200); // 100 Hz
    // this page watches the session: the server counts it as a viewer
    const viewers = page.getByTestId("counters").locator("dt", { hasText: "Viewers" }).locator("xpath=following-sibling::dd[1]");
    await expect(viewers).not.toHaveText("0");
  } finally {
    await api(page, "POST", `live/sessions/${id}/stop`, {});
  }
});

test("stop and save: the page says it is saving until the stop answers, not that the session completed", async ({ page }) => {
  await signIn(page);
  const { id } = await startVirtualSession(page, "SAVE-0001");
  let stopped = false;
  try {
    await api(page, "POST", `live/sessions/${id}/record`, {});
    await api(page, "POST", `live/sessions/${id}/trials`, { task: "postural", side: "right", condition: "baseline" });
    // A long stop (many trials' reports): the answer comes 4 s after the server's.
    let release: () => void = () => undefined;
    const held = new Promise<void>((ok) => (release = ok));
    await page.route(
      (url) => url.pathname === `/api/v1/live/sessions/${id}/stop`,
      async (route) => {
        const response = await route.fetch();
        stopped = true;
        await held;
        await route.fulfill({ response });
      },
    );
    await page.goto(`/#/live/${id}?arm=0`);
    await expect(page.getByTestId("live-state")).toHaveText("● recording");
    await page.waitForTimeout(1500);
    await page.getByRole("button", { name: "Stop recording" }).click();
    await page.getByRole("button", { name: "Yes, stop and save" }).click();
    await expect.poll(() => stopped, { timeout: 30_000 }).toBe(true);
    await expect.poll(() => page.evaluate(() => window.__tremorlabLive?.state), { timeout: 10_000 }).toBe("ended"); // the stream closed
    await expect(page.getByTestId("saving")).toContainText("Saving the recording and making the trials' reports");
    await expect(page.getByText("Stopping: the recording is being saved")).toBeVisible();
    await expect(page.getByTestId("live-state")).toHaveText("stopping");
    await expect(page.getByText("The session has ended.")).toHaveCount(0);
    release();
    await expect(page.getByRole("heading", { name: "Session saved" })).toBeVisible();
    await expect(page.getByTestId("live-state")).toHaveText("completed");
    await expect(page.getByTestId("saving")).toHaveCount(0);
  } finally {
    await page.unrouteAll({ behavior: "ignoreErrors" });
    if (!stopped) await api(page, "POST", `live/sessions/${id}/stop`, {});
  }
});

test("a lost sensor: the figures say they are the last values, not live ones, until it is back", async ({ page }) => {
  await signIn(page);
  const { id } = await startVirtualSession(page, "LOST-0001");
  try {
    await page.goto(`/#/live/${id}?arm=0`);
    await expect(page.getByTestId("fig-frequency")).toContainText(/\d\.\d\dHz/, { timeout: 30_000 });
    await expect(page.getByTestId("figures-stale")).toHaveCount(0);
    await api(page, "POST", `live/sessions/${id}/virtual/unplug`, {});
    await expect(page.getByTestId("source-state")).toHaveText(/source (lost|stale)/, { timeout: 10_000 });
    await expect(page.getByTestId("figures-stale")).toHaveText(/^Last values before the sensor stopped \((lost|stale)\): not live\.$/);
    await api(page, "POST", `live/sessions/${id}/virtual/replug`, {});
    await expect(page.getByTestId("source-state")).toHaveText("source streaming", { timeout: 15_000 });
    await expect(page.getByTestId("figures-stale")).toHaveCount(0);
  } finally {
    await api(page, "POST", `live/sessions/${id}/stop`, {});
  }
});
