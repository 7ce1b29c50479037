"""Benchmark of many requests at once, and of the stop paths under them (a real server).

Cases, on SQLite, through ``tremorlab serve`` on a local port:
- ``burst``: N concurrent ``GET /api/v1/patients`` (N = 10, 50, 100, 200) with one API token:
  the wall time of the burst, each request's p50 and p99, and the answers by status. Before the
  request limit (``tremorlab.api.limits``, 2026-12-24) a hundred at once stalled for the
  database pool's 30 s timeout and most answered 503.
- ``estop_under_burst``: a virtual-patient session stimulating; during a burst of 200 such
  requests, an e-stop on the main port with a token the server has never seen (checked on the
  stops' own connections), and one with the session's stop key; each one's latency.
- ``edf_read_peak``: the peak resident memory of reading an 87 MB EDF (6 signals, 1 kHz, 2 h)
  in a fresh process, against its samples' size.

Prints JSON; ``--write-docs`` also updates docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.server import Server, make_user_token

from _common import machine, machine_text, save, write_docs_section

API = "/api/v1"
BURSTS = (10, 50, 100, 200)
FES = {"current_ma": [20, 20], "pw_min_us": [100, 100], "pw_max_us": [300, 300], "frequency_hz": 30}


def _pct(times_s: list[float], q: float) -> float:
    ordered = sorted(times_s)
    return 1e3 * ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


async def _burst(base: str, token: str, n: int) -> dict[str, Any]:
    limits = httpx.Limits(max_connections=n, max_keepalive_connections=n)
    headers = {"Authorization": f"Bearer {token}"}
    async with httpx.AsyncClient(base_url=base, headers=headers, limits=limits) as c:

        async def one() -> tuple[int, float]:
            t0 = time.perf_counter()
            r = await c.get(f"{API}/patients", timeout=120)
            return r.status_code, time.perf_counter() - t0

        t0 = time.perf_counter()
        answers = await asyncio.gather(*(one() for _ in range(n)))
        wall = time.perf_counter() - t0
    times = [t for _, t in answers]
    codes: dict[str, int] = {}
    for code, _ in answers:
        codes[str(code)] = codes.get(str(code), 0) + 1
    return {
        "n": n,
        "wall_s": wall,
        "p50_ms": 1e3 * statistics.median(times),
        "p99_ms": _pct(times, 0.99),
        "status": codes,
    }


async def _estop_during_burst(
    base: str, token: str, fresh: str, sid: int, key: str
) -> dict[str, Any]:
    burst = asyncio.create_task(_burst(base, token, 200))
    await asyncio.sleep(0.3)  # the burst is in flight
    out: dict[str, Any] = {}
    async with httpx.AsyncClient(base_url=base, timeout=60) as c:
        for name, headers in (
            ("token never seen", {"Authorization": f"Bearer {fresh}"}),
            ("stop key", {"X-TremorLab-Stop-Key": key}),
        ):
            t0 = time.perf_counter()
            r = await c.post(f"{API}/live/sessions/{sid}/estop", headers=headers)
            out[name] = {"ms": 1e3 * (time.perf_counter() - t0), "status": r.status_code}
            await c.post(
                f"{API}/live/sessions/{sid}/estop/reset",
                headers={"Authorization": f"Bearer {token}"},
            )
    out["burst"] = await burst
    return out


def _stimulating(c: httpx.Client) -> tuple[int, str]:
    from tests.server import start_stimulating_session

    sid = start_stimulating_session(c, f"BENCH-{time.monotonic_ns()}", FES)
    key = c.post(f"{API}/live/sessions/{sid}/stop-key").json()["stop_key"]
    return sid, key


_READ = """
import resource, sys
from pathlib import Path
from tremorlab.recordings import read_recording
r = read_recording(Path(sys.argv[1]), max_bytes=None)
print(r.samples.nbytes, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
"""


def _edf_read_peak(tmp: Path) -> dict[str, Any]:
    import numpy as np
    import pyedflib

    path = tmp / "big.edf"
    fs, minutes = 1000, 120
    headers: list[dict[str, str | int | float | None]] = [
        {
            "label": name,
            "dimension": unit,
            "sample_frequency": fs,
            "physical_min": -lim,
            "physical_max": lim,
            "digital_min": -32768,
            "digital_max": 32767,
            "transducer": "",
            "prefilter": "",
        }
        for name, unit, lim in [(f"gyro_{a}", "deg/s", 500) for a in "xyz"]
        + [(f"acc_{a}", "g", 8) for a in "xyz"]
    ]
    writer = pyedflib.EdfWriter(str(path), 6, file_type=pyedflib.FILETYPE_EDFPLUS)
    writer.setSignalHeaders(headers)
    rng = np.random.default_rng(0)
    t = np.arange(60 * fs) / fs
    for _ in range(minutes):
        writer.writeSamples(
            [0.5 * np.sin(2 * np.pi * 5 * t) + 0.01 * rng.standard_normal(t.size) for _ in range(6)]
        )
    writer.close()
    out = subprocess.run(
        [sys.executable, "-c", _READ, str(path)], capture_output=True, text=True, check=True
    )
    samples_b, peak_b = (int(v) for v in out.stdout.split())
    return {
        "file_mb": path.stat().st_size / 1e6,
        "samples_mb": samples_b / 1e6,
        "peak_rss_mb": peak_b / 1e6,
    }


def run() -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="tremorlab-bench-") as tmp_dir:
        tmp = Path(tmp_dir)
        data = tmp / "data"
        token = make_user_token(data)
        fresh = make_user_token(data, "never-seen", "viewer")
        with Server(data) as server:
            asyncio.run(_burst(server.base, token, 10))  # warm-up, not counted
            bursts = [asyncio.run(_burst(server.base, token, n)) for n in BURSTS]
            with httpx.Client(
                base_url=server.base, headers={"Authorization": f"Bearer {token}"}, timeout=60
            ) as c:
                sid, key = _stimulating(c)
                estop = asyncio.run(_estop_during_burst(server.base, token, fresh, sid, key))
                c.post(f"{API}/live/sessions/{sid}/stop")
        memory = _edf_read_peak(tmp)
    return {
        "benchmark": "concurrency",
        "machine": machine(),
        "bursts": bursts,
        "estop_under_burst": estop,
        "edf_read_peak": memory,
    }


def _docs(result: dict[str, Any]) -> str:
    m = result["machine"]
    lines = [
        "## Many requests at once (`bench/concurrency.py`)",
        "",
        machine_text(m) + " A real "
        "`tremorlab serve` (SQLite) on a local port, an httpx client; `GET /api/v1/patients`.",
        "",
        "| requests at once | burst wall time | p50 | p99 | answers |",
        "|---|---|---|---|---|",
    ]
    for b in result["bursts"]:
        answers = ", ".join(f"{k}: {v}" for k, v in sorted(b["status"].items()))
        cells = [f"{b['n']}", f"{b['wall_s']:.2f} s", f"{b['p50_ms']:.0f} ms"]
        lines.append("| " + " | ".join([*cells, f"{b['p99_ms']:.0f} ms", answers]) + " |")
    e = result["estop_under_burst"]
    lines += [
        "",
        "E-stop on the main port of a stimulating virtual-patient session, sent during a burst of "
        f"200 (which took {e['burst']['wall_s']:.2f} s): with a token the server had never seen "
        f"{e['token never seen']['ms']:.0f} ms ({e['token never seen']['status']}), with the "
        f"session's stop key {e['stop key']['ms']:.0f} ms ({e['stop key']['status']}).",
        "",
    ]
    r = result["edf_read_peak"]
    lines.append(
        f"Reading an EDF of {r['file_mb']:.0f} MB (6 signals, 1 kHz, 2 h): peak resident memory "
        f"{r['peak_rss_mb']:.0f} MB for {r['samples_mb']:.0f} MB of samples."
    )
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write-docs", action="store_true")
    args = parser.parse_args()
    result = run()
    print(json.dumps(result, indent=2))
    save("concurrency", result)
    if args.write_docs:
        write_docs_section("concurrency", _docs(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
