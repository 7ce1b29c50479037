import { defineConfig } from "@playwright/test";

// End-to-end tests in Debian's Chromium (the @playwright/test package brings no browser):
// e2e/global-setup.ts starts a real `tremorlab serve` for each worker, on free ports with a fresh
// data directory and a clinician made with the CLI, and stops them afterwards. Screenshots of
// every page, at 1280x800 and at a tablet's 820x1180, go to test-results/screenshots/.

// E2E_WORKERS: how many test files run side by side, each worker on its own server. Default 1:
// on CI's 2 cores, 2 workers took 164 s instead of 193 s, but the virtual-patient test, which
// counts chart draws per second and waits on the 3D arm, took 78 s instead of 38 s, half its
// time limit, where a timing test waits to fail.
const workers = Number(process.env.E2E_WORKERS || 1);
if (!Number.isInteger(workers) || workers < 1) throw new Error(`E2E_WORKERS must be a whole number of at least 1, not "${process.env.E2E_WORKERS}"`);

// In a worker (this file is loaded there after the global setup, whose environment it inherits):
// its own server, by its place among the workers (TEST_PARALLEL_INDEX, 0 .. workers - 1, kept by
// the worker that replaces one after a failure).
type ServerEnv = { baseUrl: string; stopPort: number; dataDir: string };
const servers = JSON.parse(process.env.E2E_SERVERS ?? "[]") as ServerEnv[];
const mine = servers[Number(process.env.TEST_PARALLEL_INDEX ?? 0)];
if (mine) {
  process.env.E2E_BASE_URL = mine.baseUrl;
  process.env.E2E_STOP_PORT = String(mine.stopPort);
  process.env.E2E_DATA_DIR = mine.dataDir;
}

export default defineConfig({
  testDir: "e2e",
  outputDir: "test-results/artifacts",
  globalSetup: "./e2e/global-setup.ts",
  fullyParallel: false,
  workers,
  retries: 0,
  timeout: 90_000,
  expect: { timeout: 15_000 },
  reporter: [["list"]],
  use: {
    baseURL: process.env.E2E_BASE_URL,
    viewport: { width: 1280, height: 800 },
    trace: "retain-on-failure",
    launchOptions: {
      executablePath: process.env.CHROMIUM ?? "/usr/bin/chromium",
      args: ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"],
    },
  },
});
