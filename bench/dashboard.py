"""Benchmark of the dashboard's live page (issue 9), in Chromium against a real server.

A real ``tremorlab serve`` (fresh data directory) runs a virtual-patient live session (100 Hz,
no FES: the page shows its 4 charts, raw signal with the tremor estimate, frequency, tremor
power and amplitude), recording. ``frontend/bench/live-page.mjs`` opens the live page in
Chromium at 1280x800 and, after a warm-up, reads the page's own counters once a second:

- ``fps``: chart frames drawn per second (the first chart's draw hook; the charts redraw on
  every animation frame while the stream moves). Target: 30 or more.
- sensor-to-screen latency: for each update, the wall time of the first chart draw that shows
  it minus the update's ``frame_host_unix_s`` (when its newest frame reached the host). Target:
  p95 under 100 ms. (Add the pty/serial leg of ``bench/devices.py`` for the sensor's own wire.)

Twice: without the 3D arm at 1280x800, and with it (the viser view in its iframe, following the
session) in a 1280x1800 window that shows the charts and the 3D view at once. Chromium runs with
``--disable-gpu``, so on a machine without a GPU the 3D view is rendered by the CPU
(SwiftShader) and competes with the charts and the server for the cores.

Prints JSON; ``--write-docs`` also updates the "dashboard" section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.server import Server

from _common import ROOT, machine, save, write_docs_section
from tremorlab.config import Settings
from tremorlab.store import Role, open_store, users

USER, PASSWORD = "bench-clinician", "bench password, long enough"
SCRIPT = ROOT / "frontend" / "bench" / "live-page.mjs"


def _make_user(data_dir: Path) -> None:
    with open_store(Settings(data_dir=data_dir)) as store, store.session() as db:
        users.create_user(db, actor=None, username=USER, password=PASSWORD, role=Role.clinician)


@contextmanager
def _client(base: str) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=f"{base}/api/v1", timeout=30) as client:
        r = client.post("/auth/login", json={"username": USER, "password": PASSWORD})
        r.raise_for_status()
        client.headers["X-CSRF-Token"] = r.json()["csrf_token"]
        yield client


def measure(base: str, session_id: int, *, seconds: int, arm: bool) -> dict[str, Any]:
    # With the 3D arm, a tall window keeps the charts and the 3D view on screen together
    # (an off-screen iframe is not drawn).
    height = 1800 if arm else 800
    args = [base, USER, PASSWORD, str(session_id), str(seconds), str(int(arm)), str(height)]
    out = subprocess.run(
        ["node", str(SCRIPT), *args],
        cwd=SCRIPT.parent,
        capture_output=True,
        text=True,
        timeout=seconds + 180,
        check=False,
    )
    if out.returncode != 0:
        raise RuntimeError(f"the live-page measurement failed:\n{out.stderr[-2000:]}")
    result: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def run(seconds: int) -> dict[str, Any]:
    data_dir = Path(tempfile.mkdtemp(prefix="tl-bench-dashboard-"))
    try:
        _make_user(data_dir)
        with Server(data_dir, env={"TREMORLAB_VISER_PORT": "0"}) as srv, _client(srv.base) as api:
            patient = api.post("/patients", json={"code": "BENCH-LIVE"}).json()
            started = api.post(
                "/live/sessions",
                json={
                    "patient_id": patient["id"],
                    "source": {"kind": "virtual", "protocol": "tlb", "rate_hz": 100},
                },
            )
            started.raise_for_status()
            sid = started.json()["session_id"]
            api.post(f"/live/sessions/{sid}/record").raise_for_status()
            cases = [measure(srv.base, sid, seconds=seconds, arm=arm) for arm in (False, True)]
            api.post(f"/live/sessions/{sid}/stop").raise_for_status()
    finally:
        shutil.rmtree(data_dir, ignore_errors=True)
    return {
        "benchmark": "dashboard",
        "machine": machine(),
        "chromium": _chromium_version(),
        "source": "virtual patient, 100 Hz, 30 updates/s, no FES (4 charts)",
        "targets": {"fps_min": 30, "latency_p95_ms_max": 100},
        "cases": cases,
    }


def _chromium_version() -> str:
    exe = os.environ.get("CHROMIUM", "/usr/bin/chromium")
    try:
        return subprocess.run(
            [exe, "--version"], check=False, capture_output=True, text=True, timeout=20
        ).stdout.strip()
    except OSError:
        return "unknown"


def _docs(result: dict[str, Any]) -> str:
    lines = [
        "## Dashboard: the live page (`bench/dashboard.py`)",
        "",
        f"{result['source']}; Chromium ({result['chromium']}) at 1280x800 with `--disable-gpu`; "
        f"{result['machine']['cpu_count']} CPUs ({result['machine']['processor']}), "
        f"{result['machine']['date']}. Frames: chart frames drawn per second; latency: a frame's "
        "host arrival time (`frame_host_unix_s`) to the first chart draw that shows it. Targets: "
        "30 fps or more, p95 under 100 ms.",
        "",
        "| 3D arm | window | charts | fps mean | fps worst second | latency median (ms) "
        "| latency p95 (ms) | updates received / missed |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in result["cases"]:
        lines.append(
            f"| {'shown' if c['arm'] else 'paused'} | {c['viewport']} | {c['charts']} "
            f"| {c['fps_mean']:.1f} "
            f"| {c['fps_min_1s']:.1f} | {c['latency_median_ms']:.0f} | {c['latency_p95_ms']:.0f} "
            f"| {c['updates_received']} / {c['updates_missed']} |"
        )
    lines += [
        "",
        "First row: the 3D arm paused (the live page's default when WebGL runs on the CPU, as "
        "here) or scrolled out of view. Second row: the 3D arm shown and on screen with the "
        "charts; without a GPU it is drawn by the CPU (SwiftShader) and takes the cores the "
        "charts and the server need. Not measured with a GPU.",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=int, default=20, help="measured seconds per case")
    parser.add_argument("--write-docs", action="store_true")
    args = parser.parse_args()
    if shutil.which("node") is None or not SCRIPT.exists():
        sys.exit(
            "bench/dashboard.py needs Node.js and frontend/node_modules (make test installs them)"
        )
    result = run(args.seconds)
    print(json.dumps(result, indent=2))
    save("dashboard", result)
    if args.write_docs:
        write_docs_section("dashboard", _docs(result))


if __name__ == "__main__":
    main()
