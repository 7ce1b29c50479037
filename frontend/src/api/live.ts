// Live sessions (docs/live.md): the REST calls and the stream's messages.

import { API, get, post, request } from "./client";
import type { Side, Task } from "./types";

export type LiveState = "previewing" | "recording" | "stopping" | "completed" | "failed";
export type SourceState = "connecting" | "streaming" | "stale" | "lost" | "closed";
export type FesState = "disarmed" | "armed" | "stopped" | "estopped";

export interface Port {
  path: string;
  description: string | null;
  serial_number: string | null;
  vid_pid: string | null;
}

export interface Sources {
  ports: Port[];
  virtual: boolean;
  protocols: string[];
}

export interface FesConfig {
  current_ma: [number, number];
  pw_min_us: [number, number];
  pw_max_us: [number, number];
  /** Hz, 10-100 (the API's default: 30) */
  frequency_hz?: number;
}

export interface LiveStart {
  patient_id: number;
  source:
    | { kind: "virtual"; protocol: string; rate_hz: number; seed?: number; tremor_hz?: number }
    | { kind: "serial"; port: string; protocol: string; rate_hz: number; baud?: number; stimulator_port?: string };
  channel: string | null;
  task: Task;
  side: Side | null;
  fes: FesConfig | null;
  notes: string;
}

export interface Counters {
  frames_good: number;
  checksum_failures: number;
  resyncs: number;
  sequence_gaps: number;
  /** The device's counter went backwards (it restarted); absent from servers before 2026-12-24. */
  device_restarts?: number;
  samples: number;
  missing_samples: number;
  /** Of the samples of the last second, the share missing (0 to 1; FES stops above 0.5);
   * absent from servers before 2026-12-24. */
  missing_fraction_recent?: number;
  updates_published: number;
  /** null in a stream update from a session in its own process (the REST status counts them) */
  viewers: number | null;
}

export interface LiveTrial {
  index: number;
  task: Task;
  side: Side | null;
  condition: string;
  start_s: number;
  end_s?: number | null;
}

export interface FesLimit {
  channel: number;
  muscle: string;
  current_ma: number;
  pw_min_us: number;
  pw_max_us: number;
}

export interface LiveStatus {
  session_id: number;
  patient_id: number;
  state: LiveState;
  source: { kind: string; port: string | null; protocol: string; rate_hz: number; device_rate_hz?: number | null; host_rate_hz?: number | null; rate_warning?: string | null; rate_advice?: string; state: SourceState; description?: string };
  channel: { name: string | null; unit: string | null } | null;
  recording: { path: string | null; samples: number; duration_s: number } | null;
  tracking?: boolean;
  error?: string | null;
  trial: LiveTrial | null;
  trials: LiveTrial[];
  fes: null | {
    enabled: boolean;
    state: FesState;
    stop_reason: string;
    /** The last stop was the clinician's own disable, not a fault (absent from older servers). */
    stop_requested?: boolean;
    /** The stimulator acknowledged the last stop (false: its own watchdog ends the output). */
    stop_confirmed?: boolean;
    stimulation_s: number;
    limits: FesLimit[];
    /** asked for, and what the device's timing gives (a RehaStim 2: 29.85 Hz for 30) */
    frequency_hz: number;
    delivered_frequency_hz: number;
  };
  counters: Counters;
  started_at: string;
}

export interface LiveResult extends LiveStatus {
  recording_id: number | null;
  notes?: string[];
  reports: { trial_index: number; report_id: number }[];
  attenuation: {
    trial_index: number;
    baseline_trial_index: number;
    task: string;
    power_pct: number | null;
    spectral_pct: number | null;
    /** What makes the figure less than it looks (stimulation in the baseline, or off for
     * part of the FES trial); absent in sessions stored before they were noted. */
    notes?: string[];
  }[];
}

export interface HelloMessage {
  type: "hello";
  session_id: number;
  status: LiveStatus;
  fs_hz: number;
  update_hz: number;
}

export interface UpdateMessage {
  type: "update";
  seq: number;
  session_id: number;
  t_s: number[];
  raw: number[];
  s_t: number[];
  s_v: number[];
  frequency_hz: number[];
  tremor_power: number[];
  amplitude: number[];
  angle_rad: number[];
  u: number[];
  pulse_width_us: number[];
  /** Empty until the tracker has an estimate; the FES keys only with a stimulator. */
  latest: {
    frequency_hz?: number | null;
    tremor_power?: number | null;
    amplitude?: number | null;
    amplitude_deg?: number | null;
    pulse_width_us?: number | null;
    u_f?: number | null;
    u_e?: number | null;
  };
  status: {
    state: LiveState;
    source: SourceState;
    fes: FesState | null;
    fes_enabled?: boolean;
    stop_reason: string;
    stop_requested?: boolean;
    stop_confirmed?: boolean;
    trial: number | null;
    recording?: boolean;
  };
  counters: Counters;
  channel?: { name: string | null; unit: string | null } | null;
  frame_host_unix_s: number | null;
}

export type EventKind =
  | "source_lost"
  | "source_resumed"
  | "stimulation_stopped"
  | "estop"
  | "trial_started"
  | "trial_ended"
  | "recording_started"
  | "session_stopped"
  | "rate_mismatch"
  | "sensor_fault";

export interface EventMessage {
  type: "event";
  kind: EventKind | string;
  message: string;
  t_s: number;
}

/** Sent before the server closes a stream it cannot serve (no such running session). */
export interface ErrorMessage {
  type: "error";
  message: string;
}

export type StreamMessage = HelloMessage | UpdateMessage | EventMessage | ErrorMessage;

const base = "live/sessions";
export const STOP_KEY_HEADER = "X-TremorLab-Stop-Key";
export const live = {
  sources: () => get<Sources>("live/sources"),
  list: () => get<LiveStatus[]>(base),
  start: (body: LiveStart) => post<LiveStatus>(base, body),
  status: (id: number) => get<LiveStatus>(`${base}/${id}`),
  record: (id: number) => post<LiveStatus>(`${base}/${id}/record`),
  startTrial: (id: number, body: { task: Task; side: Side; condition: string }) =>
    post<LiveStatus>(`${base}/${id}/trials`, body),
  endTrial: (id: number) => post<LiveStatus>(`${base}/${id}/trials/end`),
  fesEnable: (id: number) => post<LiveStatus>(`${base}/${id}/fes/enable`),
  fesDisable: (id: number) => post<LiveStatus>(`${base}/${id}/fes/disable`),
  /** With the session's stop key (docs/live.md) the e-stop needs no sign-in; its 401 then does
   * not end the page's sign-in (the key, not the sign-in, was refused). */
  estop: (id: number, stopKey?: string) =>
    request<LiveStatus>(`${base}/${id}/estop`, {
      method: "POST",
      body: {},
      headers: stopKey ? { [STOP_KEY_HEADER]: stopKey } : undefined,
      anonymous: Boolean(stopKey),
    }),
  /** A key that stops this session without a sign-in, until the session ends. */
  stopKey: (id: number) => post<{ session_id: number; stop_key: string }>(`${base}/${id}/stop-key`),
  /** Where e-stops go first: the stop listener's port on this host (docs/live.md). */
  stopListener: () => get<{ port: number | null }>("live/stop-listener"),
  /** The e-stop sent to the stop listener at `origin`, with the session's stop key if the tab
   * holds one (its 401 does not end the sign-in). */
  estopAt: (origin: string, id: number, stopKey?: string) =>
    request<LiveStatus>(`${origin}${API}/${base}/${id}/estop`, {
      method: "POST",
      body: {},
      headers: stopKey ? { [STOP_KEY_HEADER]: stopKey } : undefined,
      anonymous: true,
      credentials: "include",
    }),
  estopReset: (id: number) => post<LiveStatus>(`${base}/${id}/estop/reset`),
  stop: (id: number) => post<LiveResult>(`${base}/${id}/stop`),
};

/** The stream's WebSocket URL for a page served from `location`. */
export function streamUrl(sessionId: number, location: { protocol: string; host: string } = window.location): string {
  const scheme = location.protocol === "https:" ? "wss:" : "ws:";
  return `${scheme}//${location.host}/api/v1/live/${sessionId}/stream`;
}
