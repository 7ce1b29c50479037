// The patient's trend after a first visit (every report on one date): the dates shown are a
// fortnight either side of it, and the points sit in the middle of the chart, not against its
// left edge with an axis running years ahead (uPlot's own range for one date is 1000 days).

import { expect, test } from "@playwright/test";
import { api, signIn, uploadCsv } from "./helpers";

/** A CSV of a 5 Hz tremor on a gyroscope, 20 s at 100 Hz. */
function tremorCsv(): Buffer {
  const rows = ["time_s,gyro_x[deg/s],gyro_y[deg/s]"];
  for (let i = 0; i < 2000; i += 1) {
    const t = i / 100;
    rows.push(`${t.toFixed(2)},${(40 * Math.sin(2 * Math.PI * 5 * t) + 3 * Math.sin(i * 7.1)).toFixed(4)},${(5 * Math.cos(2 * Math.PI * 5 * t)).toFixed(4)}`);
  }
  return Buffer.from(`${rows.join("\n")}\n`);
}

test("one visit: the trend's dates are around it and its point is in the middle of the chart", async ({ page }) => {
  await signIn(page);
  const patient = await api<{ id: number }>(page, "POST", "patients", { code: "TREND-0001" });
  const recording = await uploadCsv(page, "visit.csv", tremorCsv(), { patient_id: patient.id });
  await api(page, "POST", `recordings/${recording.id}/reports`, {});

  await page.goto(`/#/patients/${patient.id}`);
  const chart = page.getByRole("img", { name: /^Peak frequency per task over time/ });
  await expect(chart).toBeVisible();
  await page.waitForTimeout(300);
  // Where the point is drawn: the pixels of its colour (the series of uploads without a task)
  // inside the plot (right of the y axis's labels, above the x axis's).
  const at = await chart.evaluate((el) => {
    const canvas = el.querySelector("canvas")!;
    const ctx = canvas.getContext("2d")!;
    const { width, height } = canvas;
    const px = ctx.getImageData(0, 0, width, height).data;
    const xs: number[] = [];
    const left = Math.round(width * 0.12);
    for (let y = 0; y < Math.round(height * 0.65); y += 1)
      for (let x = left; x < width; x += 1) {
        const i = 4 * (y * width + x);
        if (Math.abs(px[i] - 0x4b) < 12 && Math.abs(px[i + 1] - 0x56) < 12 && Math.abs(px[i + 2] - 0x66) < 12 && px[i + 3] > 200) xs.push(x);
      }
    return xs.length ? xs.reduce((a, b) => a + b, 0) / xs.length / width : null;
  });
  expect(at, "the point was not found on the chart").not.toBeNull();
  expect(at!).toBeGreaterThan(0.35);
  expect(at!).toBeLessThan(0.75);
});
