"""A real ``tremorlab serve`` in a subprocess, for tests that need the whole server (crash and
restart, the browser)."""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from types import TracebackType
from typing import Any

import httpx

__all__ = [
    "API",
    "Server",
    "child_pids",
    "free_port",
    "make_user_token",
    "python_exiting_with_parent",
    "start_stimulating_session",
    "start_virtual_session",
]

API = "/api/v1"


def child_pids(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (a server's session and report worker processes),
    read from Linux's /proc; empty where there is none."""
    out = []
    proc = Path("/proc")
    for entry in proc.iterdir() if proc.is_dir() else ():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue  # it ended
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry.name))
    return out


# Run first in the server's process, then replaced by the server (same pid): SIGTERM when the
# process that started it dies, so a test run or benchmark killed with SIGKILL leaves no server
# running (prctl PR_SET_PDEATHSIG, which survives exec; Linux only, elsewhere it just starts).
# The signal follows the *thread* that started the child: start servers from a thread that
# outlives them (the main thread, as every test and benchmark does).
_EXIT_WITH_PARENT = """
import ctypes, os, signal, sys
try:
    ctypes.CDLL(None).prctl(1, signal.SIGTERM, 0, 0, 0)  # 1 = PR_SET_PDEATHSIG
except (OSError, AttributeError):
    pass
else:
    if os.getppid() != int(sys.argv[1]):
        sys.exit(1)  # the parent died before the prctl took effect
os.execv(sys.executable, [sys.executable, *sys.argv[2:]])
"""


def python_exiting_with_parent(*args: str) -> list[str]:
    """The command line ``python ARGS`` for ``subprocess.Popen``, as a process that gets SIGTERM
    when the calling thread's process dies (see above)."""
    return [sys.executable, "-c", _EXIT_WITH_PARENT, str(os.getpid()), *args]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _env(data_dir: Path, extra: dict[str, str] | None = None) -> dict[str, str]:
    env = {**os.environ, "TREMORLAB_DATA_DIR": str(data_dir)}
    env.pop("TREMORLAB_DATABASE_URL", None)
    env.update(extra or {})
    return env


# `tremorlab users create NAME --role ROLE --password-stdin`, then `tremorlab tokens create
# --user NAME`, in one process (each command alone is a second of interpreter start-up and
# imports): what the first prints goes to stderr, the token alone to stdout
_USER_AND_TOKEN = """
import contextlib, sys
from tremorlab.cli import main
name, role = sys.argv[1:]
with contextlib.redirect_stdout(sys.stderr):
    created = main(["users", "create", name, "--role", role, "--password-stdin"])
sys.exit(created or main(["tokens", "create", "--user", name]))
"""


def make_user_token(
    data_dir: Path,
    username: str = "clin",
    role: str = "clinician",
    *,
    env: dict[str, str] | None = None,
    password: str = "correct horse battery",
) -> str:
    """Create a user with the CLI and return a new API token for it (``env``: extra
    environment variables, as a :class:`Server`'s: a database URL...)."""
    out = subprocess.run(
        [sys.executable, "-c", _USER_AND_TOKEN, username, role],
        input=password + "\n",
        text=True,
        env=_env(data_dir, env),
        check=True,
        capture_output=True,
        timeout=120,
    )
    return out.stdout.strip()


class Server:
    """``tremorlab serve`` on a free port with ``data_dir`` (and extra environment variables,
    a database URL...); a context manager."""

    def __init__(self, data_dir: Path, *extra: str, env: dict[str, str] | None = None) -> None:
        self.data_dir = data_dir
        self.env = env or {}
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.extra = extra
        self.proc: subprocess.Popen[str] | None = None
        self.log = data_dir.parent / f"server-{self.port}.log"

    def start(self, timeout_s: float = 60.0) -> "Server":
        self.data_dir.mkdir(parents=True, exist_ok=True)
        out = self.log.open("w")
        self.proc = subprocess.Popen(
            python_exiting_with_parent(
                "-m", "tremorlab", "serve", "--port", str(self.port), *self.extra
            ),
            stdout=out,
            stderr=subprocess.STDOUT,
            text=True,
            env=_env(self.data_dir, self.env),
        )
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                if httpx.get(f"{self.base}/health", timeout=1).status_code == 200:
                    return self
            except httpx.TransportError:
                pass
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"the server did not start:\n{self.log.read_text()}")
            time.sleep(0.1)

    def kill9(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=10)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def __enter__(self) -> "Server":
        return self.start()

    def __exit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()


def start_stimulating_session(
    c: httpx.Client, patient_code: str, fes: dict[str, Any], *, record: bool = False
) -> int:
    """A new patient and a virtual-patient session with FES (``fes``: the API's fes options),
    recording if ``record``, FES enabled and the emulated stimulator stimulating; its id."""
    pid = c.post(f"{API}/patients", json={"code": patient_code}).json()["id"]
    r = c.post(f"{API}/live/sessions", json={"patient_id": pid, "fes": fes}, timeout=60.0)
    assert r.status_code == 201, r.text
    sid: int = r.json()["session_id"]
    deadline = time.monotonic() + 60
    while not c.get(f"{API}/live/sessions/{sid}").json()["tracking"]:
        assert time.monotonic() < deadline, "no tracking"
        time.sleep(0.1)
    if record:
        assert c.post(f"{API}/live/sessions/{sid}/record").status_code == 200
    assert c.post(f"{API}/live/sessions/{sid}/fes/enable").status_code == 200
    while not (c.get(f"{API}/live/sessions/{sid}").json().get("emulator") or {}).get("active"):
        assert time.monotonic() < deadline, "no stimulation"
        time.sleep(0.1)
    return sid


def start_virtual_session(c: httpx.Client, patient_code: str, rate_hz: float = 200.0) -> int:
    """A new patient and a live session on the virtual patient at ``rate_hz``; its id."""
    pid = c.post(f"{API}/patients", json={"code": patient_code}).json()["id"]
    # the answer comes once the session's own process runs (spawned: it imports numpy, scipy
    # and filterpy afresh), 7 s on a slow day's CI machine: more than httpx's default 5 s
    r = c.post(
        f"{API}/live/sessions",
        json={"patient_id": pid, "source": {"kind": "virtual", "rate_hz": rate_hz}},
        timeout=60.0,
    )
    assert r.status_code == 201, r.text
    sid: int = r.json()["session_id"]
    return sid
