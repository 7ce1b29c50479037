// The API's interactive docs (/docs) on a network without internet access: every request to
// another host is refused, and Swagger UI still shows the API (its files come from the server).

import { expect, test } from "@playwright/test";
import { join } from "node:path";
import { SCREENSHOTS } from "./helpers";

test("the API docs work without internet access", async ({ page, baseURL }) => {
  const own = new URL(baseURL!).host;
  const elsewhere: string[] = [];
  await page.route("**/*", (route) => {
    const url = new URL(route.request().url());
    if (url.host === own) return route.continue();
    elsewhere.push(url.href);
    return route.abort("internetdisconnected");
  });
  await page.goto("/docs");
  await expect(page.locator(".swagger-ui .info .title")).toContainText("TremorLab");
  const listPatients = page.locator(".opblock-summary-path", { hasText: /^\/api\/v1\/patients$/ }).first();
  await expect(listPatients).toBeVisible();
  await page.screenshot({ path: join(SCREENSHOTS, "api-docs-1280x800.png"), fullPage: true });
  expect(elsewhere).toEqual([]);
});
