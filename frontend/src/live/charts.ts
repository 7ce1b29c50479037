// The live charts: uPlot instances that read the LiveData rings directly and are redrawn on
// every animation frame while the stream moves (the x window scrolls with wall time between
// updates, so motion stays smooth at the display's rate). The first chart's draw hook feeds
// the frame-rate and latency meters.

import uPlot from "uplot";
import { axis, smallValues } from "../charts/Chart";
import { type Field, gapsIn, type LiveData, lowerBound, yRange } from "./data";
import type { FpsMeter, LatencyMeter } from "./stats";

export interface LiveSeriesDef {
  field: Field | "amplitude_clinical";
  label: string;
  colour: string;
  width?: number;
}

export interface LiveChartDef {
  key: string;
  title: string;
  unit: string;
  series: LiveSeriesDef[];
  /** Smallest y span shown (so noise does not fill the chart). */
  minSpan: number;
  /** Include 0 (non-negative quantities start at 0). */
  zero: boolean;
  height: number;
}

export interface Marker {
  t_s: number;
  label: string;
  kind: "start" | "end" | "event";
}

/** The row (0, 1, ...) of each label so that no two in a row overlap: each label goes to the
 * first row free over its span [x0, x1] (a trial's start and a stop close together were
 * printed over each other: "3: posturstim. stopped"). At most `rows` rows; past them, the
 * last. */
export function labelRows(spans: [number, number][], rows = 3, gap = 4): number[] {
  const ends: number[] = []; // per row, the right edge of its last label
  return spans.map(([x0, x1]) => {
    let row = ends.findIndex((end) => x0 >= end + gap);
    if (row < 0) row = ends.length < rows ? ends.length : rows - 1;
    ends[row] = Math.max(ends[row] ?? -Infinity, x1);
    return row;
  });
}

function markerPlugin(markers: () => Marker[]): uPlot.Plugin {
  return {
    hooks: {
      draw: [
        (u: uPlot) => {
          const list = markers();
          if (!list.length) return;
          const { ctx } = u;
          const { left, top, width, height } = u.bbox;
          const min = u.scales.x.min ?? 0;
          const max = u.scales.x.max ?? 0;
          ctx.save();
          ctx.textAlign = "left";
          ctx.textBaseline = "alphabetic";
          ctx.font = `600 ${11 * devicePixelRatio}px system-ui, sans-serif`;
          const dpr = devicePixelRatio;
          const shown = list.filter((m) => m.t_s >= min && m.t_s <= max).sort((a, b) => a.t_s - b.t_s);
          const placed = shown.map((m) => {
            const x = u.valToPos(m.t_s, "x", true);
            const w = m.label ? ctx.measureText(m.label).width : 0;
            const tx = x + 4 * dpr + w > left + width ? x - 4 * dpr - w : x + 4 * dpr;
            return { m, x, tx, w };
          });
          const rows = labelRows(placed.map((p): [number, number] => [p.tx, p.tx + p.w]), 3, 4 * dpr);
          placed.forEach(({ m, x, tx }, i) => {
            ctx.strokeStyle = m.kind === "event" ? "#b0211b" : "#13294b";
            ctx.lineWidth = 1.5 * dpr;
            ctx.setLineDash(m.kind === "end" ? [4 * dpr, 3 * dpr] : []);
            ctx.beginPath();
            ctx.moveTo(x, top);
            ctx.lineTo(x, top + height);
            ctx.stroke();
            if (m.label) {
              ctx.fillStyle = ctx.strokeStyle;
              ctx.fillText(m.label, tx, top + (12 + 13 * rows[i]) * dpr);
            }
          });
          ctx.restore();
        },
      ],
    },
  };
}

/** uPlot's gaps (canvas x pixel spans the line is clipped out of): a sensor outage and missing
 * values (the rings are typed arrays, so a gap cannot be a null). */
const breakAtGaps: uPlot.Series.GapsRefiner = (u, seriesIdx, idx0, idx1, nullGaps) => {
  const t = u.data[0] as ArrayLike<number>;
  const y = u.data[seriesIdx] as unknown as ArrayLike<number>;
  const found = gapsIn(t, y, idx0, idx1 + 1).map(([a, b]) => [u.valToPos(a, "x", true), u.valToPos(b, "x", true)] as [number, number]);
  return found.length ? [...nullGaps, ...found].sort((p, q) => p[0] - q[0]) : nullGaps;
};

export interface LiveChartsOptions {
  data: () => LiveData;
  windowS: () => number;
  markers: () => Marker[];
  fps: FpsMeter;
  latency: LatencyMeter;
  onDraw?: () => void;
}

export class LiveCharts {
  private charts: { def: LiveChartDef; u: uPlot; el: HTMLElement }[] = [];
  private frame = 0;
  private lastKey = "";
  private observer: ResizeObserver;
  draws = 0;

  constructor(
    defs: LiveChartDef[],
    elements: HTMLElement[],
    private readonly opts: LiveChartsOptions,
  ) {
    this.observer = new ResizeObserver(() => this.resize());
    defs.forEach((def, i) => {
      const el = elements[i];
      const u = new uPlot(
        {
          width: Math.max(240, el.clientWidth || 600),
          height: def.height,
          legend: { show: false },
          cursor: { show: false },
          pxAlign: false,
          scales: { x: { time: false, auto: false }, y: { auto: false } },
          axes: [
            axis(i === defs.length - 1 ? "Time (s)" : "", { size: i === defs.length - 1 ? 44 : 28, labelSize: i === defs.length - 1 ? 20 : 0 }),
            axis(def.unit, { size: 64, labelSize: 18, ...smallValues() }),
          ],
          series: [{}, ...def.series.map((s) => ({ label: s.label, stroke: s.colour, width: s.width ?? 1.5, spanGaps: false, gaps: breakAtGaps }))],
          plugins: [markerPlugin(opts.markers)],
          hooks:
            i === 0
              ? {
                  draw: [
                    () => {
                      this.draws += 1;
                      opts.fps.tick(performance.now());
                      opts.latency.drawn(Date.now());
                      opts.onDraw?.();
                    },
                  ],
                }
              : {},
        },
        [[], ...def.series.map(() => [])],
        el,
      );
      this.charts.push({ def, u, el });
      this.observer.observe(el);
    });
    const loop = () => {
      this.draw();
      this.frame = requestAnimationFrame(loop);
    };
    this.frame = requestAnimationFrame(loop);
  }

  private resize(): void {
    for (const c of this.charts) {
      const w = Math.max(240, Math.floor(c.el.clientWidth));
      if (Math.abs(w - c.u.width) > 1) c.u.setSize({ width: w, height: c.def.height });
    }
    this.lastKey = "";
  }

  /** One frame: new x window (and data when it changed) for every chart; skipped when idle. */
  draw(now = performance.now()): void {
    const data = this.opts.data();
    const windowS = this.opts.windowS();
    const [x0, x1] = data.xRange(now, windowS);
    const key = `${data.version}:${x0.toFixed(4)}:${windowS}`;
    if (key === this.lastKey) return;
    this.lastKey = key;
    const t = data.t.view();
    const i0 = lowerBound(t, x0);
    for (const { def, u } of this.charts) {
      const ys = def.series.map((s) => (s.field === "amplitude_clinical" ? data.amplitudeClinical.view() : data.series[s.field].view()));
      let lo = Infinity;
      let hi = -Infinity;
      for (const y of ys) {
        const [a, b] = yRange(y, i0, t.length, def.minSpan, def.zero);
        lo = Math.min(lo, a);
        hi = Math.max(hi, b);
      }
      u.batch(() => {
        u.setData([t, ...ys] as unknown as uPlot.AlignedData, false);
        u.setScale("x", { min: x0, max: x1 });
        u.setScale("y", { min: lo, max: hi });
      });
    }
  }

  /** Redraw now (markers changed). */
  invalidate(): void {
    this.lastKey = "";
  }

  destroy(): void {
    cancelAnimationFrame(this.frame);
    this.observer.disconnect();
    for (const c of this.charts) c.u.destroy();
    this.charts = [];
  }
}
