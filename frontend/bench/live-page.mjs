// Measure the live page in Chromium (driven by bench/dashboard.py): sign in, open a running
// session's live page, and read window.__tremorlabLive once a second for `seconds`:
// chart frames drawn per second and the sensor-to-screen latency of every update.
// Usage: node live-page.mjs BASE_URL USER PASSWORD SESSION_ID SECONDS ARM(1|0) [HEIGHT_PX]
// (with the 3D arm, a tall viewport keeps the charts and the 3D view on screen together)
// Prints one JSON object.

import { chromium } from "@playwright/test";

const [base, user, password, sessionId, secondsArg, armArg] = process.argv.slice(2);
const seconds = Number(secondsArg ?? 20);
const arm = armArg !== "0";
const height = Number(process.argv[8] ?? 800);

const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM ?? "/usr/bin/chromium",
  args: ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"],
});
try {
  const context = await browser.newContext({ viewport: { width: 1280, height } });
  const page = await context.newPage();
  const login = await page.request.post(`${base}/api/v1/auth/login`, { data: { username: user, password } });
  if (!login.ok()) throw new Error(`sign-in failed: ${login.status()}`);
  await page.goto(`${base}/#/live/${sessionId}${arm ? "" : "?arm=0"}`);
  await page.waitForFunction(() => (window.__tremorlabLive?.points ?? 0) > 100, null, { timeout: 60_000 });
  const renderer = await page.evaluate(() => {
    const gl = document.createElement("canvas").getContext("webgl");
    const info = gl?.getExtension("WEBGL_debug_renderer_info");
    return gl ? String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER)) : "none";
  });
  const show = page.getByRole("button", { name: "Show the 3D arm" });
  if (arm && (await show.count())) await show.click(); // paused by default without a GPU
  if (arm) await page.getByTestId("arm-frame").contentFrame().locator("canvas").first().waitFor({ timeout: 60_000 });
  await page.waitForTimeout(3000); // warm-up: JIT, the first reflows, the 3D view's load
  const read = () =>
    page.evaluate(() => {
      const d = window.__tremorlabLive;
      return { draws: d.draws, received: d.received, missed: d.missed, t: performance.now() };
    });
  await page.evaluate(() => window.__tremorlabLive.resetLatency());
  const first = await read();
  const perSecond = [];
  let prev = first;
  for (let i = 0; i < seconds; i += 1) {
    await page.waitForTimeout(1000);
    const now = await read();
    perSecond.push((1000 * (now.draws - prev.draws)) / (now.t - prev.t));
    prev = now;
  }
  const latencies = await page.evaluate(() => [...window.__tremorlabLive.latencySamples]);
  const charts = await page.locator('[data-testid^="chart-"]').count();
  const sorted = [...latencies].sort((a, b) => a - b);
  const q = (p) => (sorted.length ? sorted[Math.min(sorted.length - 1, Math.round(p * (sorted.length - 1)))] : null);
  const elapsed = (prev.t - first.t) / 1000;
  console.log(
    JSON.stringify({
      arm,
      viewport: `1280x${height}`,
      webgl_renderer: renderer,
      charts,
      seconds: elapsed,
      fps_mean: (prev.draws - first.draws) / elapsed,
      fps_min_1s: Math.min(...perSecond),
      fps_per_s: perSecond.map((v) => Math.round(10 * v) / 10),
      updates_received: prev.received - first.received,
      updates_missed: prev.missed - first.missed,
      latency_n: latencies.length,
      latency_median_ms: q(0.5),
      latency_p95_ms: q(0.95),
      latency_max_ms: sorted.length ? sorted[sorted.length - 1] : null,
    }),
  );
} finally {
  await browser.close();
}
