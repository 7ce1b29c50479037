// A uPlot chart in a Preact component: created once, resized with its container, given new
// data by setData. Charts are images to assistive technology (role="img" with a label); the
// numbers behind them are in the pages' tables and figures.

import { useEffect, useRef } from "preact/hooks";
import uPlot from "uplot";
import "uplot/dist/uPlot.min.css";

export interface ChartProps {
  /** Options without width (taken from the container). */
  options: Omit<uPlot.Options, "width">;
  data: uPlot.AlignedData;
  label: string;
  class?: string;
  /** Called with the chart once created (live charts keep it to update it themselves). */
  onCreate?: (chart: uPlot) => void;
}

export function Chart({ options, data, label, class: cls, onCreate }: ChartProps) {
  const ref = useRef<HTMLDivElement>(null);
  const chart = useRef<uPlot | null>(null);

  useEffect(() => {
    const el = ref.current;
    if (!el) return undefined;
    const width = Math.max(200, Math.floor(el.clientWidth || 600));
    const u = new uPlot({ ...options, width } as uPlot.Options, data, el);
    chart.current = u;
    onCreate?.(u);
    const observer = new ResizeObserver(() => {
      const w = Math.max(200, Math.floor(el.clientWidth));
      if (w && Math.abs(w - u.width) > 1) u.setSize({ width: w, height: options.height });
    });
    observer.observe(el);
    return () => {
      observer.disconnect();
      u.destroy();
      chart.current = null;
    };
    // The options are fixed for a chart's life; a new chart takes a new key.
    // eslint-disable-next-line react-hooks/exhaustive-deps
  }, []);

  useEffect(() => {
    chart.current?.setData(data);
  }, [data]);

  return <div ref={ref} class={`chart ${cls ?? ""}`} role="img" aria-label={label} />;
}

/** Axis defaults: legible labels, light grid, units in the axis label. */
export function axis(label: string, extra: Partial<uPlot.Axis> = {}): uPlot.Axis {
  return {
    label,
    labelSize: 20,
    labelFont: "600 13px system-ui, sans-serif",
    font: "12px system-ui, sans-serif",
    stroke: "#4b5666",
    grid: { stroke: "#e3e7ed", width: 1 },
    ticks: { stroke: "#d3d9e1", width: 1 },
    ...extra,
  };
}

/** Log-axis ticks, grid lines and labels at whole decades only (1e-3, 1e-2, ...). */
/** The widest span a log axis shows, in decades below its top. */
export const LOG_SPAN_DECADES = 12;

/** A log scale's range: whole decades around the data, at most `span` decades below its top.
 * A channel with nothing in it (an accelerometer axis held still: a PSD near 1e-39) stretched
 * the axis over 40 decades, and uPlot's log splits took 7 s of the page's one thread to lay
 * out, in which no click, no Esc key (the e-stop) and no request went out. */
export function logRange(min: number | null, max: number | null, span = LOG_SPAN_DECADES): [number, number] {
  const top = max !== null && Number.isFinite(max) && max > 0 ? max : 1;
  const floor = top / 10 ** span;
  const lo = min !== null && Number.isFinite(min) && min > floor ? min : floor;
  return [10 ** Math.floor(Math.log10(lo)), 10 ** Math.ceil(Math.log10(top))];
}

export function decades(extra: Partial<uPlot.Axis> = {}): Partial<uPlot.Axis> {
  const isDecade = (v: number) => v > 0 && Math.abs(Math.log10(v) - Math.round(Math.log10(v))) < 1e-6;
  const filter = (_u: uPlot, splits: number[]) => splits.map((v) => (isDecade(v) ? v : null));
  return {
    filter,
    grid: { stroke: "#e3e7ed", width: 1, filter },
    ticks: { stroke: "#d3d9e1", width: 1, filter },
    values: (_u, splits) => splits.map((v) => (v === null || !isDecade(v) ? "" : v >= 0.01 && v <= 1000 ? String(Number(v.toPrecision(1))) : v.toExponential(0))),
    ...extra,
  };
}

/** A tick's label that keeps small values: uPlot's own labels have at most three decimals, so
 * a tremor power axis at 0, 5e-5 and 1e-4 read "0", "0", "0". */
export function tickLabel(v: number | null): string {
  if (v === null || !Number.isFinite(v)) return "";
  if (v === 0) return "0";
  const abs = Math.abs(v);
  if (abs < 1e-3 || abs >= 1e6) return Number(v.toPrecision(3)).toExponential().replace("e+", "e");
  return String(Number(v.toPrecision(6)));
}

/** Linear-axis labels by tickLabel. */
export function smallValues(): Partial<uPlot.Axis> {
  return { values: (_u, splits) => splits.map((v) => tickLabel(v)) };
}
