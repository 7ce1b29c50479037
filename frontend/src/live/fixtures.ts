// Test fixtures of the live stream (used by the unit tests only).

import type { UpdateMessage } from "../api/live";

/** An update with the points at times `t` (s), every field filled. */
export function update(seq: number, t: number[], extra: Partial<UpdateMessage> = {}): UpdateMessage {
  const col = (f: (x: number) => number) => t.map(f);
  return {
    type: "update",
    seq,
    session_id: 1,
    t_s: t,
    raw: col((x) => Math.sin(x)),
    s_t: col((x) => 0.9 * Math.sin(x)),
    s_v: col(() => 0),
    frequency_hz: col(() => 5),
    tremor_power: col(() => 0.01),
    amplitude: col(() => 0.2),
    angle_rad: col(() => 0),
    u: col(() => 0),
    pulse_width_us: col(() => 0),
    latest: { frequency_hz: 5, tremor_power: 0.01, amplitude: 0.2, amplitude_deg: null, pulse_width_us: 0, u_f: 0, u_e: 0 },
    status: { state: "recording", source: "streaming", fes: null, stop_reason: "", trial: null },
    counters: {
      frames_good: 0,
      checksum_failures: 0,
      resyncs: 0,
      sequence_gaps: 0,
      samples: 0,
      missing_samples: 0,
      missing_fraction_recent: 0,
      updates_published: seq,
      viewers: 1,
    },
    frame_host_unix_s: 0,
    ...extra,
  };
}
