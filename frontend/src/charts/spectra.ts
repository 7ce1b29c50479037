// The report's spectra grouped by sensor (accelerometer, gyroscope, EMG...), each group with
// the channel whose peak and half-power band the plot marks.

import type { ChannelResult, ReportResult } from "../api/types";
import { CHANNEL_COLOURS } from "./palette";

export interface SpectrumLine {
  name: string;
  psd: (number | null)[];
  colour: string;
  principal: boolean;
}

export interface SpectrumGroup {
  kind: string;
  title: string;
  unit: string;
  lines: SpectrumLine[];
  marked: ChannelResult | null;
}

const TITLES: Record<string, string> = { acc: "Accelerometer", gyro: "Gyroscope", emg: "EMG", angle: "Angle" };

function snr(c: ChannelResult): number {
  return c.peak_snr_db ?? -Infinity;
}

/** The channel to mark in a group: the report's dominant one if it is of the group, else its
 * principal axis (of two sensors, two wrists: the one with the most band power, as the report
 * picks), else the best detected tremor, else the highest SNR. */
export function markedChannel(channels: ChannelResult[], principal: ChannelResult[], dominant?: string | null): ChannelResult | null {
  const withPeak = (cs: ChannelResult[]) => cs.filter((c) => c.peak_frequency_hz !== null);
  const named = withPeak([...principal, ...channels]).find((c) => c.name === dominant);
  if (named) return named;
  const p = withPeak(principal);
  if (p.length) return p.reduce((a, b) => ((b.band_power ?? -Infinity) > (a.band_power ?? -Infinity) ? b : a));
  const all = withPeak(channels);
  const detected = all.filter((c) => c.tremor_detected);
  const pool = detected.length ? detected : all;
  return pool.length ? pool.reduce((a, b) => (snr(b) > snr(a) ? b : a)) : null;
}

export function spectrumGroups(result: ReportResult): SpectrumGroup[] {
  const spectra = result.spectra;
  if (!spectra || !spectra.frequency_hz?.length) return [];
  const kinds = [...new Set([...result.channels, ...result.principal_axes].map((c) => c.kind))];
  const groups = kinds.map((kind) => {
    const channels = result.channels.filter((c) => c.kind === kind && spectra.psd[c.name]);
    const principal = result.principal_axes.filter((c) => c.kind === kind && spectra.psd[c.name]);
    const members = [...principal, ...channels];
    const positive = (v: number) => (v > 0 && Number.isFinite(v) ? v : null); // a log axis
    const lines = members.map((c, i) => ({
      name: c.name,
      psd: spectra.psd[c.name].map(positive),
      colour: CHANNEL_COLOURS[i % CHANNEL_COLOURS.length],
      principal: principal.includes(c),
    }));
    const units = [...new Set(members.map((c) => spectra.psd_unit[c.name]).filter(Boolean))];
    return {
      kind,
      title: TITLES[kind] ?? kind,
      unit: units.join(", "),
      lines,
      marked: markedChannel(channels, principal, result.dominant.channel),
    };
  });
  const dominantKind = [...result.principal_axes, ...result.channels].find((c) => c.name === result.dominant.channel)?.kind;
  return groups.filter((g) => g.lines.length).sort((a, b) => Number(b.kind === dominantKind) - Number(a.kind === dominantKind));
}
