// Measure the report page in Chromium (driven by bench/report_page.py): sign in, open a report,
// and record the page's long tasks (a PerformanceObserver, from before the app starts) until
// its figures are shown. While a long task runs, the page's one thread answers nothing: no
// click, no Esc e-stop, no request.
// Usage: node report-page.mjs BASE_URL USER PASSWORD REPORT_ID RUNS
// Prints one JSON object.

import { chromium } from "@playwright/test";

const [base, user, password, reportId, runsArg] = process.argv.slice(2);
const runs = Number(runsArg ?? 5);

const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM ?? "/usr/bin/chromium",
  args: ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"],
});
try {
  const context = await browser.newContext({ viewport: { width: 1280, height: 800 } });
  await context.addInitScript(() => {
    window.__longTasks = [];
    new PerformanceObserver((list) => list.getEntries().forEach((e) => window.__longTasks.push(e.duration))).observe({ type: "longtask", buffered: true });
  });
  const page = await context.newPage();
  const login = await page.request.post(`${base}/api/v1/auth/login`, { data: { username: user, password } });
  if (!login.ok()) throw new Error(`sign-in failed: ${login.status()}`);
  const results = [];
  for (let i = 0; i < runs; i += 1) {
    const t0 = Date.now();
    await page.goto(`${base}/#/reports/${reportId}`);
    await page.getByTestId("report-peak").waitFor({ timeout: 120_000 });
    await page.getByRole("img", { name: /power spectral density/ }).first().waitFor({ state: "attached", timeout: 120_000 });
    const shown = Date.now() - t0;
    await page.waitForTimeout(500); // the charts' first draws, and any task they start
    const tasks = await page.evaluate(() => window.__longTasks);
    results.push({ shown_ms: shown, longest_task_ms: Math.max(0, ...tasks), long_tasks_ms: tasks.reduce((a, b) => a + b, 0) });
    await page.goto("about:blank");
  }
  console.log(JSON.stringify({ runs: results }));
} finally {
  await browser.close();
}
