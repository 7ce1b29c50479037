// Shared steps of the end-to-end tests.

import { execFileSync } from "node:child_process";
import { mkdirSync, mkdtempSync, readdirSync } from "node:fs";
import { tmpdir } from "node:os";
import { dirname, join, resolve } from "node:path";
import { fileURLToPath } from "node:url";
import { expect, type Page, type TestInfo } from "@playwright/test";

const here = dirname(fileURLToPath(import.meta.url));
export const SCREENSHOTS = resolve(here, "../test-results/screenshots");
export const SIZES = [
  { width: 1280, height: 800 },
  { width: 820, height: 1180 },
];

export const user = () => ({ username: process.env.E2E_USER!, password: process.env.E2E_PASSWORD! });

export async function signIn(page: Page): Promise<void> {
  await page.goto("/#/patients");
  await page.getByLabel("User name").fill(user().username);
  await page.getByLabel("Password").fill(user().password);
  await page.getByRole("button", { name: "Sign in" }).click();
  await expect(page.getByRole("heading", { name: "Patients", level: 1 })).toBeVisible();
}

/** Form controls and buttons of the page (not of the 3D iframe) without an accessible name. */
export async function unlabelled(page: Page): Promise<string[]> {
  return page.evaluate(() => {
    const bad: string[] = [];
    for (const el of Array.from(document.querySelectorAll("input, select, textarea, button, a[href], iframe"))) {
      const h = el as HTMLElement & { labels?: NodeListOf<HTMLLabelElement> };
      const named =
        (h.labels && h.labels.length > 0 && Array.from(h.labels).some((l) => l.textContent?.trim())) ||
        h.getAttribute("aria-label") ||
        h.getAttribute("aria-labelledby") ||
        h.getAttribute("title") ||
        ((el.tagName === "BUTTON" || el.tagName === "A") && h.textContent?.trim());
      if (!named && (h as HTMLInputElement).type !== "hidden") bad.push(h.outerHTML.slice(0, 120));
    }
    return bad;
  });
}

/** A screenshot of the page at each size (full page), named `<name>-<w>x<h>.png`; every
 * control on it must have an accessible name. */
export async function shoot(page: Page, name: string, settle: () => Promise<void> = async () => undefined): Promise<string[]> {
  expect(await unlabelled(page), `unlabelled controls on ${name}`).toEqual([]);
  mkdirSync(SCREENSHOTS, { recursive: true });
  const original = page.viewportSize();
  const paths: string[] = [];
  for (const size of SIZES) {
    await page.setViewportSize(size);
    await page.waitForTimeout(300); // charts follow their container's new width
    await settle();
    await page.evaluate(() => window.scrollTo(0, 0));
    const path = join(SCREENSHOTS, `${name}-${size.width}x${size.height}.png`);
    await page.screenshot({ path, fullPage: true });
    paths.push(path);
  }
  if (original) await page.setViewportSize(original);
  return paths;
}

/** The API, with the browser's session (cookie and CSRF token). */
export async function api<T>(page: Page, method: string, path: string, body?: unknown): Promise<T> {
  const csrf = (await page.context().cookies()).find((c) => c.name === "tremorlab_csrf")?.value ?? "";
  const r = await page.request.fetch(`/api/v1/${path}`, {
    method,
    headers: { "X-CSRF-Token": csrf, "Content-Type": "application/json" },
    data: body === undefined ? undefined : JSON.stringify(body),
  });
  if (!r.ok()) throw new Error(`${method} ${path}: ${r.status()} ${await r.text()}`);
  return (await r.json()) as T;
}

/** Upload a CSV recording through the API, with the browser's session (`fields`: the form's
 * other fields, patient_id or session_id); the stored recording. */
export async function uploadCsv(page: Page, name: string, csv: Buffer, fields: Record<string, string | number>): Promise<{ id: number }> {
  const csrf = (await page.context().cookies()).find((c) => c.name === "tremorlab_csrf")?.value ?? "";
  const form = Object.fromEntries(Object.entries(fields).map(([k, v]) => [k, String(v)]));
  const uploaded = await page.request.post("/api/v1/recordings", {
    headers: { "X-CSRF-Token": csrf },
    multipart: { file: { name, mimeType: "text/csv", buffer: csv }, ...form },
  });
  expect(uploaded.status(), await uploaded.text()).toBe(201);
  return (await uploaded.json()) as { id: number };
}

/** A new patient with this code and a live session of the virtual patient (6 Hz tremor at
 * 100 Hz; with ``fes``, closed-loop FES on the emulated stimulator): the session's id and the
 * patient's. */
export async function startVirtualSession(page: Page, code: string, fes: unknown = null): Promise<{ id: number; patientId: number }> {
  const patient = await api<{ id: number }>(page, "POST", "patients", { code });
  const started = await api<{ session_id: number }>(page, "POST", "live/sessions", {
    patient_id: patient.id,
    source: { kind: "virtual", protocol: "tlb", rate_hz: 100, tremor_hz: 6 },
    channel: null,
    task: "postural",
    side: "right",
    fes,
    notes: "",
  });
  return { id: started.session_id, patientId: patient.id };
}

/** The ParaDigMa recording (TSDF) as the .zip the upload takes. */
export function paradigmaZip(info: TestInfo): string {
  const src = resolve(here, "../../tests/data/paradigma_ppp/1.prepared_data/imu");
  const out = join(mkdtempSync(join(tmpdir(), "tl-zip-")), "paradigma_imu.zip");
  const files = readdirSync(src).map((f) => join(src, f));
  execFileSync(process.env.E2E_PYTHON ?? "python3", ["-m", "zipfile", "-c", out, ...files]);
  void info;
  return out;
}

/** Wait for the 3D arm's viser view to draw, and close viser's software-rendering notice
 * (this machine renders WebGL on the CPU). */
export async function armReady(page: Page): Promise<void> {
  const frame = page.getByTestId("arm-frame").contentFrame();
  await expect(frame.locator("canvas").first()).toBeVisible({ timeout: 30_000 });
  const notice = frame.locator(".mantine-Notification-root", { hasText: "Software WebGL" });
  try {
    await notice.waitFor({ timeout: 3000 });
    await notice.locator("button").first().click();
    await notice.waitFor({ state: "detached", timeout: 3000 });
  } catch {
    // no notice (a GPU), or it was gone already
  }
  await page.waitForTimeout(1000);
}
