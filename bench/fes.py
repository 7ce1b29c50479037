"""Benchmark of the FES path (issue 6).

Cases:
- ``estop_latency``: a RehaStim 2 emulated on a pty, driven through the safety layer at 50 Hz;
  time from ``SafetyLayer.estop()`` to the emulator applying the stop (host monotonic clock).
- ``stale_stop_latency``: the control loop stops sending samples; time from the last sample to
  the emulator applying the stop that the stale-data monitor (20 ms period) decided (limit 150 ms).
- ``watchdog``: no monitor and the loop hung: seconds of silence before the emulated device's own
  watchdog stops the output (1.2 s by design).
- ``update_round_trip``: one StartChannelListMode and its acknowledgement over the pty.
- ``closed_loop``: wall time of one 40 s closed-loop trial (virtual wrist + band-power tracker +
  controller + safety layer + simulated stimulator), and its real-time factor.

Prints JSON; ``--write-docs`` also updates docs/benchmarks.md. Figures are provisional on a
shared machine.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, machine_text, save, timed, write_docs_section
from tremorlab.fes import PatientConfig, SafetyConfig, SafetyLayer
from tremorlab.fes.bandpower import BandPowerTracker
from tremorlab.fes.closed_loop import TrialSetup, run_trial
from tremorlab.fes.stimulators.emulator import ScienceMode2Emulator
from tremorlab.fes.stimulators.guard import guarded
from tremorlab.fes.stimulators.rehastim2 import RehaStim2

PATIENT = PatientConfig()
COMMAND = PATIENT.mapping.command(0.3, 0.3 * PATIENT.antagonist_ratio)


def _loop(safety: SafetyLayer, seconds: float) -> float:
    end = time.monotonic() + seconds
    last = time.monotonic()
    while time.monotonic() < end:
        last = time.monotonic()
        safety.step(COMMAND, sensor_time_s=last)
        time.sleep(0.02)
    return last


def _first(emu: ScienceMode2Emulator, kind: str, after: float) -> float:
    ok = emu.wait_for(lambda ev: any(e.kind == kind and e.host_time_s >= after for e in ev), 5.0)
    if not ok:
        raise RuntimeError(f"the emulator never reported {kind}")
    return min(e.host_time_s for e in emu.events if e.kind == kind and e.host_time_s >= after)


def _stats(values: list[float]) -> dict[str, float]:
    ms = sorted(v * 1000 for v in values)
    return {"median_ms": statistics.median(ms), "min_ms": ms[0], "max_ms": ms[-1], "n": len(ms)}


def estop_latency(n: int) -> dict[str, float]:
    out = []
    for _ in range(n):
        with ScienceMode2Emulator() as emu, RehaStim2(emu.port, ack_timeout_s=0.5) as dev:
            safety = SafetyLayer(dev, SafetyConfig.for_patient(PATIENT, site=None))
            safety.arm(reason="bench")
            _loop(safety, 0.3)
            t0 = time.monotonic()
            safety.estop("bench")
            out.append(_first(emu, "stop", t0) - t0)
    return _stats(out)


def stale_latency(n: int) -> dict[str, float]:
    out = []
    for _ in range(n):
        with ScienceMode2Emulator() as emu, RehaStim2(emu.port, ack_timeout_s=0.5) as dev:
            safety = SafetyLayer(dev, SafetyConfig.for_patient(PATIENT, site=None))
            with guarded(safety, monitor_period_s=0.02, handle_sigterm=False):
                safety.arm(reason="bench")
                last = _loop(safety, 0.3)
                out.append(_first(emu, "stop", last) - last)
    return _stats(out)


def watchdog(n: int) -> dict[str, float]:
    out = []
    for _ in range(n):
        with ScienceMode2Emulator() as emu, RehaStim2(emu.port, ack_timeout_s=0.5) as dev:
            safety = SafetyLayer(dev, SafetyConfig.for_patient(PATIENT, site=None))
            safety.arm(reason="bench")
            _loop(safety, 0.3)
            _first(emu, "watchdog", 0.0)
            out.append(next(e.silence_s for e in emu.events if e.kind == "watchdog"))
    return _stats(out)


def round_trip(n: int) -> dict[str, float]:
    with ScienceMode2Emulator() as emu, RehaStim2(emu.port, ack_timeout_s=0.5) as dev:
        dev.start([1, 2], 30.0)
        out = []
        for _ in range(n):
            t0 = time.perf_counter()
            dev.update(COMMAND)
            out.append(time.perf_counter() - t0)
        dev.stop()
    return _stats(out)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--write-docs", action="store_true")
    args = parser.parse_args()
    setup = TrialSetup()
    trial = timed(lambda: run_trial(setup, BandPowerTracker, PATIENT), repeat=3)
    result: dict[str, Any] = {
        "benchmark": "fes",
        "machine": machine(),
        "estop_latency": estop_latency(10),
        "stale_stop_latency": stale_latency(10),
        "watchdog": watchdog(3),
        "update_round_trip": round_trip(200),
        "closed_loop": {
            **trial,
            "trial_s": setup.duration_s,
            "real_time_factor": setup.duration_s / trial["median_s"],
        },
    }
    print(json.dumps(result, indent=2))
    save("fes", result)
    if args.write_docs:
        m = result["machine"]
        rows = [
            ("e-stop call -> emulator stopped (pty)", result["estop_latency"], "-"),
            (
                "last sample -> stop by the stale-data monitor",
                result["stale_stop_latency"],
                "< 150 ms + monitor period",
            ),
            ("loop hung, no monitor: device watchdog silence", result["watchdog"], "1200 ms"),
            (
                "StartChannelListMode + acknowledgement (pty)",
                result["update_round_trip"],
                "< ack timeout 200 ms",
            ),
        ]
        lines = [
            "## FES safety path and closed loop (`bench/fes.py`)",
            "",
            machine_text(m) + " Provisional (shared machine).",
            "",
            "| case | median | range | runs | design |",
            "|---|---|---|---|---|",
        ]
        for name, s, design in rows:
            lines.append(
                f"| {name} | {s['median_ms']:.1f} ms | {s['min_ms']:.1f}-{s['max_ms']:.1f} ms "
                f"| {s['n']} | {design} |"
            )
        cl = result["closed_loop"]
        lines.append(
            f"| closed-loop trial, {cl['trial_s']:g} s at 50 Hz (10 RK4 substeps) | "
            f"{cl['median_s']:.2f} s | {cl['min_s']:.2f}-{cl['max_s']:.2f} s | {cl['runs']} | "
            f"{cl['real_time_factor']:.0f}x real time |"
        )
        write_docs_section("fes", "\n".join(lines))


if __name__ == "__main__":
    main()
