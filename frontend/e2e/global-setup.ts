// Start real TremorLab servers for the end-to-end tests, one for each Playwright worker: each
// with a temporary data directory, a clinician created with `tremorlab users create`, free ports
// for the API, the stop listener and the 3D arm; stopped (each whole process group) and cleaned
// up after the run.

import { type ChildProcess, spawn, spawnSync } from "node:child_process";
import { mkdirSync, mkdtempSync, rmSync, writeFileSync } from "node:fs";
import { createServer, type Server } from "node:net";
import { tmpdir } from "node:os";
import { dirname, join, resolve } from "node:path";
import { fileURLToPath } from "node:url";
import type { FullConfig } from "@playwright/test";

const here = dirname(fileURLToPath(import.meta.url));

export const E2E_USER = "e2e-clinician";
export const E2E_PASSWORD = "e2e password that is long enough";

/** `count` distinct free ports: all held open together until each is known. */
async function freePorts(count: number): Promise<number[]> {
  const held = await Promise.all(
    Array.from(
      { length: count },
      () =>
        new Promise<Server>((ok, fail) => {
          const srv = createServer();
          srv.unref();
          srv.on("error", fail);
          srv.listen(0, "127.0.0.1", () => ok(srv));
        }),
    ),
  );
  const ports = held.map((srv) => {
    const address = srv.address();
    if (typeof address !== "object" || !address) throw new Error("no port");
    return address.port;
  });
  await Promise.all(held.map((srv) => new Promise((ok) => srv.close(ok))));
  return ports;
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

type TremorLab = { baseUrl: string; stopPort: number; dataDir: string; stop: () => Promise<void> };

/** One server on `port` (its stop listener on `stopPort`) with its own data directory and
 * clinician; `log` is where its output goes when it stops. */
async function startServer(bin: string, port: number, stopPort: number, log: string): Promise<TremorLab> {
  const dataDir = mkdtempSync(join(tmpdir(), "tremorlab-e2e-"));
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
  if (made.status !== 0) {
    rmSync(dataDir, { recursive: true, force: true });
    throw new Error(`could not create the e2e user with ${bin}: ${made.stderr || made.error}`);
  }

  let output = "";
  const server = spawn(bin, ["serve", "--host", "127.0.0.1", "--port", String(port)], { env, detached: true, stdio: ["ignore", "pipe", "pipe"] });
  server.stdout?.on("data", (d) => (output += d));
  server.stderr?.on("data", (d) => (output += d));
  const baseUrl = `http://127.0.0.1:${port}`;
  const signal = (sig: NodeJS.Signals) => {
    try {
      if (server.pid) process.kill(-server.pid, sig);
    } catch {
      // its process group has ended already
    }
  };
  const cleanUp = () => {
    mkdirSync(dirname(log), { recursive: true });
    writeFileSync(log, output);
    rmSync(dataDir, { recursive: true, force: true });
  };
  try {
    await waitForHealth(baseUrl, server, () => output);
  } catch (err) {
    signal("SIGKILL"); // (a server that exited: its own error, not the kill's, is said)
    cleanUp();
    throw err;
  }
  const stop = async () => {
    if (server.pid && server.exitCode === null) {
      signal("SIGTERM");
      const stopped = await new Promise<boolean>((ok) => {
        const t = setTimeout(() => ok(false), 10_000);
        server.on("exit", () => {
          clearTimeout(t);
          ok(true);
        });
      });
      if (!stopped) signal("SIGKILL");
    }
    cleanUp();
  };
  return { baseUrl, stopPort, dataDir, stop };
}

/** A server for each worker (the tests of one worker then never see another's sessions, and
 * the workers wait on their servers side by side); playwright.config.ts gives each worker its
 * own as E2E_BASE_URL, E2E_STOP_PORT and E2E_DATA_DIR. */
export default async function globalSetup(config: FullConfig): Promise<() => Promise<void>> {
  rmSync(join(here, "../test-results/screenshots"), { recursive: true, force: true }); // this run's only
  const bin = process.env.TREMORLAB_BIN ?? resolve(here, "../../.venv/bin/tremorlab");
  const count = Math.max(1, config.workers);
  const ports = await freePorts(2 * count);
  const started = await Promise.allSettled(
    Array.from({ length: count }, (_, i) => startServer(bin, ports[2 * i], ports[2 * i + 1], join(here, `../test-results/server-${i}.log`))),
  );
  const servers = started.flatMap((s) => (s.status === "fulfilled" ? [s.value] : []));
  const failed = started.find((s): s is PromiseRejectedResult => s.status === "rejected");
  if (failed) {
    await Promise.all(servers.map((s) => s.stop()));
    throw failed.reason;
  }
  process.env.E2E_SERVERS = JSON.stringify(servers.map(({ baseUrl, stopPort, dataDir }) => ({ baseUrl, stopPort, dataDir })));
  process.env.E2E_USER = E2E_USER;
  process.env.E2E_PASSWORD = E2E_PASSWORD;
  process.env.E2E_PYTHON = resolve(bin, "../python");

  return async () => {
    await Promise.all(servers.map((s) => s.stop()));
  };
}
