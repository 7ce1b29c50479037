import { expect, type Page, test } from "@playwright/test";
import { api, shoot, signIn, startVirtualSession, user } from "./helpers";

test("a wrong password gets one clear sentence, the right one signs in", async ({ page }) => {
  await page.goto("/");
  await expect(page.getByRole("heading", { name: "Sign in to TremorLab" })).toBeVisible();
  await shoot(page, "sign-in");
  await page.getByLabel("User name").fill(user().username);
  await page.getByLabel("Password").fill("not the password");
  await page.getByRole("button", { name: "Sign in" }).click();
  await expect(page.getByRole("alert")).toHaveText("Wrong username or password.");
  await expect(page.getByLabel("Password")).toHaveValue("");
  await shoot(page, "sign-in-wrong-password");
  // The keyboard alone: Tab from the user name to the password, Enter signs in.
  await page.getByLabel("User name").focus();
  await page.keyboard.press("Tab");
  await expect(page.getByLabel("Password")).toBeFocused();
  await page.keyboard.type(user().password);
  await page.keyboard.press("Enter");
  await expect(page.getByRole("heading", { name: "Patients", level: 1 })).toBeVisible();
  await expect(page.getByText("E2E Clinician")).toBeVisible();
  // The keyboard starts at the page's content: the first Tab reaches its first control.
  await page.keyboard.press("Tab");
  await expect(page.getByRole("button", { name: "New patient" })).toBeFocused();
  await page.keyboard.press("Enter");
  await expect(page.getByLabel("Code (pseudonym)")).toBeVisible();
});

test("a session that ended on the server sends the page back to sign in, saying why", async ({ page }) => {
  await signIn(page);
  // End the browser session behind the page's back (as an expiry or a sign-out elsewhere would).
  const csrf = (await page.context().cookies()).find((c) => c.name === "tremorlab_csrf")!.value;
  const secret = (await page.context().cookies()).find((c) => c.name === "tremorlab_session")!;
  const other = await page.context().browser()!.newContext();
  await other.addCookies([{ ...secret }, { ...secret, name: "tremorlab_csrf", value: csrf, httpOnly: false }]);
  const r = await other.request.post(`${process.env.E2E_BASE_URL}/api/v1/auth/logout`, { headers: { "X-CSRF-Token": csrf } });
  expect(r.status()).toBe(204);
  await other.close();
  await page.getByLabel("Search by code").fill("X");
  await expect(page.getByText("The session has ended: sign in again. You will come back to this page.")).toBeVisible();
  await expect(page.getByRole("heading", { name: "Sign in to TremorLab" })).toBeVisible();
  await shoot(page, "sign-in-session-ended");
});

test("the sign-in ending during a live session leaves its e-stop, and the Esc key, on the sign-in screen", async ({ page, browser }) => {
  const FES = { current_ma: [20, 20], pw_min_us: [100, 100], pw_max_us: [300, 300], frequency_hz: 30 };
  await signIn(page);
  const { id } = await startVirtualSession(page, "KEY-0001", FES);
  // a second sign-in (another clinician's tablet) to check on the session and to end it
  const other = await browser.newContext({ baseURL: process.env.E2E_BASE_URL });
  const watcher = await other.newPage();
  await signIn(watcher);
  const fesState = async () => (await api<{ fes: { state: string } }>(watcher, "GET", `live/sessions/${id}`)).fes.state;
  try {
    await page.goto(`/#/live/${id}?arm=0`);
    await expect.poll(async () => (await api<{ tracking?: boolean }>(page, "GET", `live/sessions/${id}`)).tracking, { timeout: 30_000 }).toBe(true);
    await api(page, "POST", `live/sessions/${id}/fes/enable`, {});
    await expect(page.getByTestId("fes-state")).toHaveText("armed");
    // the page took the session's stop key while signed in
    await expect.poll(() => page.evaluate(() => sessionStorage.getItem("tremorlab.stopKeys") ?? "")).toContain(`"${id}"`);

    // the page's browser session ends behind its back (an expiry, a sign-out in another tab)
    const cookies = await page.context().cookies();
    const csrf = cookies.find((c) => c.name === "tremorlab_csrf")!.value;
    const secret = cookies.find((c) => c.name === "tremorlab_session")!;
    const ender = await browser.newContext();
    await ender.addCookies([{ ...secret }, { ...secret, name: "tremorlab_csrf", value: csrf, httpOnly: false }]);
    expect((await ender.request.post(`${process.env.E2E_BASE_URL}/api/v1/auth/logout`, { headers: { "X-CSRF-Token": csrf } })).status()).toBe(204);
    await ender.close();
    await expect(page.getByRole("heading", { name: "Sign in to TremorLab" })).toBeVisible({ timeout: 10_000 });

    // signed out, with stimulation on: the e-stop is still there, and it stops
    const strip = page.getByRole("region", { name: "Live sessions that may still be running, and their emergency stop" });
    await expect(strip).toContainText(`Live session ${id} may still be running: its stimulation can be stopped here without signing in.`);
    expect(await fesState()).toBe("armed");
    await shoot(page, "sign-in-with-estop");
    // the stop key goes to the stop listener too (its own port and process), which takes it
    const base = new URL(process.env.E2E_BASE_URL!).origin;
    const viaListener = () =>
      page.waitForResponse((r) => r.request().method() === "POST" && new URL(r.url()).origin !== base && r.url().endsWith(`/live/sessions/${id}/estop`));
    let listened = viaListener();
    await strip.getByTestId("estop").click();
    await expect(page.getByTestId("signed-out-estop-result")).toContainText("E-stop sent at");
    expect((await listened).status()).toBe(200);
    expect(await fesState()).toBe("estopped");

    // after a reload of the tab, from the keyboard
    await api(watcher, "POST", `live/sessions/${id}/estop/reset`, {});
    await api(watcher, "POST", `live/sessions/${id}/fes/enable`, {});
    expect(await fesState()).toBe("armed");
    await page.reload();
    await expect(strip).toBeVisible();
    await page.getByLabel("User name").focus();
    listened = viaListener(); // the tab kept the listener's origin (its lookup needs a sign-in)
    await page.keyboard.press("Escape");
    expect((await listened).status()).toBe(200);
    await expect.poll(fesState).toBe("estopped");
  } finally {
    await api(watcher, "POST", `live/sessions/${id}/stop`, {});
  }
  // the session has ended: the e-stop says so, and the strip goes once it knows
  await estopAfterTheEnd(page, id);
  await other.close();
});

async function estopAfterTheEnd(page: Page, id: number): Promise<void> {
  const strip = page.getByRole("region", { name: "Live sessions that may still be running, and their emergency stop" });
  await strip.getByTestId("estop").click();
  await expect(page.getByTestId("signed-out-estop-result")).toHaveText(`Session ${id} had already ended: nothing to stop.`);
  await expect(strip.getByTestId("estop")).toHaveCount(0);
  await expect(strip).toContainText("No live session is running any more.");
  expect(await page.evaluate(() => sessionStorage.getItem("tremorlab.stopKeys"))).toBe("{}");
}
