// The longitudinal view's data: one series per task and trial condition (and per unit, where the
// reports' units differ) over the sessions' dates, on a shared x axis (uPlot's aligned data), with gaps where a
// series has no report at that instant.

import type { LongitudinalPoint } from "../api/types";

export type Metric = "peak_frequency_hz" | "band_power" | "amplitude";

export interface LongitudinalSeries {
  /** Unix seconds, ascending, one per distinct instant. */
  xs: number[];
  /** The task of each series (a task appears once per condition and unit its reports are in). */
  tasks: string[];
  /** The trial condition of each series ("baseline", "fes", ...; "" for reports without one). */
  conditions: string[];
  /** The unit of each series' values. */
  seriesUnits: string[];
  /** Per series, the value at each x (null where that series has none). */
  ys: (number | null)[][];
  /** The unit(s) of the metric across the points ("Hz" for the frequency). */
  units: string[];
}

export function longitudinalSeries(points: LongitudinalPoint[], metric: Metric): LongitudinalSeries {
  const usable = points.filter((p) => p[metric] !== null && p[metric] !== undefined && !Number.isNaN(Date.parse(p.at)));
  const unitOf = (p: LongitudinalPoint) =>
    metric === "peak_frequency_hz" ? "Hz" : metric === "band_power" ? p.band_power_unit ?? "" : p.amplitude_unit ?? "";
  const units = [...new Set(usable.map(unitOf))];
  const xs = [...new Set(usable.map((p) => Date.parse(p.at) / 1000))].sort((a, b) => a - b);
  const index = new Map(xs.map((x, i) => [x, i]));
  // A series per task, condition and unit: values in different units, and a baseline's and a
  // treated trial's (FES, TMD) of one session, are neither averaged nor joined (their mean had
  // stood as the session's one point, neither untreated nor treated).
  const keyOf = (p: LongitudinalPoint) => JSON.stringify([p.task ?? "unassigned", p.condition ?? "", units.indexOf(unitOf(p))]);
  const keys = [...new Set(usable.map(keyOf))].sort();
  const parsed = keys.map((k) => JSON.parse(k) as [string, string, number]);
  const sums = keys.map(() => xs.map(() => 0));
  const counts = keys.map(() => xs.map(() => 0));
  for (const p of usable) {
    const k = keys.indexOf(keyOf(p));
    const i = index.get(Date.parse(p.at) / 1000)!;
    // Several reports of one series at one instant (channels, trials): show their mean.
    sums[k][i] += p[metric] as number;
    counts[k][i] += 1;
  }
  const ys = sums.map((row, k) => row.map((sum, i) => (counts[k][i] ? sum / counts[k][i] : null)));
  return { xs, tasks: parsed.map(([t]) => t), conditions: parsed.map(([, c]) => c), seriesUnits: parsed.map(([, , u]) => units[u]), ys, units };
}
