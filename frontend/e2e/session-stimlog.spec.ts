// The stored session's stimulation log: on the trials' clock (the recording's, not the
// session's, whose preview came first), and a page at a time with the count, so that the
// changes after the first 500 (the e-stop of a long FES trial) are not silently left out.

import { expect, test } from "@playwright/test";
import { api, SCREENSHOTS, signIn, startVirtualSession } from "./helpers";

test("the stimulation log: times in the recording like the trials', every change reachable", async ({ page }) => {
  await signIn(page);
  const { id } = await startVirtualSession(page, "STIMLOG-0001");
  await page.waitForTimeout(1500); // a preview before the recording
  await api(page, "POST", `live/sessions/${id}/record`, {});
  await page.waitForTimeout(1500);
  await api(page, "POST", `live/sessions/${id}/stop`, {});
  const recordings = await api<{ items: { start_time: string }[] }>(page, "GET", `recordings?session_id=${id}`);
  const start = Date.parse(recordings.items[0].start_time);

  // A long FES session's log (1203 changes), served a page at a time: change k is k/10 s
  // after the recording's start, and (the preview before it) k/10 + 9 s after the session's.
  const TOTAL = 1203;
  const change = (k: number) => ({
    id: k + 1,
    session_id: id,
    time_s: k / 10 + 9,
    at: new Date(start + k * 100).toISOString(),
    channel: String(1 + (k % 2)),
    current_ma: 20,
    pulse_width_us: 150,
    frequency_hz: 29.85,
    charge_uc: 3,
    kind: k === TOTAL - 1 ? "estop" : "update",
    reason: k === TOTAL - 1 ? "e-stop pressed" : null,
  });
  await page.route(
    (url) => url.pathname === `/api/v1/sessions/${id}/stimulation-events`,
    (route) => {
      const q = new URL(route.request().url()).searchParams;
      const limit = Number(q.get("limit") ?? 50);
      const offset = Number(q.get("offset") ?? 0);
      const items = Array.from({ length: Math.max(0, Math.min(limit, TOTAL - offset)) }, (_, i) => change(offset + i));
      return route.fulfill({ json: { items, total: TOTAL, limit, offset } });
    },
  );
  await page.goto(`/#/sessions/${id}`);
  const log = page.getByRole("region", { name: "Stimulation log" });
  await expect(log.getByRole("columnheader", { name: "In the recording (s)" })).toBeVisible();
  await expect(log.getByTestId("stim-clock")).toContainText("from the start of the recording");
  await expect(log.locator("tbody tr").nth(25).locator("td").first()).toHaveText("2.50"); // not 11.50
  await expect(log.getByTestId("stim-range")).toHaveText("Changes 1–500 of 1203");
  await log.getByRole("button", { name: "Later changes" }).click();
  await expect(log.getByTestId("stim-range")).toHaveText("Changes 501–1000 of 1203");
  await log.getByRole("button", { name: "Later changes" }).click();
  await expect(log.getByTestId("stim-range")).toHaveText("Changes 1001–1203 of 1203");
  await expect(log.locator("tbody tr").last()).toContainText("estop: e-stop pressed");
  await expect(log.getByRole("button", { name: "Later changes" })).toBeDisabled();
  await log.getByRole("button", { name: "Earlier changes" }).click();
  await expect(log.getByTestId("stim-range")).toHaveText("Changes 501–1000 of 1203");

  // On a phone the log is wider than the screen: it scrolls sideways, from the keyboard too,
  // and the edge that hides columns is shaded (the cue that there is more).
  await page.setViewportSize({ width: 390, height: 844 });
  const table = log.getByRole("region", { name: "Stimulation log table" });
  const box = () => table.evaluate((el) => ({ scroll: el.scrollLeft, wide: el.scrollWidth > el.clientWidth, bg: getComputedStyle(el).backgroundAttachment }));
  const before = await box();
  expect(before.wide && before.scroll === 0).toBe(true);
  await expect(table).toHaveAttribute("tabindex", "0"); // a Tab stop while it is too wide ...
  expect(before.bg).toContain("local"); // the shadows' covers move with the table
  await table.focus();
  await page.keyboard.press("ArrowRight");
  await expect.poll(async () => (await box()).scroll).toBeGreaterThan(0);
  await page.setViewportSize({ width: 1600, height: 900 });
  await expect(table).toHaveAttribute("tabindex", "-1"); // ... and none once it fits
  await page.setViewportSize({ width: 390, height: 844 });
  await table.scrollIntoViewIfNeeded();
  await page.screenshot({ path: `${SCREENSHOTS}/stimulation-log-390px.png` });
});
