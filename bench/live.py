"""Benchmark of live sessions under load (issue: the live session).

Part A, load: a real ``tremorlab serve`` in its own process; N virtual-patient sessions at R Hz
(each its own pty pair and threads, the EKF on every sample), V WebSocket viewers in total
spread over them, for ``--seconds``. Reported per load: per-sample latency from frame arrival to
its estimate (the path the FES controller uses; measured inside the server), frames dropped
(source queue drops + missing samples), updates the viewers received and the update latency
(the newest frame's arrival to the viewer's receipt, same host clock), the server's CPU (% of one
core) and peak RSS. Targets: p99 < 5 ms and zero dropped samples at 4 x 1 kHz or 16 x 100 Hz with
20 viewers; the search reports the largest load that still meets them.

Part B, stop latencies: an e-stop request over HTTP until the emulated stimulator stops, and an
IMU unplug (of the virtual patient, through the API) until it stops, timed on the machine's
monotonic clock, which the server, the session processes and this client share.

Prints JSON; ``--write-docs`` updates docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import websockets

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.server import (
    Server,
    child_pids,
    free_port,
    make_user_token,
    python_exiting_with_parent,
)

from _common import RESULTS, machine, save, write_docs_section

API = "/api/v1"
CLK_TCK = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def _descendants(pid: int) -> list[int]:
    """Every live process below ``pid`` (session processes, report workers, ...)."""
    out, frontier = [], [pid]
    while frontier:
        kids = child_pids(frontier.pop())
        out += kids
        frontier += kids
    return out


def _tree_cpu_s(pids: list[int]) -> float:
    total = 0.0
    for p in pids:
        try:
            total += _cpu_s(p)
        except (OSError, ValueError, IndexError):
            continue  # it ended
    return total


def _peak_rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


async def _viewer(url: str, stop: asyncio.Event, stats: dict[str, Any]) -> None:
    async with websockets.connect(url, max_size=2**22) as ws:
        while not stop.is_set():
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=0.5)
            except TimeoutError:
                continue
            now = time.time()
            msg = json.loads(raw)
            if msg.get("type") == "update":
                stats["updates"] += 1
                stats["points"] += len(msg.get("t_s") or [])
                if msg.get("frame_host_unix_s"):
                    stats["lat"].append(now - msg["frame_host_unix_s"])


def _start_patients(n: int, rate_hz: float, where: Path) -> list[subprocess.Popen[str]]:
    """``n`` virtual patients as devices of their own: ``tremorlab simulate`` processes, each on
    its pty behind a link, writing in 4 ms packets as the in-session patient does."""
    procs = []
    for k in range(n):
        procs.append(
            subprocess.Popen(
                python_exiting_with_parent(
                    *("-m", "tremorlab", "simulate", "--protocol", "tlb"),
                    *("--rate", f"{rate_hz:g}", "--seed", str(k), "--gravity", "0"),
                    *("--chunk-ms", "4", "--link", str(where / f"imu-{k}")),
                ),
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                text=True,
            )
        )
    for proc in procs:
        if proc.stdout is None or not proc.stdout.readline().strip():
            raise RuntimeError("a virtual patient did not start")
    return procs


def _wait_for(what: str, check: Callable[[], bool], timeout_s: float, poll_s: float = 0.02) -> None:
    deadline = time.monotonic() + timeout_s
    while not check():
        if time.monotonic() > deadline:
            raise RuntimeError(f"{what} within {timeout_s:g} s")
        time.sleep(poll_s)


def _start_sessions(
    c: httpx.Client, patient: int, sources: list[dict[str, Any]]
) -> tuple[list[int], list[float]]:
    """One live session per source, all tracking, recording on (which also restarts their
    latency figures); their ids and each start's seconds. A failure stops what it started."""
    sids: list[int] = []
    starts: list[float] = []
    try:
        for k, source in enumerate(sources):
            t_start = time.monotonic()
            r = c.post(f"{API}/live/sessions", json={"patient_id": patient, "source": source})
            if r.is_error:
                raise RuntimeError(f"session {k + 1} of {len(sources)} did not start: {r.text}")
            starts.append(time.monotonic() - t_start)
            sids.append(r.json()["session_id"])
        _wait_for(
            "the sessions did not start tracking",
            lambda: all(c.get(f"{API}/live/sessions/{s}").json()["tracking"] for s in sids),
            120,
            poll_s=0.2,
        )
        for s in sids:
            c.post(f"{API}/live/sessions/{s}/record").raise_for_status()
    except Exception:
        _stop_sessions(c, sids)
        raise
    return sids, starts


def _stop_sessions(c: httpx.Client, sids: list[int]) -> None:
    for s in sids:
        with contextlib.suppress(httpx.HTTPError):
            c.post(f"{API}/live/sessions/{s}/stop")


def _viewer_stats(viewers: int) -> list[dict[str, Any]]:
    return [{"updates": 0, "points": 0, "lat": []} for _ in range(viewers)]


async def _watch(
    server: Server,
    token: str,
    sids: list[int],
    stats: list[dict[str, Any]],
    *,
    seconds: float | None = None,
    halt: threading.Event | None = None,
) -> None:
    """``len(stats)`` viewers spread over ``sids``, for ``seconds`` or until ``halt`` is set."""
    stop = asyncio.Event()
    tasks = [
        asyncio.create_task(
            _viewer(
                f"ws://127.0.0.1:{server.port}{API}/live/{sids[i % len(sids)]}/stream"
                f"?token={token}",
                stop,
                st,
            )
        )
        for i, st in enumerate(stats)
    ]
    if seconds is not None:
        await asyncio.sleep(seconds)
    while halt is not None and not halt.is_set():
        await asyncio.sleep(0.1)
    stop.set()
    await asyncio.gather(*tasks, return_exceptions=True)


def run_load(
    n: int,
    rate_hz: float,
    viewers: int,
    seconds: float,
    tmp: Path,
    *,
    external: bool = False,
    realtime_priority: int | None = None,
) -> dict[str, Any]:
    """One load; ``realtime_priority`` None: the server's default (Settings)."""
    data = Path(tempfile.mkdtemp(prefix=f"load-{n}-{int(rate_hz)}-", dir=tmp))  # loads repeat
    token = make_user_token(data)
    os.environ["TREMORLAB_MAX_LIVE_SESSIONS"] = "64"
    if realtime_priority is not None:
        os.environ["TREMORLAB_LIVE_REALTIME_PRIORITY"] = str(realtime_priority)
    patients = _start_patients(n, rate_hz, data) if external else []
    server = Server(data).start()
    headers = {"Authorization": f"Bearer {token}"}
    try:
        if server.proc is None:
            raise RuntimeError("no server process")
        pid = server.proc.pid
        # starting a session spawns an interpreter: under a heavy load that takes a while
        with httpx.Client(base_url=server.base, headers=headers, timeout=180) as c:
            patient = c.post(f"{API}/patients", json={"code": "BENCH-1"}).json()["id"]
            sources: list[dict[str, Any]] = [
                {"kind": "serial", "port": str(data / f"imu-{k}"), "rate_hz": rate_hz}
                if external
                else {"kind": "virtual", "rate_hz": rate_hz, "seed": k}
                for k in range(n)
            ]
            sids, starts = _start_sessions(c, patient, sources)
            time.sleep(1.0)
            before = {s: c.get(f"{API}/live/sessions/{s}").json() for s in sids}
            kids = _descendants(pid)
            pat = [p.pid for p in patients]
            cpu0, kids_cpu0, t0 = _cpu_s(pid), _tree_cpu_s(kids), time.monotonic()
            pat_cpu0 = _tree_cpu_s(pat)
            own0 = time.process_time()
            stats = _viewer_stats(viewers)
            asyncio.run(_watch(server, token, sids, stats, seconds=seconds))
            elapsed = time.monotonic() - t0
            cpu = (_cpu_s(pid) - cpu0) / elapsed * 100
            kids_cpu = (_tree_cpu_s(kids) - kids_cpu0) / elapsed * 100
            viewers_cpu = (time.process_time() - own0) / elapsed * 100
            patients_cpu = (_tree_cpu_s(pat) - pat_cpu0) / elapsed * 100
            after = {s: c.get(f"{API}/live/sessions/{s}").json() for s in sids}
            rss = _peak_rss_mib(pid)
            _stop_sessions(c, sids)
    finally:
        server.stop()
        os.environ.pop("TREMORLAB_MAX_LIVE_SESSIONS", None)
        os.environ.pop("TREMORLAB_LIVE_REALTIME_PRIORITY", None)
        for proc in patients:
            proc.terminate()
        for proc in patients:
            proc.wait(timeout=10)
    dropped = sum(
        (a["counters"]["queue_dropped"] - before[s]["counters"]["queue_dropped"])
        + (a["counters"]["missing_samples"] - before[s]["counters"]["missing_samples"])
        for s, a in after.items()
    )
    samples = sum(
        a["counters"]["samples"] - before[s]["counters"]["samples"] for s, a in after.items()
    )
    upd_lat = np.array([x for st in stats for x in st["lat"]]) * 1000
    updates = [st["updates"] for st in stats]
    row: dict[str, Any] = {
        "sessions": n,
        "session_start_max_s": round(max(starts), 2),
        "rate_hz": rate_hz,
        "viewers": viewers,
        "seconds": round(elapsed, 1),
        "samples": samples,
        "expected_samples": int(n * rate_hz * elapsed),
        "dropped_samples": dropped,
        "latency_p50_ms": max(a["latency"]["p50_ms"] for a in after.values()),
        "latency_p99_ms": max(a["latency"]["p99_ms"] for a in after.values()),
        "update_rate_per_viewer": statistics.median(updates) / elapsed if updates else 0.0,
        "update_latency_p50_ms": float(np.percentile(upd_lat, 50)) if upd_lat.size else None,
        "update_latency_p95_ms": float(np.percentile(upd_lat, 95)) if upd_lat.size else None,
        "cpu_pct_of_one_core": cpu,
        "session_processes_cpu_pct_of_one_core": kids_cpu,  # + the report worker (idle here)
        "viewers_cpu_pct_of_one_core": viewers_cpu,
        "patients": "external" if external else "in session",
        # what the readers ran under (the same for every session of a load)
        "reader_scheduling": sorted({a["scheduling"]["reader"] for a in after.values()}),
        "default_scheduling": realtime_priority is None,
        "patients_cpu_pct_of_one_core": patients_cpu if external else None,
        "peak_rss_mib": rss,
    }
    row["meets"] = bool(row["latency_p99_ms"] < 5.0 and dropped == 0)
    return row


def _attempt(
    n: int, rate_hz: float, viewers: int, seconds: float, tmp: Path, **kw: Any
) -> dict[str, Any]:
    """:func:`run_load`, or a row that says why the load could not run (it does not meet)."""
    try:
        return run_load(n, rate_hz, viewers, seconds, tmp, **kw)
    except RuntimeError as err:
        print(f"live: {n} x {rate_hz:g} Hz could not run: {err}", file=sys.stderr)
        return {
            "sessions": n,
            "rate_hz": rate_hz,
            "viewers": viewers,
            "error": str(err),
            "meets": False,
            "default_scheduling": kw.get("realtime_priority") is None,
        }


class _Background:
    """A load beside the measured session: ``n`` virtual-patient sessions at ``rate_hz`` (no
    FES, recording, as in :func:`run_load`) and ``viewers`` WebSocket viewers over them, until
    :meth:`stop`."""

    def __init__(
        self,
        c: httpx.Client,
        server: Server,
        token: str,
        patient: int,
        load: tuple[int, float, int],
    ) -> None:
        n, rate_hz, viewers = load
        sources = [{"kind": "virtual", "rate_hz": rate_hz, "seed": 100 + k} for k in range(n)]
        self.c = c
        self.sids, _ = _start_sessions(c, patient, sources)
        self.stats = _viewer_stats(viewers)
        self._halt = threading.Event()
        self._thread = threading.Thread(
            target=lambda: asyncio.run(
                _watch(server, token, self.sids, self.stats, halt=self._halt)
            ),
            daemon=True,
        )
        self._thread.start()

    def stop(self) -> dict[str, Any]:
        """Stop the viewers and the sessions; what the load did meanwhile (since recording)."""
        self._halt.set()
        self._thread.join(timeout=30)
        status = [self.c.get(f"{API}/live/sessions/{s}").json() for s in self.sids]
        _stop_sessions(self.c, self.sids)
        lat = np.array([x for st in self.stats for x in st["lat"]]) * 1000
        p99 = [
            a["latency"]["p99_ms"] for a in status if a.get("latency", {}).get("p99_ms") is not None
        ]
        return {
            "latency_p99_ms": max(p99) if p99 else None,
            "sessions_without_latency": len(status) - len(p99),
            "update_latency_p95_ms": float(np.percentile(lat, 95)) if lat.size else None,
            "viewers_with_updates": sum(st["updates"] > 0 for st in self.stats),
            "viewer_thread_ended": not self._thread.is_alive(),
            "reader_scheduling": sorted({a["scheduling"]["reader"] for a in status}),
        }


def stop_latencies(
    tmp: Path, repeats: int, *, load: tuple[int, float, int] | None = None
) -> dict[str, Any]:
    """E-stop over HTTP -> the emulated stimulator stops, and IMU unplug -> it stops; with
    ``load`` (sessions, rate, viewers), while that load runs beside the measured session.

    The emulator runs in the session's process; its stop times (``time.monotonic``, a clock
    shared by every process of the machine) come back in the session's status. A stop counts
    only if it is the one asked for (its stop reason says e-stop, or the IMU source); a stop the
    safety layer made by itself first (stale data, say) is recorded apart, with its reason, and
    so is a stop the emulator did not report within 5 s.
    """
    data = Path(tempfile.mkdtemp(prefix="latency-", dir=tmp))
    token = make_user_token(data)
    previous = {k: os.environ.get(k) for k in ("TREMORLAB_MAX_LIVE_SESSIONS", _LISTENER_ENV)}
    os.environ["TREMORLAB_MAX_LIVE_SESSIONS"] = "64"
    os.environ[_LISTENER_ENV] = str(free_port())
    fes = {
        "current_ma": [20, 20],
        "pw_min_us": [100, 100],
        "pw_max_us": [300, 300],
        "settle_s": 0.5,
        "baseline_s": 1.0,
        "hold_s": 0.5,
    }
    measured: dict[str, list[float]] = {k: [] for k in _STOP_KINDS}
    # (request -> the safety layer's stop, that stop -> the emulated stimulator), ms
    split: dict[str, list[tuple[float, float]]] = {k: [] for k in _STOP_KINDS}
    other: list[dict[str, Any]] = []  # stops not made by the request, stops not seen
    beside: dict[str, Any] | None = None
    try:
        with (
            Server(data) as server,
            # starting a session spawns an interpreter: under a heavy load that takes a while
            httpx.Client(
                base_url=server.base, headers={"Authorization": f"Bearer {token}"}, timeout=180
            ) as c,
            contextlib.closing(_StopClient(token)) as stops,
        ):
            patient = c.post(f"{API}/patients", json={"code": "LAT-1"}).json()["id"]
            _wait_for(
                "the server's stop listener did not start",
                lambda: c.get(f"{API}/live/stop-listener").json()["port"] is not None,
                30,
            )
            port = c.get(f"{API}/live/stop-listener").json()["port"]
            bases = {"listener": f"http://127.0.0.1:{port}", "main": server.base}
            background = _Background(c, server, token, patient, load) if load else None
            try:
                for k in range(repeats):
                    kind = _STOP_KINDS[k % len(_STOP_KINDS)]
                    outcome = _one_stop(c, stops, bases, patient, fes, k, kind)
                    if "latency_ms" in outcome:
                        measured[kind].append(outcome["latency_ms"])
                        if "split_ms" in outcome:
                            split[kind].append(outcome["split_ms"])
                    else:
                        other.append(outcome)
            finally:
                if background is not None:
                    beside = background.stop()
    finally:
        for key, value in previous.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
    out: dict[str, Any] = {}
    if load is not None:
        out["load"] = {
            "sessions": load[0],
            "rate_hz": load[1],
            "viewers": load[2],
            **(beside or {}),
        }
    return out | {
        "estop_to_stimulator_ms": _stop_figures(measured["estop"], split["estop"], 50),
        "listener_estop_to_stimulator_ms": _stop_figures(
            measured["listener"], split["listener"], 50
        ),
        "unplug_to_stimulator_ms": _stop_figures(measured["unplug"], split["unplug"], 100),
        "other_outcomes": other,
    }


class _StopClient:
    """The stop requests, sent from a process of their own at real-time priority (as from a
    clinician's machine, which the bench's own viewers do not load): ``post`` returns the
    ``time.monotonic()`` just before the request went out, and its status code."""

    def __init__(self, token: str) -> None:
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")
        self._conn, theirs = ctx.Pipe()
        self._proc = ctx.Process(target=_stop_client_main, args=(theirs, token), daemon=True)
        self._proc.start()
        theirs.close()

    def post(self, url: str) -> tuple[float, int]:
        self._conn.send(url)
        if not self._conn.poll(60):
            raise RuntimeError(f"the stop client did not answer for {url}")
        t0, code = self._conn.recv()
        return float(t0), int(code)

    def close(self) -> None:
        self._conn.close()
        self._proc.join(timeout=10)


def _stop_client_main(conn: Any, token: str) -> None:
    from tremorlab.scheduling import try_realtime

    try_realtime(20)  # above the sessions' readers and stop paths: the client is not measured
    with httpx.Client(headers={"Authorization": f"Bearer {token}"}, timeout=30) as client:
        while True:
            try:
                url = conn.recv()
            except EOFError:
                return
            t0 = time.monotonic()
            try:
                code = client.post(url).status_code
            except httpx.HTTPError:
                code = 0
            conn.send((t0, code))


_LISTENER_ENV = "TREMORLAB_STOP_LISTENER_PORT"
# an e-stop to the main port, one to the stop listener, an IMU unplug (in turn)
_STOP_KINDS = ("estop", "listener", "unplug")


def _one_stop(
    c: httpx.Client,
    stops: _StopClient,
    bases: dict[str, str],
    patient: int,
    fes: dict[str, Any],
    k: int,
    kind: str,
) -> dict[str, Any]:
    """One FES session, stimulating, stopped by an e-stop (to the main port or to the stop
    listener) or an unplug, each sent by ``stops``: its latency (and split at the safety
    layer), or what happened instead."""
    body = {
        "patient_id": patient,
        "fes": fes,
        "source": {"kind": "virtual", "rate_hz": 100, "seed": k},
    }
    sid = c.post(f"{API}/live/sessions", json=body).json()["session_id"]
    url = f"{API}/live/sessions/{sid}"
    try:
        _wait_for(
            "the FES session did not start tracking", lambda: c.get(url).json()["tracking"], 120
        )
        c.post(f"{url}/fes/enable").raise_for_status()
        deadline = time.monotonic() + 30
        while not (status := c.get(url).json())["emulator"]["active"]:
            if time.monotonic() > deadline:  # recorded with what the session said, not raised
                return {
                    "run": k + 1,
                    "kind": kind,
                    "outcome": "the stimulator did not start within 30 s",
                    "stop_reason": (status.get("fes") or {}).get("stop_reason"),
                    "fes": status.get("fes"),
                    "source": status.get("source"),
                }
            time.sleep(0.05)
        time.sleep(0.5)
        before = c.get(url).json()
        if not before["emulator"]["active"]:
            return {
                "run": k + 1,
                "kind": kind,
                "outcome": "stopped by itself before the request",
                "stop_reason": (before.get("fes") or {}).get("stop_reason"),
            }
        base = bases["listener" if kind == "listener" else "main"]
        path = f"{url}/virtual/unplug" if kind == "unplug" else f"{url}/estop"
        t0, code = stops.post(base + path)
        if code != 200:
            raise RuntimeError(f"{kind}: POST {path} answered {code}")
        deadline = time.monotonic() + 5
        while True:
            status = c.get(url).json()
            em = status["emulator"]
            seen = [t for t in em["stops_s"] if t >= t0]
            if seen and not em["active"]:
                break
            if time.monotonic() > deadline:
                return {
                    "run": k + 1,
                    "kind": kind,
                    "outcome": "no stop seen within 5 s",
                    "emulator": em,
                    "since_request_s": [t - t0 for t in em["stops_s"]],
                    "fes": status.get("fes"),
                    "source": status.get("source"),
                }
            time.sleep(0.01)
        f = status.get("fes") or {}
        reason = str(f.get("stop_reason") or "")
        ours = reason.startswith("IMU source" if kind == "unplug" else "e-stop")
        if not ours:
            return {
                "run": k + 1,
                "kind": kind,
                "outcome": "stopped by the safety layer first",
                "stop_reason": reason,
                "after_request_ms": (seen[0] - t0) * 1000,
            }
        out: dict[str, Any] = {"latency_ms": (seen[0] - t0) * 1000}
        at = f.get("stopped_at_s")
        if at is not None and t0 <= at <= seen[0]:
            out["split_ms"] = ((at - t0) * 1000, (seen[0] - at) * 1000)
        return out
    finally:
        c.post(f"{url}/stop")


def _stop_figures(
    total_ms: list[float], split: list[tuple[float, float]], target_ms: float
) -> dict[str, Any]:
    out: dict[str, Any] = {
        "median": statistics.median(total_ms) if total_ms else None,
        "max": max(total_ms) if total_ms else None,
        "n": len(total_ms),
        "target": target_ms,
        "all_ms": [round(x, 2) for x in total_ms],
    }
    if split:
        to_safety, to_device = zip(*split, strict=True)
        out["split_n"] = len(split)
        out["to_safety_layer_ms"] = {"median": statistics.median(to_safety), "max": max(to_safety)}
        out["safety_layer_to_stimulator_ms"] = {
            "median": statistics.median(to_device),
            "max": max(to_device),
        }
    return out


STOP_LOADS: tuple[tuple[int, float, int], ...] = (
    (4, 1000.0, 20),
    (16, 100.0, 20),
    (10, 1000.0, 20),
)


def stops_under_load(tmp: Path, repeats: int = 15) -> list[dict[str, Any]]:
    """:func:`stop_latencies` on an idle server, then beside each of :data:`STOP_LOADS`."""
    out = []
    for load in (None, *STOP_LOADS):
        if load is not None:
            print(
                f"live: stops beside {load[0]} x {load[1]:g} Hz, {load[2]} viewers", file=sys.stderr
            )
        try:
            out.append(stop_latencies(tmp, repeats, load=load))
        except (RuntimeError, httpx.HTTPError) as err:  # a load that cannot run is a row
            print(f"live: stops beside {load}: {err}", file=sys.stderr)
            row: dict[str, Any] = {"error": str(err)}
            if load is not None:
                row["load"] = {"sessions": load[0], "rate_hz": load[1], "viewers": load[2]}
            out.append(row)
    return out


def largest_meetings(rows: list[dict[str, Any]]) -> dict[str, int]:
    """:func:`largest_meeting` at both rates, as the result records it."""
    return {
        "1000_hz_sessions": largest_meeting(rows, 1000.0),
        "100_hz_sessions": largest_meeting(rows, 100.0),
    }


def largest_meeting(rows: list[dict[str, Any]], rate_hz: float) -> int:
    """The largest number of sessions at ``rate_hz`` such that every run of it and of every
    smaller load tried met the targets (0 if the smallest did not), with the server's default
    scheduling (the runs with real-time priority off are a comparison)."""
    ok: dict[int, bool] = {}
    for r in rows:
        if r["rate_hz"] == rate_hz and r.get("default_scheduling", True):
            ok[r["sessions"]] = ok.get(r["sessions"], True) and r["meets"]
    best = 0
    for n in sorted(ok):
        if not ok[n]:
            break
        best = n
    return best


def _median_max(f: dict[str, Any]) -> str:
    if not f["n"]:
        return "none measured"
    return f"{f['median']:.1f} / {f['max']:.1f} ms (n = {f['n']})"


def docs_section(result: dict[str, Any]) -> str:
    m, rows = result["machine"], result["loads"]
    seconds, repeats = result["seconds_per_load"], result["repeats"]
    lines = [
        "## Live sessions (`bench/live.py`)",
        "",
        f"{m['date']}, {m['processor']}, {m['cpu_count']} cores. A real server process; "
        "virtual patients on ptys (tlb frames through pyserial), the EKF (fast engine) on "
        f"every sample, recording on, WebSocket viewers; {seconds:g} s per load.",
        "",
        "| sessions x rate | reader | viewers | samples (expected) | dropped | frame->estimate "
        "p50 / p99 | updates/s per viewer | frame->viewer p50 / p95 | CPU, % of a core: "
        "server / its child processes (sessions, report worker) / viewers | server peak RSS "
        "| meets |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    order = sorted(  # stable: run order within a load
        rows, key=lambda r: (not r.get("default_scheduling", True), -r["rate_hz"], r["sessions"])
    )
    for r in order:
        if "error" in r:
            lines.append(
                f"| {r['sessions']} x {r['rate_hz']:g} Hz | | {r['viewers']} | could not run: "
                f"{r['error']} | | | | | | | NO |"
            )
            continue
        lines.append(
            f"| {r['sessions']} x {r['rate_hz']:g} Hz | {', '.join(r['reader_scheduling'])} | "
            f"{r['viewers']} | {r['samples']:,} "
            f"({r['expected_samples']:,}) | {r['dropped_samples']} | "
            f"{r['latency_p50_ms']:.2f} / {r['latency_p99_ms']:.2f} ms | "
            f"{r['update_rate_per_viewer']:.1f} | {r['update_latency_p50_ms']:.1f} / "
            f"{r['update_latency_p95_ms']:.1f} ms | {r['cpu_pct_of_one_core']:.0f} / "
            f"{r['session_processes_cpu_pct_of_one_core']:.0f} / "
            f"{r['viewers_cpu_pct_of_one_core']:.0f} | "
            f"{r['peak_rss_mib']:.0f} MiB | {'yes' if r['meets'] else 'NO'} |"
        )
    best = result["largest_meeting_targets"]

    def met(default: bool) -> str:
        target_runs = {
            (n, rate): [
                r
                for r in rows
                if (r["sessions"], r["rate_hz"]) == (n, rate)
                and r.get("default_scheduling", True) == default
            ]
            for n, rate in ((4, 1000.0), (16, 100.0))
        }
        return ", ".join(
            f"{n} x {rate:g} Hz met them in {sum(r['meets'] for r in runs)} of {len(runs)}"
            for (n, rate), runs in target_runs.items()
            if runs
        )

    default_reader = sorted(  # (a row that could not run has none)
        {
            x
            for r in rows
            if r.get("default_scheduling", True)
            for x in r.get("reader_scheduling", ())
        }
    )
    compared = any(not r.get("default_scheduling", True) for r in rows)
    e, u = result["estop_to_stimulator_ms"], result["unplug_to_stimulator_ms"]
    lines += [
        "",
        f"With the server's default scheduling (readers under {', '.join(default_reader)}) "
        f"the two target loads ran {repeats} times each (one row per run): {met(True)}. "
        "Largest loads meeting p99 < 5 ms with zero dropped samples in every run, and every "
        f"smaller load with them: {best['1000_hz_sessions']} sessions at 1 kHz, "
        f"{best['100_hz_sessions']} at 100 Hz (of those tried)."
        + (
            f" For comparison, with real-time priority off (the normal scheduler, "
            f"`TREMORLAB_LIVE_REALTIME_PRIORITY=0`): {met(False)}."
            if compared
            else ""
        ),
        "",
        f"E-stop over HTTP until the emulated stimulator stops: median {e['median']:.1f} ms, "
        f"max {e['max']:.1f} ms (n = {e['n']}; target < 50 ms). IMU unplug until it stops: "
        f"median {u['median']:.1f} ms, max {u['max']:.1f} ms (n = {u['n']}; target < 100 ms).",
    ]
    under = result.get("stops_under_load")
    if under:
        sm = result["stops_machine"]
        lines += [
            "",
            f"The figures above come from the load runs' machine. Stops under load ({sm['date']}, "
            f"{sm['processor']}, {sm['cpu_count']} cores; the measured FES session beside the "
            "load's sessions (recording) and viewers, alternately e-stop and unplug over HTTP; "
            "only stops whose reason is the request count):",
            "",
            "| beside | e-stop -> stimulator median / max | of which request -> safety layer, "
            "safety layer -> stimulator (median / max) | e-stop to the stop listener -> "
            "stimulator median / max | unplug -> stimulator median / max "
            "| other outcomes | the load meanwhile: frame->estimate p99, frame->viewer p95 |",
            "|---|---|---|---|---|---|---|",
        ]
        for x in under:
            ld = x.get("load")
            what = "nothing (idle server)"
            if ld:
                what = f"{ld['sessions']} x {ld['rate_hz']:g} Hz, {ld['viewers']} viewers"
            if "error" in x:
                lines.append(f"| {what} | could not run: {x['error']} | | | | | |")
                continue
            listener = x.get("listener_estop_to_stimulator_ms")
            e, u = x["estop_to_stimulator_ms"], x["unplug_to_stimulator_ms"]
            during = ""
            if ld:
                p99, p95 = ld.get("latency_p99_ms"), ld.get("update_latency_p95_ms")
                during = (
                    ("-" if p99 is None else f"{p99:.2f} ms")
                    + ", "
                    + ("no updates" if p95 is None else f"{p95:.0f} ms")
                )
            split = ""
            if "to_safety_layer_ms" in e:
                a, b = e["to_safety_layer_ms"], e["safety_layer_to_stimulator_ms"]
                split = (
                    f"{a['median']:.1f} / {a['max']:.1f} ms, {b['median']:.1f} / {b['max']:.1f} ms"
                )
            others = "; ".join(
                f"{o['kind']}: {o['outcome']}"
                + (f" ({o['stop_reason']})" if o.get("stop_reason") else "")
                for o in x.get("other_outcomes", [])
            )
            lines.append(
                f"| {what} | {_median_max(e)} | {split} "
                f"| {_median_max(listener) if listener else 'not measured'} "
                f"| {_median_max(u)} | {others or 'none'} | {during} |"
            )
        lines += ["", "Targets: e-stop < 50 ms, unplug < 100 ms."]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--write-docs", action="store_true")
    parser.add_argument(
        "--docs-from-results",
        action="store_true",
        help="rewrite the docs section from bench/results/live.json, running nothing",
    )
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--quick", action="store_true", help="only the two target loads")
    parser.add_argument("--repeats", type=int, default=3, help="runs of each target load")
    parser.add_argument(
        "--load",
        action="append",
        metavar="N:RATE:VIEWERS",
        help="run only these loads (repeatable), e.g. 4:1000:20; prints, saves nothing",
    )
    parser.add_argument(
        "--realtime-priority",
        type=int,
        help="the server's live_realtime_priority for --load runs (default: its Settings)",
    )
    parser.add_argument(
        "--no-comparison",
        action="store_true",
        help="skip the runs of the target loads with real-time priority off",
    )
    parser.add_argument(
        "--stops-under-load",
        action="store_true",
        help="only the stop latencies, idle and beside each target load (and 10 x 1 kHz); "
        "merged into bench/results/live.json and the docs",
    )
    parser.add_argument(
        "--patients",
        choices=("session", "external"),
        default="session",
        help="virtual patients inside the session processes, or as tremorlab simulate devices",
    )
    args = parser.parse_args()
    if args.docs_from_results:
        saved = json.loads((RESULTS / "live.json").read_text())
        if "seconds_per_load" not in saved or "repeats" not in saved:
            parser.error("bench/results/live.json does not say its seconds per load and repeats")
        saved["largest_meeting_targets"] = largest_meetings(saved["loads"])
        save("live", saved)
        write_docs_section("live", docs_section(saved))
        return
    if args.stops_under_load:
        saved = json.loads((RESULTS / "live.json").read_text())
        with tempfile.TemporaryDirectory() as tmpdir:
            saved["stops_under_load"] = stops_under_load(Path(tmpdir))
        saved["stops_machine"] = machine()
        print(json.dumps(saved["stops_under_load"], indent=2))
        save("live", saved)
        if args.write_docs:
            write_docs_section("live", docs_section(saved))
        return
    if args.load and args.write_docs:
        parser.error("--write-docs needs the whole set of loads, not --load")
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        # the two target loads, each run ``--repeats`` times: one run's p99 can be a quiet or a
        # busy quarter-minute of a shared machine; "meets" needs every run to meet
        # (sessions, rate, viewers, real-time priority: None = the server's default)
        loads: list[tuple[int, float, int, int | None]] = [
            (4, 1000.0, 20, None),
            (16, 100.0, 20, None),
        ] * args.repeats
        if args.load:
            loads = [
                (int(n), float(r), int(v), args.realtime_priority)
                for n, r, v in (x.split(":") for x in args.load)
            ]
        elif not args.quick:
            loads += [
                (2, 1000.0, 20, None),
                (5, 1000.0, 20, None),
                (6, 1000.0, 20, None),
                (8, 1000.0, 20, None),
                (10, 1000.0, 20, None),
                (8, 100.0, 20, None),
                (12, 100.0, 20, None),
                (24, 100.0, 20, None),
                (32, 100.0, 20, None),
            ]
        if not args.load and not args.no_comparison:
            loads += [(4, 1000.0, 20, 0), (16, 100.0, 20, 0)] * args.repeats
        external = args.patients == "external"
        rows = [
            _attempt(n, r, v, args.seconds, tmp, external=external, realtime_priority=p)
            for n, r, v, p in loads
        ]
        lat = {} if args.load else stop_latencies(tmp, repeats=15)  # by hand: the loads only
        if not args.load and not args.quick:
            lat["stops_under_load"] = stops_under_load(tmp)
            lat["stops_machine"] = machine()
    result = {
        "benchmark": "live",
        "machine": machine(),
        "seconds_per_load": args.seconds,
        "repeats": args.repeats,
        "loads": rows,
        **lat,
        "largest_meeting_targets": largest_meetings(rows),
    }
    print(json.dumps(result, indent=2))
    if not args.load:  # a hand-picked load is not the benchmark's record
        save("live", result)
    if args.write_docs:
        write_docs_section("live", docs_section(result))


if __name__ == "__main__":
    main()
