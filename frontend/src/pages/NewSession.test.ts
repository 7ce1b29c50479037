import { describe, expect, it } from "vitest";
import type { LiveStatus } from "../api/live";
import { flowCheck } from "./NewSession";

const status = (state: LiveStatus["source"]["state"], frames: number, samples: number): LiveStatus =>
  ({
    session_id: 1,
    patient_id: 1,
    state: "previewing",
    source: { kind: "virtual", port: "/dev/pts/3", protocol: "tlb", rate_hz: 100, state },
    channel: null,
    recording: null,
    trial: null,
    trials: [],
    fes: null,
    counters: { frames_good: frames, checksum_failures: 0, resyncs: 0, sequence_gaps: 0, samples, missing_samples: 0, updates_published: 0, viewers: 0 },
    started_at: "2026-01-01T00:00:00Z",
  }) as LiveStatus;

describe("the data check before recording", () => {
  it("passes when the source streams at 70% or more of the rate asked for", () => {
    const ok = flowCheck(status("streaming", 100, 100), status("streaming", 200, 200), 1.0);
    expect(ok.ok).toBe(true);
    expect(ok.measuredHz).toBe(100);
    expect(ok.sentence).toBe("Data flow: 100 Hz of the 100 Hz expected.");
    const slow = flowCheck(status("streaming", 100, 100), status("streaming", 160, 160), 1.0);
    expect(slow.ok).toBe(false);
    expect(slow.sentence).toBe("Frames arrive at 60 Hz, below the 100 Hz expected.");
  });
  it("measures the frames arriving, not the tracked samples (held while the axis is chosen)", () => {
    // 100 Hz for a second; the tracker chose its axis meanwhile and released 200 held samples
    const check = flowCheck(status("streaming", 100, 0), status("streaming", 200, 200), 1.0);
    expect(check.measuredHz).toBe(100);
    expect(check.sentence).toBe("Data flow: 100 Hz of the 100 Hz expected.");
    // and a second in which nothing was tracked yet is not "0 Hz"
    expect(flowCheck(status("streaming", 50, 0), status("streaming", 150, 0), 1.0).ok).toBe(true);
  });
  it("says what is wrong otherwise", () => {
    expect(flowCheck(null, status("connecting", 0, 0), 0).sentence).toBe("Opening the source…");
    expect(flowCheck(null, status("lost", 0, 0), 0).sentence).toMatch(/^The source is lost/);
    expect(flowCheck(null, status("streaming", 0, 0), 0).sentence).toMatch(/no valid frame/);
    expect(flowCheck(null, status("streaming", 5, 5), 0)).toMatchObject({ ok: false, sentence: "Frames are arriving; measuring the rate…" });
  });
});
