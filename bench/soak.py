"""Soak: a real server under every load at once for a minute (issue 10).

A ``tremorlab serve`` in its own process runs 4 virtual-patient live sessions at 1 kHz, all
recording, watched by 20 WebSocket viewers (5 per session); meanwhile 10 clients upload
recordings concurrently (each a different seeded CSV, so every report is computed, not served
from the cache), ask for its report and delete it again, and a poller reads the live sessions'
status, the patient list and the recording list twice a second. Counted as errors: any HTTP
status other than the expected one, any transport error, any viewer disconnect. Lost samples:
frames dropped from the source queue plus counter gaps (missing samples) over the run, and
recorded frames missing from the stored recordings. The server's resident memory (VmRSS) is
sampled every second; its least-squares slope over the run (MiB/min, after a 10 s warm-up) says
whether memory is flat.

    python bench/soak.py [--seconds 60] [--write-docs]

Prints JSON, saves bench/results/soak.json; ``--write-docs`` updates the "soak" section of
docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import websockets

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.server import Server, child_pids, make_user_token
from tests.store.samples import sine_csv

from _common import machine, save, write_docs_section

API = "/api/v1"
SESSIONS, RATE_HZ, VIEWERS, UPLOADERS = 4, 1000.0, 20, 10
WARMUP_S = 10.0


def _rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _rss_total_mib(pid: int) -> float:
    """VmRSS of the server plus its child processes (shared pages counted in each)."""
    total = _rss_mib(pid)
    for child in child_pids(pid):
        try:
            total += _rss_mib(child)
        except OSError:
            continue
    return total


class Tally:
    """Thread-safe counters of requests and errors."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.counts: Counter[str] = Counter()
        self.errors: list[str] = []
        self.poll_s: list[float] = []

    def ok(self, what: str) -> None:
        with self.lock:
            self.counts[what] += 1

    def error(self, what: str) -> None:
        with self.lock:
            self.counts["errors"] += 1
            if len(self.errors) < 20:
                self.errors.append(what)


def _uploader(
    base: str, token: str, k: int, stop: threading.Event, tally: Tally, reports: bool
) -> None:
    headers = {"Authorization": f"Bearer {token}"}
    seed = 1000 * k
    with httpx.Client(base_url=base, headers=headers, timeout=60) as c:
        while not stop.is_set():
            seed += 1
            data = sine_csv(duration_s=30.0, freq_hz=4.0 + (seed % 40) / 10, seed=seed)
            try:
                r = c.post(f"{API}/recordings", files={"file": (f"soak-{seed}.csv", data)})
                if r.status_code != 201:
                    tally.error(f"upload {r.status_code}: {r.text[:120]}")
                    continue
                tally.ok("uploads")
                rid = r.json()["id"]
                if reports:
                    r = c.post(f"{API}/recordings/{rid}/reports")
                    if r.status_code != 201:
                        tally.error(f"report {r.status_code}: {r.text[:120]}")
                    else:
                        tally.ok("reports")
                r = c.delete(f"{API}/recordings/{rid}", params={"cascade": True})
                if r.status_code != 200:
                    tally.error(f"delete {r.status_code}: {r.text[:120]}")
            except httpx.HTTPError as err:
                tally.error(f"upload client: {err!r}")


def _poller(base: str, token: str, sids: list[int], stop: threading.Event, tally: Tally) -> None:
    headers = {"Authorization": f"Bearer {token}"}
    with httpx.Client(base_url=base, headers=headers, timeout=30) as c:
        while not stop.wait(0.5):
            urls = [*(f"{API}/live/sessions/{s}" for s in sids), f"{API}/patients"]
            for url in [*urls, f"{API}/recordings?limit=20"]:
                try:
                    t0 = time.monotonic()
                    r = c.get(url)
                    if r.status_code == 200:
                        tally.ok("polls")
                        with tally.lock:
                            tally.poll_s.append(time.monotonic() - t0)
                    else:
                        tally.error(f"poll {url} {r.status_code}")
                except httpx.HTTPError as err:
                    tally.error(f"poll client: {err!r}")


async def _viewer(
    url: str,
    until: float,
    tally: Tally,
    silences: list[float],
    connects: list[float],
    gaps: list[tuple[float, float, str]],
    closes: list[float],
) -> None:
    longest = 0.0
    t0 = time.monotonic()
    try:
        async with websockets.connect(url, max_size=2**22, max_queue=None) as ws:
            last = time.monotonic()
            connects.append(last - t0)
            while time.monotonic() < until:
                try:
                    raw = await asyncio.wait_for(ws.recv(), timeout=1.0)
                except TimeoutError:
                    continue
                now = time.monotonic()
                if now - last > 1.0:  # when, how long, which session (to find the cause)
                    gaps.append(
                        (last, now - last, url.split("/live/")[1].split("/", maxsplit=1)[0])
                    )
                longest, last = max(longest, now - last), now
                if json.loads(raw).get("type") == "update":
                    tally.ok("updates")
            silences.append(max(longest, time.monotonic() - last))
            closing = time.monotonic()
        closes.append(time.monotonic() - closing)  # the close handshake
    except (websockets.ConnectionClosed, OSError) as err:
        tally.error(f"viewer: {err!r}")


def _memory(
    pid: int,
    stop: threading.Event,
    samples: list[tuple[float, float]],
    totals: list[tuple[float, float]],
) -> None:
    t0 = time.monotonic()
    while not stop.wait(1.0):
        t = time.monotonic() - t0
        samples.append((t, _rss_mib(pid)))
        totals.append((t, _rss_total_mib(pid)))


def _pct(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q) * 1000) if values else None


def slope_mib_per_min(samples: list[tuple[float, float]], skip_s: float) -> float:
    """Least-squares slope of RSS over time after ``skip_s``, MiB per minute."""
    pts = np.array([(t, m) for t, m in samples if t >= skip_s])
    if len(pts) < 3:
        return float("nan")
    slope_per_s = np.polyfit(pts[:, 0], pts[:, 1], 1)[0]
    return float(slope_per_s * 60.0)


def run(
    seconds: float, tmp: Path, *, uploaders: int = UPLOADERS, reports: bool = True
) -> dict[str, Any]:
    data = tmp / "data"
    data.mkdir()
    token = make_user_token(data)
    headers = {"Authorization": f"Bearer {token}"}
    server = Server(data).start()
    tally = Tally()
    rss: list[tuple[float, float]] = []
    rss_total: list[tuple[float, float]] = []
    silences: list[float] = []
    connects: list[float] = []
    gaps: list[tuple[float, float, str]] = []
    closes: list[float] = []
    try:
        assert server.proc is not None
        pid = server.proc.pid
        with httpx.Client(base_url=server.base, headers=headers, timeout=60) as c:
            patient = c.post(f"{API}/patients", json={"code": "SOAK-1"}).json()["id"]
            sids = []
            for k in range(SESSIONS):
                r = c.post(
                    f"{API}/live/sessions",
                    json={
                        "patient_id": patient,
                        "source": {"kind": "virtual", "rate_hz": RATE_HZ, "seed": k},
                    },
                )
                r.raise_for_status()
                sids.append(r.json()["session_id"])
            deadline = time.monotonic() + 60
            while not all(c.get(f"{API}/live/sessions/{s}").json()["tracking"] for s in sids):
                if time.monotonic() > deadline:
                    raise RuntimeError("the sessions did not start tracking")
                time.sleep(0.2)
            for s in sids:
                c.post(f"{API}/live/sessions/{s}/record").raise_for_status()
            before = {s: c.get(f"{API}/live/sessions/{s}").json() for s in sids}
            stop = threading.Event()
            threads = [
                threading.Thread(
                    target=_uploader, args=(server.base, token, k, stop, tally, reports)
                )
                for k in range(uploaders)
            ]
            threads.append(
                threading.Thread(target=_poller, args=(server.base, token, sids, stop, tally))
            )
            threads.append(threading.Thread(target=_memory, args=(pid, stop, rss, rss_total)))
            t0 = time.monotonic()
            for t in threads:
                t.start()

            async def watch() -> None:
                until = time.monotonic() + seconds
                await asyncio.gather(
                    *(
                        _viewer(
                            f"ws://127.0.0.1:{server.port}{API}/live/{sids[i % SESSIONS]}/stream"
                            f"?token={token}",
                            until,
                            tally,
                            silences,
                            connects,
                            gaps,
                            closes,
                        )
                        for i in range(VIEWERS)
                    )
                )

            asyncio.run(watch())
            stop.set()
            for t in threads:
                t.join(timeout=120)
            elapsed = time.monotonic() - t0
            after = {s: c.get(f"{API}/live/sessions/{s}").json() for s in sids}
            stored = []
            for s in sids:
                r = c.post(f"{API}/live/sessions/{s}/stop")
                if r.status_code != 200:
                    tally.error(f"stop {r.status_code}: {r.text[:120]}")
                    continue
                out = r.json()
                rec = c.get(f"{API}/recordings/{out['recording_id']}").json()
                stored.append((out["counters"]["recorded_frames"], rec["file_metadata"]["frames"]))
    finally:
        server.stop()

    def delta(key: str) -> int:
        return sum(after[s]["counters"][key] - before[s]["counters"][key] for s in sids)

    dropped = delta("queue_dropped") + delta("missing_samples")
    samples = delta("samples")
    not_stored = sum(max(0, recorded - frames) for recorded, frames in stored)
    rss_mib = [m for _, m in rss]
    result = {
        "seconds": seconds,
        "elapsed_s": round(elapsed, 1),
        "sessions": SESSIONS,
        "rate_hz": RATE_HZ,
        "viewers": VIEWERS,
        "uploaders": uploaders,
        "samples": samples,
        "expected_samples": int(SESSIONS * RATE_HZ * elapsed),
        "lost_samples": dropped + not_stored,
        "checksum_failures": delta("checksum_failures"),
        "errors": tally.counts["errors"],
        "first_errors": tally.errors,
        "uploads": tally.counts["uploads"],
        "reports": tally.counts["reports"],
        "polls": tally.counts["polls"],
        "poll_latency_p50_ms": _pct(tally.poll_s, 50),
        "poll_latency_p95_ms": _pct(tally.poll_s, 95),
        "viewer_updates": tally.counts["updates"],
        "update_rate_per_viewer": tally.counts["updates"] / VIEWERS / seconds,
        "viewer_longest_silence_s": max(silences) if silences else None,
        "viewer_connect_max_s": max(connects) if connects else None,
        "viewer_close_max_s": max(closes) if closes else None,
        "viewer_gaps_over_1s": [
            {"at_s": round(at - t0, 2), "length_s": round(n, 2), "session": sid}
            for at, n, sid in sorted(gaps)
        ],
        "latency_p99_ms": max(a["latency"]["p99_ms"] or 0.0 for a in after.values()),
        "rss_start_mib": rss_mib[0] if rss_mib else None,
        "rss_end_mib": rss_mib[-1] if rss_mib else None,
        "rss_max_mib": max(rss_mib) if rss_mib else None,
        "rss_slope_mib_per_min": slope_mib_per_min(rss, WARMUP_S),
        "rss_slope_second_half_mib_per_min": slope_mib_per_min(rss, elapsed / 2),
        "rss_total_start_mib": rss_total[0][1] if rss_total else None,
        "rss_total_end_mib": rss_total[-1][1] if rss_total else None,
        "rss_total_slope_mib_per_min": slope_mib_per_min(rss_total, WARMUP_S),
        "rss_total_slope_second_half_mib_per_min": slope_mib_per_min(rss_total, elapsed / 2),
        "rss_series": [[round(t, 1), round(m, 1)] for t, m in rss],
    }
    result["passed"] = bool(result["errors"] == 0 and result["lost_samples"] == 0)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--write-docs", action="store_true")
    parser.add_argument("--uploaders", type=int, default=UPLOADERS, help="(diagnosis)")
    parser.add_argument("--no-reports", action="store_true", help="uploads only (diagnosis)")
    args = parser.parse_args()
    os.environ.pop("TREMORLAB_DATABASE_URL", None)
    with tempfile.TemporaryDirectory(prefix="tremorlab-soak-") as tmp:
        row = run(args.seconds, Path(tmp), uploaders=args.uploaders, reports=not args.no_reports)
    result = {"benchmark": "soak", "machine": machine(), **row}
    print(json.dumps(result, indent=2))
    save("soak", result)
    if args.write_docs:
        m = result["machine"]
        lines = [
            "## Soak (bench/soak.py)",
            "",
            f"A real server for {row['seconds']:g} s: {SESSIONS} virtual-patient live sessions at "
            f"{RATE_HZ:g} Hz, all recording, {VIEWERS} WebSocket viewers, {UPLOADERS} clients "
            "uploading recordings and asking for their reports concurrently, a poller reading the "
            f"live status and the lists in a loop ({m['processor']}, {m['cpu_count']} cores, "
            f"Python {m['python']}, {m['date']}; a shared machine: figures are provisional).",
            "",
            "| measure | value |",
            "|---|---|",
            f"| errors (HTTP, transport, viewer) | {row['errors']} |",
            f"| lost samples (queue drops + gaps + not stored) | {row['lost_samples']} |",
            f"| samples tracked / expected | {row['samples']} / {row['expected_samples']} |",
            f"| uploads, reports made | {row['uploads']}, {row['reports']} |",
            f"| REST polls, latency p50 / p95 | {row['polls']}, {row['poll_latency_p50_ms']:.0f} / "
            f"{row['poll_latency_p95_ms']:.0f} ms |",
            f"| updates per viewer per second | {row['update_rate_per_viewer']:.1f} |",
            f"| longest silence a viewer saw (after connecting) | "
            f"{row['viewer_longest_silence_s']:.2f} s |",
            f"| slowest viewer connect / close handshake | {row['viewer_connect_max_s']:.2f} / "
            f"{row['viewer_close_max_s']:.2f} s |",
            f"| per-sample latency p99, worst session | {row['latency_p99_ms']:.1f} ms |",
            f"| server RSS start / end / max | {row['rss_start_mib']:.0f} / "
            f"{row['rss_end_mib']:.0f} / {row['rss_max_mib']:.0f} MiB |",
            f"| RSS slope after {WARMUP_S:g} s (least squares) | "
            f"{row['rss_slope_mib_per_min']:+.2f} MiB/min |",
            f"| RSS slope, second half | {row['rss_slope_second_half_mib_per_min']:+.2f} MiB/min |",
            f"| server + session processes RSS start / end | {row['rss_total_start_mib']:.0f} / "
            f"{row['rss_total_end_mib']:.0f} MiB |",
            f"| their slope after {WARMUP_S:g} s / second half | "
            f"{row['rss_total_slope_mib_per_min']:+.2f} / "
            f"{row['rss_total_slope_second_half_mib_per_min']:+.2f} MiB/min |",
        ]
        write_docs_section("soak", "\n".join(lines))


if __name__ == "__main__":
    main()
