// The live page's buffers: every point of every update is kept (up to the capacity), in rings
// the charts read without copying, plus the x range each frame shows.

import type { UpdateMessage } from "../api/live";
import { Ring } from "./ring";

export const FIELDS = ["raw", "s_t", "frequency_hz", "tremor_power", "amplitude", "pulse_width_us"] as const;
export type Field = (typeof FIELDS)[number];

export interface ClinicalUnit {
  /** Unit of the clinical amplitude ("deg", "cm", or the channel's unit). */
  unit: string;
  /** Unit the raw signal and tremor estimate are shown in ("deg/s" for rad/s) and the factor. */
  signalUnit: string;
  signalScale: number;
  /** Clinical amplitude from the tracked amplitude (channel unit) and the frequency (Hz). */
  convert: (amplitude: number, frequencyHz: number) => number;
}

/**
 * How a tracked amplitude becomes the clinician's one (as the reports do): an angular rate
 * |ω| in rad/s is an angle |ω| / (2π f) in degrees; an acceleration |a| in m/s² is a
 * displacement |a| / (2π f)² in cm; an angle in rad is shown in degrees.
 */
export function clinicalUnit(channelUnit: string | null | undefined): ClinicalUnit {
  const u = (channelUnit ?? "").replace(/\s/g, "");
  const w = (f: number) => 2 * Math.PI * f;
  const deg = 180 / Math.PI;
  if (u === "rad/s")
    return { unit: "deg", signalUnit: "deg/s", signalScale: deg, convert: (a, f) => (f > 0 ? (a / w(f)) * deg : Number.NaN) };
  if (u === "m/s²" || u === "m/s^2" || u === "m/s2")
    return { unit: "cm", signalUnit: "m/s²", signalScale: 1, convert: (a, f) => (f > 0 ? (a / (w(f) * w(f))) * 100 : Number.NaN) };
  if (u === "rad") return { unit: "deg", signalUnit: "deg", signalScale: deg, convert: (a) => a * deg };
  return { unit: channelUnit || "", signalUnit: channelUnit || "", signalScale: 1, convert: (a) => a };
}

const num = (v: number | null | undefined) => (v === null || v === undefined ? Number.NaN : v);

/**
 * Every point of the stream, in rings: the raw signal and the tremor estimate in the display
 * unit (deg/s for a gyroscope), the frequency (Hz), the tremor power (SI unit²), the tracked
 * amplitude (SI), the clinical amplitude (deg or cm) and the pulse width (µs).
 */
export class LiveData {
  readonly t: Ring;
  readonly series: Record<Field, Ring>;
  /** Clinical amplitude (deg or cm), per point. */
  readonly amplitudeClinical: Ring;
  clinical: ClinicalUnit;
  /** Wall time (ms, performance clock) when the newest point arrived. */
  lastArrivalMs = Number.NaN;
  points = 0;
  version = 0;

  constructor(capacity: number, channelUnit: string | null = null) {
    this.t = new Ring(capacity);
    this.series = Object.fromEntries(FIELDS.map((f) => [f, new Ring(capacity)])) as Record<Field, Ring>;
    this.amplitudeClinical = new Ring(capacity);
    this.clinical = clinicalUnit(channelUnit);
  }

  /** Capacity for `seconds` of a stream of `fsHz` decimated to at most 50 points per update. */
  static capacityFor(seconds: number, fsHz: number, updateHz = 30): number {
    const pointsPerS = Math.min(fsHz > 0 ? fsHz : 100, 50 * (updateHz > 0 ? updateHz : 30));
    return Math.max(64, Math.ceil(seconds * pointsPerS * 1.1 - 1e-9));
  }

  /** Append every point of `update`; points that go back in time (a restarted source) reset. */
  push(update: UpdateMessage, arrivalMs: number): void {
    const n = update.t_s?.length ?? 0;
    for (let i = 0; i < n; i += 1) {
      const t = update.t_s[i];
      if (!Number.isFinite(t)) continue;
      if (this.t.length && t < this.t.last()) this.clear();
      this.t.push(t);
      for (const f of FIELDS) {
        const column = update[f] as (number | null)[] | undefined;
        const scale = f === "raw" || f === "s_t" ? this.clinical.signalScale : 1;
        this.series[f].push(num(column?.[i]) * scale);
      }
      this.amplitudeClinical.push(this.clinical.convert(num(update.amplitude?.[i]), num(update.frequency_hz?.[i])));
      this.points += 1;
    }
    if (n) {
      this.lastArrivalMs = arrivalMs;
      this.version += 1;
    }
  }

  clear(): void {
    this.t.clear();
    for (const f of FIELDS) this.series[f].clear();
    this.amplitudeClinical.clear();
  }

  /**
   * The x range to show at wall time `nowMs`: the last `windowS` seconds ending at the newest
   * point's time plus the wall time since it arrived (so the charts scroll smoothly between
   * updates), running ahead by at most `maxLeadS`.
   */
  xRange(nowMs: number, windowS: number, maxLeadS = 0.1): [number, number] {
    const last = this.t.last();
    if (!Number.isFinite(last)) return [0, windowS];
    const lead = Number.isFinite(this.lastArrivalMs) ? Math.min(maxLeadS, Math.max(0, (nowMs - this.lastArrivalMs) / 1000)) : 0;
    const right = last + lead;
    return [right - windowS, right];
  }
}

/**
 * A y range for `values[from, to)` that moves little from frame to frame: the data's min and
 * max, widened to at least `minSpan`, padded by 8%, then rounded outwards to half-decades of
 * the span (so it changes in steps, not every frame). With `zero`, the range includes 0 and a
 * non-negative quantity starts at 0.
 */
export function yRange(values: ArrayLike<number>, from: number, to: number, minSpan: number, zero = false): [number, number] {
  let lo = Infinity;
  let hi = -Infinity;
  for (let i = Math.max(0, from); i < Math.min(values.length, to); i += 1) {
    const v = values[i];
    if (v < lo) lo = v;
    if (v > hi) hi = v;
  }
  if (!Number.isFinite(lo) || !Number.isFinite(hi)) return zero ? [0, minSpan] : [-minSpan / 2, minSpan / 2];
  if (zero) {
    lo = Math.min(lo, 0);
    hi = Math.max(hi, 0);
  }
  if (hi - lo < minSpan) {
    if (zero && lo === 0) hi = minSpan;
    else {
      const mid = (hi + lo) / 2;
      lo = mid - minSpan / 2;
      hi = mid + minSpan / 2;
    }
  }
  const span = hi - lo;
  const step = 10 ** Math.floor(Math.log10(span)) / 2;
  const round = (k: number) => Number((k * step).toPrecision(12));
  const top = round(Math.ceil((hi + 0.08 * span) / step));
  const bottom = zero && lo === 0 ? 0 : round(Math.floor((lo - 0.08 * span) / step));
  return [bottom, top];
}

/** Index of the first value >= x in sorted `xs` (binary search). */
export function lowerBound(xs: ArrayLike<number>, x: number): number {
  let lo = 0;
  let hi = xs.length;
  while (lo < hi) {
    const mid = (lo + hi) >> 1;
    if (xs[mid] < x) lo = mid + 1;
    else hi = mid;
  }
  return lo;
}

/** Points further apart than this are not joined: the sensor was away in between. */
export const MAX_STEP_S = 0.25;

/**
 * Where a line must break in `[from, to)`: the time spans [t_a, t_b] between consecutive
 * drawn points more than `maxStepS` apart (a sensor lost for longer than the tracker steps
 * over sends no points at all), and around missing values (NaN: a short gap). Without them the
 * charts drew straight lines through an outage, a raw signal and a tremor frequency where none
 * was measured. Sorted, not overlapping.
 */
export function gapsIn(t: ArrayLike<number>, y: ArrayLike<number>, from: number, to: number, maxStepS = MAX_STEP_S): [number, number][] {
  const gaps: [number, number][] = [];
  let prev = -1; // the last index with a value
  let missing = false; // values missing since it
  for (let i = Math.max(0, from); i < Math.min(t.length, y.length, to); i += 1) {
    if (!Number.isFinite(y[i])) {
      missing = true;
      continue;
    }
    if (prev >= 0 && (missing || t[i] - t[prev] > maxStepS)) {
      const last = gaps[gaps.length - 1];
      if (last && last[1] === t[prev]) last[1] = t[i];
      else gaps.push([t[prev], t[i]]);
    }
    prev = i;
    missing = false;
  }
  return gaps;
}
