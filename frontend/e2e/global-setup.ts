// Start a real TremorLab server for the end-to-end tests: a temporary data directory, a
// clinician created with `tremorlab users create`, free ports for the API and the 3D arm;
// stopped (its whole process group) and cleaned up after the run.

import { type ChildProcess, spawn, spawnSync } from "node:child_process";
import { mkdirSync, mkdtempSync, rmSync, writeFileSync } from "node:fs";
import { createServer } from "node:net";
import { tmpdir } from "node:os";
import { dirname, join, resolve } from "node:path";
import { fileURLToPath } from "node:url";

const here = dirname(fileURLToPath(import.meta.url));

export const E2E_USER = "e2e-clinician";
export const E2E_PASSWORD = "e2e password that is long enough";

function freePort(): Promise<number> {
  return new Promise((ok, fail) => {
    const srv = createServer();
    srv.unref();
    srv.on("error", fail);
    srv.listen(0, "127.0.0.1", () => {
      const address = srv.address();
      srv.close(() => (typeof address === "object" && address ? ok(address.port) : fail(new Error("no port"))));
    });
  });
}

async function waitForHealth(url: string, server: ChildProcess, log: () => string): Promise<void> {
  const deadline = Date.now() + 60_000;
  while (Date.now() < deadline) {
    if (server.exitCode !== null) throw new Error(`tremorlab serve exited with ${server.exitCode}:\n${log()}`);
    try {
      const r = await fetch(`${url}/health`);
      if (r.ok) return;
    } catch {
      // not up yet
    }
    await new Promise((r) => setTimeout(r, 200));
  }
  throw new Error(`tremorlab serve did not answer /health within 60 s:\n${log()}`);
}

export default async function globalSetup(): Promise<() => Promise<void>> {
  rmSync(join(here, "../test-results/screenshots"), { recursive: true, force: true }); // this run's only
  const bin = process.env.TREMORLAB_BIN ?? resolve(here, "../../.venv/bin/tremorlab");
  const dataDir = mkdtempSync(join(tmpdir(), "tremorlab-e2e-"));
  const port = await freePort();
  let stopPort = await freePort();
  while (stopPort === port) stopPort = await freePort();
  const env = {
    ...process.env,
    TREMORLAB_DATA_DIR: dataDir,
    TREMORLAB_STOP_LISTENER_PORT: String(stopPort),
    TREMORLAB_VISER_PORT: "0",
    TREMORLAB_DASHBOARD_DIR: resolve(here, "../dist"),
    PYTHONUNBUFFERED: "1",
  };
  const made = spawnSync(bin, ["users", "create", E2E_USER, "--role", "clinician", "--password-stdin", "--full-name", "E2E Clinician"], {
    env,
    input: `${E2E_PASSWORD}\n`,
    encoding: "utf8",
  });
  if (made.status !== 0) throw new Error(`could not create the e2e user with ${bin}: ${made.stderr || made.error}`);

  let output = "";
  const server = spawn(bin, ["serve", "--host", "127.0.0.1", "--port", String(port)], { env, detached: true, stdio: ["ignore", "pipe", "pipe"] });
  server.stdout?.on("data", (d) => (output += d));
  server.stderr?.on("data", (d) => (output += d));
  const baseUrl = `http://127.0.0.1:${port}`;
  try {
    await waitForHealth(baseUrl, server, () => output);
  } catch (err) {
    if (server.pid) process.kill(-server.pid, "SIGKILL");
    throw err;
  }
  process.env.E2E_BASE_URL = baseUrl;
  process.env.E2E_STOP_PORT = String(stopPort);
  process.env.E2E_DATA_DIR = dataDir;
  process.env.E2E_USER = E2E_USER;
  process.env.E2E_PASSWORD = E2E_PASSWORD;
  process.env.E2E_PYTHON = resolve(bin, "../python");

  return async () => {
    if (server.pid && server.exitCode === null) {
      process.kill(-server.pid, "SIGTERM");
      const stopped = await new Promise<boolean>((ok) => {
        const t = setTimeout(() => ok(false), 10_000);
        server.on("exit", () => {
          clearTimeout(t);
          ok(true);
        });
      });
      if (!stopped) process.kill(-server.pid, "SIGKILL");
    }
    mkdirSync(join(here, "../test-results"), { recursive: true });
    writeFileSync(join(here, "../test-results/server.log"), output);
    rmSync(dataDir, { recursive: true, force: true });
  };
}
