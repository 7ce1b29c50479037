"""The report worker processes end with their server, however it ends; and the test harness's
server ends with the test run or benchmark that started it.

uvicorn ends a SIGTERMed server by re-raising the signal after its shutdown, so ``atexit`` never
runs there, and a server killed with SIGKILL runs nothing: each worker watches for its server and
exits by itself. Before, every server start left a worker behind (bench/live.py's runs left one
per load).
"""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.server import Server, child_pids


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""  # it ended


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _initialised(pid: int) -> bool:
    """A report worker that ran its initializer, which sets nice +10 and then starts the
    thread that watches for the server (``/proc/<pid>/stat`` field 19 is the nice value)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return False
    return int(fields[16]) == 10


def _listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.5):
            return True
    except OSError:
        return False


def _wait_for_worker(server: Server) -> list[int]:
    """The processes the server spawned (its report workers first, then its stop listener, on
    the server's port + 1), once each has started watching for its server. A process killed
    while still in its interpreter's start-up (more than 4 s here, far more at nice +10 on a
    loaded machine) exits only when it gets there, later than the 10 s the test allows."""
    assert server.proc is not None
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        spawned = [p for p in child_pids(server.proc.pid) if b"spawn_main" in _cmdline(p)]
        workers = [p for p in spawned if _initialised(p)]
        others = [p for p in spawned if p not in workers]
        if workers and (not others or (len(others) == 1 and _listening(server.port + 1))):
            time.sleep(0.2)  # the watching thread starts right after the nice
            return workers + others
        time.sleep(0.1)
    raise AssertionError("the server's report worker and stop listener did not start")


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc")
@pytest.mark.parametrize("how", ["sigterm", "sigkill"])
def test_no_report_worker_outlives_its_server(tmp_path: Path, how: str) -> None:
    # an empty MALLOC_ARENA_MAX counts as unset: the server's own limit (2) must reach the worker
    server = Server(tmp_path, env={"MALLOC_ARENA_MAX": ""}).start()
    try:
        workers = _wait_for_worker(server)
        # the server limits malloc arenas for itself and what it spawns (Settings.malloc_arena_max)
        environ = Path(f"/proc/{workers[0]}/environ").read_bytes().split(b"\0")
        assert b"MALLOC_ARENA_MAX=2" in environ
        if how == "sigterm":
            server.stop()
        else:
            server.kill9()
    finally:
        server.stop()
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [p for p in workers if _alive(p)]
    for p in left:
        os.kill(p, 9)
    assert not left, f"report worker(s) {left} outlived the server ({how})"


_HARNESS = """
import sys, time
from pathlib import Path
from tests.server import Server
server = Server(Path(sys.argv[1])).start()
print(server.proc.pid, flush=True)
time.sleep(600)
"""


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc")
def test_a_harness_killed_with_sigkill_leaves_no_server(tmp_path: Path) -> None:
    # bench/live.py killed with SIGKILL once left its server running for two hours
    root = Path(__file__).resolve().parents[2]
    harness = subprocess.Popen(
        [sys.executable, "-c", _HARNESS, str(tmp_path / "data")],
        cwd=root,
        stdout=subprocess.PIPE,
        text=True,
    )
    server_pid = 0
    try:
        assert harness.stdout is not None
        server_pid = int(harness.stdout.readline())
        assert _alive(server_pid)
        harness.send_signal(signal.SIGKILL)
        harness.wait(timeout=10)
        deadline = time.monotonic() + 30
        while _alive(server_pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = _alive(server_pid)
    finally:
        harness.kill()
        harness.wait(timeout=10)
        if harness.stdout is not None:
            harness.stdout.close()
        if server_pid and _alive(server_pid):
            os.kill(server_pid, signal.SIGKILL)
    assert not left, "the server outlived the harness that started it"
