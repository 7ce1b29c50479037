"""Benchmark of the device layer (issue 4).

Cases:
- parser throughput, frames/s, for each protocol: encoded frames fed in 4 KiB pieces (what one
  serial read returns at most). Target for ``tlb``: at least 200 000 frames/s.
- host latency at 1 kHz: the virtual patient streams ``tlb`` over a real pty; the time from
  ``os.write`` of a frame to the pty returning to its delivery by ``SerialSource`` to a callback,
  p50 / p99 / max over 5 s.

Prints JSON; ``--write-docs`` also updates docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, machine_text, save, timed, write_docs_section
from tremorlab.devices import Frame, PtyStreamer, SerialSource, VirtualPatient, make_protocol

COUNTS = {"tlb": 200_000, "csv": 50_000, "witmotion": 50_000}
CHUNK = 4096


def parser_throughput(name: str, n: int) -> dict[str, Any]:
    enc = make_protocol(name)
    k = len(enc.channels)
    vals = np.random.default_rng(0).normal(0, 3, (n, k)).astype(np.float32).astype(float)
    data = b"".join(enc.encode(Frame(i, i * 1e-3, math.nan, tuple(vals[i]))) for i in range(n))
    pieces = [data[i : i + CHUNK] for i in range(0, len(data), CHUNK)]

    def run() -> None:
        p = make_protocol(name)
        got = 0
        for piece in pieces:
            got += len(p.feed(piece, 0.0))
        if got != n:
            raise RuntimeError(f"{name}: {got} frames of {n}")

    t = timed(run, repeat=5)
    return {
        "frames": n,
        "bytes": len(data),
        "frame_bytes": len(data) / n,
        **t,
        "frames_per_s": n / t["median_s"],
    }


def latency(duration_s: float = 5.0, rate_hz: float = 1000.0) -> dict[str, Any]:
    delivered: dict[int, float] = {}
    lock = threading.Lock()

    def on_frame(frame: Frame) -> None:
        t = time.monotonic()
        with lock:
            delivered[frame.counter] = t

    n_log = int((duration_s + 5) * rate_hz)
    with (
        PtyStreamer(VirtualPatient(rate_hz=rate_hz, seed=0), "tlb", log_size=n_log) as streamer,
        SerialSource(streamer.port, protocol="tlb", on_frame=on_frame) as src,
    ):
        src.wait_for("streaming", 10)
        time.sleep(0.5)  # past the connection
        with lock:
            delivered.clear()
        time.sleep(duration_s)
        written = {w.counter: w.write_time_s for w in streamer.written}
    with lock:
        lat = np.array([t - written[c] for c, t in delivered.items() if c in written])
    ms = 1e3 * lat
    return {
        "rate_hz": rate_hz,
        "duration_s": duration_s,
        "frames": int(lat.size),
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
        "lost_frames": src.parser_stats.frames_missing,
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--write-docs", action="store_true")
    args = parser.parse_args()
    throughput = {name: parser_throughput(name, n) for name, n in COUNTS.items()}
    lat = latency()
    tlb = throughput["tlb"]["frames_per_s"]
    result: dict[str, Any] = {
        "benchmark": "devices",
        "machine": machine(),
        "parsers": throughput,
        "tlb_target_frames_per_s": 200_000,
        "tlb_meets_target": tlb >= 200_000,
        "latency_1khz": lat,
    }
    print(json.dumps(result, indent=2))
    save("devices", result)
    if args.write_docs:
        m = result["machine"]
        rows = "".join(
            f"| `{name}` | {r['frame_bytes']:.0f} | {r['frames']:,} | {r['frames_per_s']:,.0f} "
            f"| {r['frames'] / r['max_s']:,.0f}-{r['frames'] / r['min_s']:,.0f} "
            f"| {'≥ 200 000' if name == 'tlb' else '-'} "
            f"| {('yes' if r['frames_per_s'] >= 200_000 else 'NO') if name == 'tlb' else '-'} |\n"
            for name, r in throughput.items()
        )
        write_docs_section(
            "devices",
            "## Devices (`bench/devices.py`)\n\n" + machine_text(m) + "\n\n"
            "Parser throughput, frames fed in 4 KiB pieces:\n\n"
            "| protocol | bytes/frame | frames | median frames/s | range | target | met |\n"
            "|---|---|---|---|---|---|---|\n" + rows + "\n"
            "Host latency, frame written to the pty to frame delivered by `SerialSource` "
            f"(virtual patient, `tlb`, {lat['rate_hz']:.0f} Hz, {lat['duration_s']:.0f} s, "
            f"{lat['frames']:,} frames, {lat['lost_frames']} lost): "
            f"p50 {lat['p50_ms']:.2f} ms, p99 {lat['p99_ms']:.2f} ms, "
            f"max {lat['max_ms']:.2f} ms.\n",
        )


if __name__ == "__main__":
    main()
