"""Benchmark of the spectral report (issue: foundation).

Cases:
- ``paper_shaped``: the full JSON report (spectra included) of the paper-shaped recording,
  60 s x 5 kHz x 5 channels (1.5 M samples), from memory. Target: under 1 s.
- ``one_hour``: a 1-hour 1 kHz 6-channel wrist IMU recording (21.6 M samples), read from EDF+ and
  reported, in a fresh process so its peak RSS is its own. Targets: under 15 s, under 1 GB.
- ``csv_half_hour``: its first 30 min as CSV (about 140 MiB, the size uploads allow is 200 MiB),
  read and reported in a fresh process: the CSV reader's memory. Targets: under 15 s, under
  1 GB (before 2026-12-24 the read alone took 2 GB).

Prints JSON; ``--write-docs`` also updates docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, machine_text, save, timed, write_docs_section
from tremorlab.recordings import Channel, Recording, read_recording, write_recording
from tremorlab.recordings.synthetic import paper_shaped_recording
from tremorlab.reports import build_report
from tremorlab.signals.synthetic import shaped_noise


def one_hour_recording(seed: int = 0) -> Recording:
    """3-axis acc + 3-axis gyro at 1 kHz for an hour: a 5.2 Hz tremor multisine plus noise."""
    fs, n = 1000.0, 3_600_000
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0, 2 * np.pi, n // 2 + 1)

    def res(f: np.ndarray) -> np.ndarray:
        return np.asarray(1.0 / ((5.2**2 - f**2) ** 2 + (2 * 0.04 * 5.2 * f) ** 2))

    tremor = shaped_noise(n, fs, res, phase)
    acc = tremor[:, None] * np.array([0.3, 1.0, 0.6]) * 1.5 + 0.02 * rng.standard_normal((n, 3))
    acc[:, 2] += 9.80665
    gyro = np.gradient(tremor)[:, None] * np.array(
        [1.0, 0.2, 0.4]
    ) * 40 + 0.01 * rng.standard_normal((n, 3))
    chans = [Channel.parse(f"acc_{a}", "m/s^2") for a in "xyz"] + [
        Channel.parse(f"gyro_{a}", "rad/s") for a in "xyz"
    ]
    return Recording(np.column_stack([acc, gyro]), fs, tuple(chans))


def _child(path: str) -> None:
    """Run in a fresh process: read + report; print timings and peak RSS."""
    t0 = time.perf_counter()
    rec = read_recording(path)
    t1 = time.perf_counter()
    report = build_report(rec)
    text = json.dumps(report, allow_nan=False)
    t2 = time.perf_counter()
    rss_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(
        json.dumps(
            {
                "read_s": t1 - t0,
                "report_s": t2 - t1,
                "total_s": t2 - t0,
                "peak_rss_mib": rss_mib,
                "json_bytes": len(text),
                "n_samples": rec.n_samples * len(rec.channels),
            }
        )
    )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--write-docs", action="store_true")
    parser.add_argument("--child")
    args = parser.parse_args()
    if args.child:
        _child(args.child)
        return
    rec, _ = paper_shaped_recording(seed=0)
    paper = timed(lambda: json.dumps(build_report(rec), allow_nan=False), repeat=7)
    paper["samples"] = rec.n_samples * len(rec.channels)
    hour = one_hour_recording()
    half = Recording(hour.samples[: hour.n_samples // 2], hour.fs_hz, hour.channels)
    with tempfile.TemporaryDirectory() as tmp:
        edf, csv = Path(tmp) / "one_hour.edf", Path(tmp) / "half_hour.csv"
        write_recording(hour, edf)
        write_recording(half, csv)
        del hour, half
        result: dict[str, Any] = {
            "benchmark": "report",
            "machine": machine(),
            "paper_shaped": {**paper, "target_s": 1.0, "meets_target": paper["median_s"] < 1.0},
            "one_hour": _fresh_runs(edf),
            "csv_half_hour": _fresh_runs(csv),
        }
    print(json.dumps(result, indent=2))
    save("report", result)
    if args.write_docs:
        m = result["machine"]
        write_docs_section(
            "report",
            "## Spectral report (`bench/report.py`)\n\n" + machine_text(m) + "\n\n"
            "| case | samples | median | range | peak RSS | target | met |\n"
            "|---|---|---|---|---|---|---|\n"
            f"| paper-shaped, 60 s x 5 kHz x 5 ch, JSON report from memory | {paper['samples']:,} "
            f"| {paper['median_s']:.3f} s | {paper['min_s']:.3f}-{paper['max_s']:.3f} s "
            "| - | < 1 s "
            f"| {'yes' if result['paper_shaped']['meets_target'] else 'NO'} |\n"
            + _row("1 h x 1 kHz x 6 ch, EDF+", result["one_hour"])
            + _row("30 min x 1 kHz x 6 ch, CSV", result["csv_half_hour"]),
        )


def _fresh_runs(path: Path) -> dict[str, Any]:
    """Three runs of read + report in a fresh process each (its peak RSS its own)."""
    runs = []
    for _ in range(3):
        out = subprocess.run(
            [sys.executable, __file__, "--child", str(path)],
            capture_output=True,
            text=True,
            check=True,
        )
        runs.append(json.loads(out.stdout))
    case = {
        "file_bytes": path.stat().st_size,
        "runs": runs,
        "median_total_s": sorted(r["total_s"] for r in runs)[1],
        "max_peak_rss_mib": max(r["peak_rss_mib"] for r in runs),
        "target_s": 15.0,
        "target_rss_mib": 1024,
    }
    case["meets_target"] = case["median_total_s"] < 15.0 and case["max_peak_rss_mib"] < 1024
    return case


def _row(what: str, case: dict[str, Any]) -> str:
    runs = case["runs"]
    best = sorted(runs, key=lambda r: r["total_s"])[1]  # the median run
    return (
        f"| {what} ({case['file_bytes'] / 2**20:.0f} MiB) read + JSON report (fresh process) "
        f"| {best['n_samples']:,} "
        f"| {case['median_total_s']:.2f} s (read {best['read_s']:.2f} s, report "
        f"{best['report_s']:.2f} s) | {min(r['total_s'] for r in runs):.2f}-"
        f"{max(r['total_s'] for r in runs):.2f} s | {case['max_peak_rss_mib']:.0f} MiB "
        f"| < 15 s, < 1 GiB | {'yes' if case['meets_target'] else 'NO'} |\n"
    )


if __name__ == "__main__":
    main()
