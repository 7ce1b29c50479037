"""Benchmark of the report page in Chromium, against a real server (the page's own thread).

A real ``tremorlab serve`` (fresh data directory) stores a 20 s, 100 Hz accelerometer recording:
a 5 Hz, 0.1 g tremor on x, a trace of 1e-4 g on y and z held still at 1 g (the PSD of z is
near 1e-39 (m/s²)²/Hz: a still axis), and its report. ``frontend/bench/report-page.mjs`` opens
the report page five times in Chromium at 1280x800 and records the page's long tasks until
its figures and spectra are shown. While one runs the page answers nothing (no click, no Esc
e-stop, no request).

Until 2026-12-24 the still axis stretched the PSD chart's log axis over 40 decades and uPlot's
log splits took 7.5 s of that thread at every opening (a long task of 7,518 ms, measured with
the same probe); the log axes now span at most 12 decades below their top.

Prints JSON; ``--write-docs`` also updates the "report_page" section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.server import Server

from _common import ROOT, machine, save, write_docs_section
from dashboard import PASSWORD, USER, _chromium_version, _client, _make_user

SCRIPT = ROOT / "frontend" / "bench" / "report-page.mjs"
TARGET_LONGEST_MS = 200.0  # a click or the Esc key waits at most this long


def _csv() -> bytes:
    rows = ["time_s,acc_x[g],acc_y[g],acc_z[g]"]
    for i in range(2000):
        t = i / 100
        x = 0.1 * math.sin(2 * math.pi * 5 * t) + 1e-4 * math.sin(2 * math.pi * 37.3 * t)
        rows.append(f"{t:.2f},{x:.6f},{1e-4 * math.cos(2 * math.pi * 23.1 * t):.6f},1.000000")
    return ("\n".join(rows) + "\n").encode()


def run(runs: int) -> dict[str, Any]:
    data_dir = Path(tempfile.mkdtemp(prefix="tl-bench-report-page-"))
    try:
        _make_user(data_dir)
        with Server(data_dir, env={"TREMORLAB_VISER_ENABLED": "false"}) as srv:
            with _client(srv.base) as api:
                patient = api.post("/patients", json={"code": "BENCH-REPORT"}).json()
                rec = api.post(
                    "/recordings",
                    files={"file": ("still-axis.csv", _csv(), "text/csv")},
                    data={"patient_id": str(patient["id"])},
                )
                rec.raise_for_status()
                report = api.post(f"/recordings/{rec.json()['id']}/reports", json={})
                report.raise_for_status()
            args = [srv.base, USER, PASSWORD, str(report.json()["id"]), str(runs)]
            out = subprocess.run(
                ["node", str(SCRIPT), *args],
                cwd=SCRIPT.parent,
                capture_output=True,
                text=True,
                timeout=600,
                check=False,
            )
            if out.returncode != 0:
                raise RuntimeError(f"the report-page measurement failed:\n{out.stderr[-2000:]}")
            measured: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        shutil.rmtree(data_dir, ignore_errors=True)
    per_run = measured["runs"]
    longest = sorted(r["longest_task_ms"] for r in per_run)
    shown = sorted(r["shown_ms"] for r in per_run)
    median = len(per_run) // 2
    return {
        "benchmark": "report_page",
        "machine": machine(),
        "chromium": _chromium_version(),
        "runs": per_run,
        "longest_task_ms_median": longest[median],
        "longest_task_ms_max": longest[-1],
        "shown_ms_median": shown[median],
        "target_longest_task_ms": TARGET_LONGEST_MS,
        "meets_target": longest[-1] <= TARGET_LONGEST_MS,
    }


def _docs(r: dict[str, Any]) -> str:
    m = r["machine"]
    return "\n".join(
        [
            "## Dashboard: the report page (`bench/report_page.py`)",
            "",
            f"{m['date']}, {m['processor']}, {m['cpu_count']} cores; Chromium "
            f"({r['chromium']}) at 1280x800 with `--disable-gpu`. A report of an "
            "accelerometer with a still axis (its PSD near 1e-39), opened "
            f"{len(r['runs'])} times; the page's long tasks until its figures and spectra "
            "are shown (0 ms: none over 50 ms, the browser's long-task threshold). Target: no "
            "task over 200 ms (a click or the Esc e-stop waits for it).",
            "",
            "| longest task, median | longest task, worst | shown after, median | target | met |",
            "|---|---|---|---|---|",
            f"| {r['longest_task_ms_median']:.0f} ms | {r['longest_task_ms_max']:.0f} ms "
            f"| {r['shown_ms_median']:.0f} ms | <= 200 ms "
            f"| {'yes' if r['meets_target'] else 'NO'} |",
            "",
            "Before 2026-12-24 (the PSD's log axis over 40 decades): a long task of 7,518 ms, "
            "the report shown after 7.5 s, measured with the same probe in an e2e run.",
        ]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--write-docs", action="store_true")
    args = parser.parse_args()
    if shutil.which("node") is None or not SCRIPT.exists():
        sys.exit("bench/report_page.py needs Node.js and frontend/node_modules (make test)")
    result = run(args.runs)
    print(json.dumps(result, indent=2))
    save("report_page", result)
    if args.write_docs:
        write_docs_section("report_page", _docs(result))


if __name__ == "__main__":
    main()
