// The API's payloads, as docs/api.md and /openapi.json describe them (SI units, unit in the name).

export type Role = "admin" | "clinician" | "viewer";
export type Task = "rest" | "postural" | "kinetic" | "custom";
export type Side = "left" | "right" | "both";
export type Sex = "female" | "male" | "other" | "unknown";
export type Hand = "left" | "right" | "ambidextrous" | "unknown";
export type SessionStatus = "live" | "completed" | "interrupted" | "imported";

export const TASKS: Task[] = ["rest", "postural", "kinetic", "custom"];
export const SIDES: Side[] = ["right", "left", "both"];

export interface Page<T> {
  items: T[];
  total: number;
  limit: number;
  offset: number;
}

export interface User {
  id: number;
  username: string;
  full_name: string | null;
  role: Role;
  is_active: boolean;
}

export interface Me {
  user: User;
  auth: "session" | "token";
  csrf_token: string | null;
}

export interface Patient {
  id: number;
  code: string;
  year_of_birth: number | null;
  sex: Sex;
  body_mass_kg: number | null;
  height_m: number | null;
  dominant_hand: Hand;
  diagnosis: string | null;
  notes: string | null;
  created_at: string;
}

export interface ClinicalSession {
  id: number;
  patient_id: number;
  clinician_id: number | null;
  started_at: string;
  ended_at: string | null;
  status: SessionStatus;
  device: string | null;
  notes: string | null;
  /** What a live session left when it stopped (docs/live.md). */
  summary?: SessionSummary | null;
}

export interface SessionSummary {
  recording_id?: number | null;
  reports?: { trial_index: number; report_id: number }[];
  attenuation?: Attenuation[];
  notes?: string[];
  interrupted?: boolean;
}

/** The FES trials' attenuation of a live session (its attenuation rows for one report). */
export function attenuationFor(summary: SessionSummary | null | undefined, reportId: number): Attenuation[] {
  const index = summary?.reports?.find((r) => r.report_id === reportId)?.trial_index;
  if (index === undefined) return [];
  return (summary?.attenuation ?? []).filter((a) => a.trial_index === index || a.baseline_trial_index === index);
}

export interface Trial {
  id: number;
  session_id: number;
  recording_id: number | null;
  task: Task;
  task_label: string | null;
  side: Side | null;
  condition: string;
  start_s: number | null;
  end_s: number | null;
}

export interface Channel {
  name: string;
  unit: string;
  si_unit: string;
  kind: string;
}

export interface Recording {
  id: number;
  patient_id: number | null;
  session_id: number | null;
  source: "upload" | "live";
  format: string;
  original_name: string;
  size_bytes: number;
  fs_hz: number;
  n_samples: number;
  duration_s: number;
  channels: Channel[];
  start_time: string | null;
  created_at: string;
}

export interface ReportSummary {
  id: number;
  recording_id: number;
  trial_id: number | null;
  dominant_channel: string | null;
  peak_frequency_hz: number | null;
  band_power: number | null;
  band_power_unit: string | null;
  amplitude: number | null;
  amplitude_unit: string | null;
  tremor_detected: boolean | null;
  created_at: string;
  /** Made for its trial before the trial's span or recording changed (absent from servers
   * before 2026-12-24): it describes the span in its parameters, no longer the trial. */
  superseded?: boolean;
  /** The version of the analysis that made it (tremorlab.analysis; absent from older servers). */
  analysis_version?: number;
  /** Made by an older analysis than the server's: its figures may differ from a report made now. */
  outdated?: boolean;
}

type Band = [number | null, number | null];

export interface ChannelResult {
  name: string;
  unit: string;
  si_unit: string;
  kind: string;
  peak_frequency_hz: number | null;
  peak_power: number | null;
  peak_power_unit: string;
  peak_snr_db: number | null;
  peak_prominence_db: number | null;
  tremor_detected: boolean;
  half_power_band_hz: Band | null;
  damping_ratio: number | null;
  damping_ratio_corrected: number | null;
  harmonics_hz: number[];
  band_power: number | null;
  band_power_unit: string;
  rms: number | null;
  rms_unit: string;
  amplitude: number | null;
  amplitude_unit: string;
  sensor?: string;
  band_power_fraction?: number;
}

export interface ReportResult {
  schema_version: number;
  recording: {
    duration_s: number;
    fs_hz: number;
    n_samples: number;
    start_time: string | null;
    channels: Channel[];
    source: { name: string; sha256?: string };
  };
  analysis: {
    fs_hz: number;
    input_fs_hz: number;
    highpass_hz: number;
    window: string;
    nperseg: number;
    overlap: number;
    window_s: number;
    frequency_resolution_hz: number;
    tremor_band_hz: [number, number];
    analysis_band_hz: [number, number];
  };
  channels: ChannelResult[];
  principal_axes: ChannelResult[];
  dominant: {
    channel: string | null;
    peak_frequency_hz: number | null;
    half_power_band_hz: Band | null;
    damping_ratio: number | null;
    harmonics_hz: number[];
    amplitude: number | null;
    amplitude_unit: string | null;
    band_power: number | null;
    band_power_unit: string | null;
    peak_snr_db: number | null;
    tremor_detected: boolean;
  };
  coherence: { emg: string; acc: string; frequency_hz: number; value: number }[];
  frequency_over_time: {
    times_s: number[];
    frequency_hz: (number | null)[];
    snr_db: (number | null)[];
    tremor: boolean[];
    window_s: number;
  } | null;
  tremor_time_fraction: number | null;
  spectra?: {
    frequency_hz: number[];
    psd: Record<string, number[]>;
    psd_unit: Record<string, string>;
  };
  notes: string[];
}

export interface Report extends ReportSummary {
  params: Record<string, unknown>;
  result: ReportResult;
  cached: boolean;
}

export interface Attenuation {
  trial_index: number;
  baseline_trial_index: number;
  task: string;
  power_pct: number | null;
  spectral_pct: number | null;
  /** What makes the figure less than it looks; absent in sessions stored before. */
  notes?: string[];
}

export interface LongitudinalPoint {
  at: string;
  report_id: number;
  recording_id: number;
  session_id: number | null;
  task: Task | null;
  side: Side | null;
  condition: string | null;
  channel: string | null;
  peak_frequency_hz: number | null;
  band_power: number | null;
  band_power_unit: string | null;
  amplitude: number | null;
  amplitude_unit: string | null;
  tremor_detected: boolean | null;
}

export interface TmdRequest {
  body_mass_kg?: number;
  height_m?: number;
  n: number;
  mass_ratio: number;
  segment: "forearm" | "palm";
  position: number;
}

export interface Tmd {
  mass_g: number;
  stiffness_n_per_m: number;
  damping_ns_per_m: number;
  frequency_hz: number;
  damping_ratio: number;
  segment: "forearm" | "palm";
  position_mm: number;
}

export interface TmdResult {
  tmds: Tmd[];
  predicted_reduction_pct: number;
  peak_frequency_hz: number;
  band_hz: [number, number];
  mass_ratio: number;
  total_mass_g: number;
  n: number;
  segment: "forearm" | "palm";
  position_fraction: number;
  sensitivity: {
    frequency_offset_hz: number;
    reduction_pct_if_lower: number | null;
    reduction_pct_if_higher: number | null;
    text: string;
  };
  response: {
    frequency_hz: number[];
    before_rad_per_n_m: number[];
    after_rad_per_n_m: number[];
    output: string;
  };
  anthropometry: { source: string; total_mass_kg: number };
  assumptions: string[];
}

export interface TmdRecommendation {
  id: number;
  report_id: number;
  parameters: TmdRequest & { body_mass_kg: number; height_m: number };
  result: TmdResult;
  created_at: string;
}

export interface Viz {
  available: boolean;
  url: string | null;
  mode: "idle" | "live" | "tmd";
  session_id: number | null;
  recommendation_id: number | null;
  exaggeration: number;
  updates_shown: number;
  status: string;
  detail: string | null;
}
