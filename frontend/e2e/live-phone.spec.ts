// The live page on a phone (390 px): the current figures' numbers are never broken across
// lines (a tremor power of 0.00835 read "0.008" over "3"), and the e-stop is on screen.

import { expect, test } from "@playwright/test";
import { api, signIn, startVirtualSession } from "./helpers";

test("phone: each live figure's number stays on one line", async ({ page }) => {
  await page.setViewportSize({ width: 390, height: 844 });
  // The real stream, its figures made small and long (early in a session, a mild tremor).
  await page.routeWebSocket(/\/api\/v1\/live\/\d+\/stream$/, (ws) => {
    const server = ws.connectToServer();
    server.onMessage((m) => {
      const msg = JSON.parse(String(m));
      if (msg.type === "update") msg.latest = { ...msg.latest, frequency_hz: 6.0417, tremor_power: 0.0083456, amplitude_deg: 0.27312, pulse_width_us: 0 };
      ws.send(JSON.stringify(msg));
    });
  });
  await signIn(page);
  const { id } = await startVirtualSession(page, "PHONE-0001");
  try {
    await page.goto(`/#/live/${id}?arm=0`);
    await expect(page.getByTestId("fig-power")).toContainText("0.00835");
    for (const fig of ["fig-frequency", "fig-amplitude", "fig-power"]) {
      // the lines the number's text (not its unit) is laid out on
      const lines = await page.getByTestId(fig).locator(".value").evaluate((el) => {
        const tops = new Set<number>();
        const walk = document.createTreeWalker(el, NodeFilter.SHOW_TEXT);
        for (let n = walk.nextNode(); n; n = walk.nextNode()) {
          if (n.parentElement?.closest(".unit") || !n.textContent?.trim()) continue;
          const r = document.createRange();
          r.selectNodeContents(n);
          for (const rect of Array.from(r.getClientRects())) if (rect.width > 0) tops.add(Math.round(rect.top));
        }
        return tops.size;
      });
      expect(lines, `${fig}: its number is broken across lines`).toBe(1);
    }
    const box = (await page.getByTestId("estop").boundingBox())!;
    expect(box.y + box.height).toBeLessThanOrEqual(844);
  } finally {
    await api(page, "POST", `live/sessions/${id}/stop`, {});
  }
});
