"""The report worker processes end with their server, however it ends.

uvicorn ends a SIGTERMed server by re-raising the signal after its shutdown, so ``atexit`` never
runs there, and a server killed with SIGKILL runs nothing: each worker watches for its server and
exits by itself. Before, every server start left a worker behind (bench/live.py's runs left one
per load).
"""

import os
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


def _wait_for_worker(server: Server) -> list[int]:
    assert server.proc is not None
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        workers = [p for p in child_pids(server.proc.pid) if b"spawn_main" in _cmdline(p)]
        if workers:
            return workers
        time.sleep(0.1)
    raise AssertionError("the server started no report worker")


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
