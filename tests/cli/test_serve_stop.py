"""``tremorlab serve`` ended by SIGTERM (a service manager's stop, ``docker stop``): it ends as
SIGTERM ends a process, with its report workers ended and their semaphores released."""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest
from sqlalchemy import Connection, create_engine, text

from tests.api.test_live_api import FAST_FES
from tests.server import (
    API,
    Server,
    child_pids,
    free_port,
    make_user_token,
    start_stimulating_session,
    start_virtual_session,
)
from tests.store.dbfixtures import (  # noqa: F401  (a fixture)
    POSTGRES_ENV,
    _with_search_path,
    lock_holder,
    postgres_schema_url,
    postgres_url,
)
from tremorlab.api.compute import MAX_CONCURRENT


def _cmdline(pid: int) -> str:
    try:
        return (Path("/proc") / str(pid) / "cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""  # it ended


def _exists(pid: int) -> bool:
    return (Path("/proc") / str(pid)).exists()


def _refused_start(data_dir: Path, database_url: str | None = None) -> str:
    """``tremorlab serve`` on ``data_dir`` (and ``database_url``; default SQLite there), which
    must be refused: its one line on stderr."""
    env = {k: v for k, v in os.environ.items() if k != "TREMORLAB_DATABASE_URL"}
    env["TREMORLAB_DATA_DIR"] = str(data_dir)
    if database_url is not None:
        env["TREMORLAB_DATABASE_URL"] = database_url
    out = subprocess.run(
        [sys.executable, "-m", "tremorlab", "serve", "--port", str(free_port())],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert out.returncode == 2, out.stderr
    (line,) = out.stderr.strip().splitlines()
    return line


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads Linux's /proc")
def test_a_sigtermed_server_ends_its_report_workers_and_leaks_no_semaphore(
    tmp_path: Path,
) -> None:
    server = Server(tmp_path / "data").start()
    assert server.proc is not None
    try:
        # the report workers are spawned at start-up, beside the stop listener and
        # multiprocessing's resource tracker
        deadline = time.monotonic() + 30
        while True:
            spawned = [p for p in child_pids(server.proc.pid) if "spawn_main" in _cmdline(p)]
            tracker = [p for p in child_pids(server.proc.pid) if "resource_tracker" in _cmdline(p)]
            if len(spawned) >= MAX_CONCURRENT + 1 and tracker:
                break
            assert time.monotonic() < deadline, child_pids(server.proc.pid)
            time.sleep(0.1)
        server.proc.send_signal(signal.SIGTERM)
        assert server.proc.wait(timeout=20) == -signal.SIGTERM  # ended by the signal, as before
        # the server ended its workers itself (an orphaned worker would notice only within a
        # second) ...
        assert [p for p in spawned if _exists(p)] == []
        # ... and released its queues' semaphores: the tracker, which ends when the server
        # does, has nothing to warn of
        deadline = time.monotonic() + 10
        while _exists(tracker[0]) and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        server.stop()
    log = server.log.read_text()
    assert "Application shutdown complete" in log, log
    assert "leaked semaphore" not in log, log


def test_a_second_server_on_the_same_data_directory_is_refused_before_it_touches_it(
    tmp_path: Path,
) -> None:
    # before, it marked the running server's live sessions interrupted and stored their
    # partial recordings, then failed on its taken port; the first server's stop then failed
    data = tmp_path / "data"
    headers = {"Authorization": f"Bearer {make_user_token(data)}"}
    with Server(data) as first, httpx.Client(base_url=first.base, headers=headers) as c:
        sid = start_virtual_session(c, "TWO-1", rate_hz=100)
        assert first.proc is not None
        assert _refused_start(data) == (
            f"tremorlab: another TremorLab server (pid {first.proc.pid}) is running on the data "
            f"directory {data}: stop it first, or give this one a TREMORLAB_DATA_DIR of its own"
        )
        assert c.get(f"{API}/sessions/{sid}").json()["status"] == "live"
        out = c.post(f"{API}/live/sessions/{sid}/stop", timeout=60)
        assert out.status_code == 200 and out.json()["state"] == "completed", out.text


def test_a_second_server_on_the_same_postgresql_database_is_refused_before_it_migrates(
    tmp_path: Path,
    postgres_schema_url: str,  # noqa: F811  (the fixture)
) -> None:
    # the data directories differ, so their locks do not meet: before, the second server marked
    # the first's live sessions interrupted, as on one data directory (docs/deployment.md said
    # only "do not"); now an advisory lock on the database's schema refuses it
    env = {"TREMORLAB_DATABASE_URL": postgres_schema_url}
    with Server(tmp_path / "one", env=env) as first:
        line = _refused_start(tmp_path / "two", postgres_schema_url)
        assert line.startswith(
            "tremorlab: another TremorLab server is running on the database postgresql+psycopg://"
        ), line
        assert "(schema tl_test_" in line and "its connection from 127.0.0.1, opened 20" in line
        assert line.endswith("stop it first, or give this one a database of its own")
        assert httpx.get(f"{first.base}/health").status_code == 200
    with Server(tmp_path / "two", env=env) as again:  # released when the first one ended
        assert httpx.get(f"{again.base}/health").status_code == 200


def test_a_second_server_on_the_same_sqlite_file_is_refused(tmp_path: Path) -> None:
    # a database file named by TREMORLAB_DATABASE_URL outside both data directories: their
    # locks do not meet, and before, the second server started on it (and marked the first's
    # live sessions interrupted)
    db = tmp_path / "shared" / "clinic.db"
    url = f"sqlite:///{db}"
    env = {"TREMORLAB_DATABASE_URL": url}
    with Server(tmp_path / "one", env=env) as first:
        assert first.proc is not None
        assert _refused_start(tmp_path / "two", url) == (
            f"tremorlab: another TremorLab server (pid {first.proc.pid}) is running on the "
            f"database {db}: stop it first, or give this one a database of its own"
        )
        assert httpx.get(f"{first.base}/health").status_code == 200
    with Server(tmp_path / "two", env=env) as again:  # released when the first one ended
        assert httpx.get(f"{again.base}/health").status_code == 200


def test_a_search_path_naming_no_schema_is_said_so(tmp_path: Path) -> None:
    # before the check, no lock was taken (its key NULL) and the refusal said "another server"
    url = postgres_url()
    if url is None:
        pytest.skip(f"{POSTGRES_ENV} is not set: PostgreSQL tests skipped")
    line = _refused_start(tmp_path / "data", _with_search_path(url, "tl_no_such_schema"))
    assert line.endswith("has no schema to use: the search_path names none that exists"), line


def _wait_for_holder(conn: Connection, other_than: int | None, timeout_s: float) -> int:
    deadline = time.monotonic() + timeout_s
    while True:
        pid = lock_holder(conn)
        if pid is not None and pid != other_than:
            return pid
        assert time.monotonic() < deadline, f"no new holder of the lock (was {other_than})"
        time.sleep(0.05)


def test_a_server_whose_database_lock_was_lost_takes_it_again(
    tmp_path: Path,
    postgres_schema_url: str,  # noqa: F811  (the fixture)
) -> None:
    # the lock goes with its connection (a PostgreSQL restart, idle_session_timeout); before,
    # nothing took it again, and a second server then started on the same database
    env = {"TREMORLAB_DATABASE_URL": postgres_schema_url, "TREMORLAB_DATABASE_LOCK_CHECK_S": "0.2"}
    admin = create_engine(postgres_schema_url, isolation_level="AUTOCOMMIT")
    try:
        with Server(tmp_path / "one", env=env) as first, admin.connect() as conn:
            held = _wait_for_holder(conn, None, 10)
            # (the second argument: wait up to 5 s for the backend to end)
            assert conn.execute(text("SELECT pg_terminate_backend(:p, 5000)"), {"p": held}).scalar()
            again = _wait_for_holder(conn, held, 10)  # taken again, on a new connection
            assert again != held
            line = _refused_start(tmp_path / "two", postgres_schema_url)
            assert line.startswith("tremorlab: another TremorLab server is running"), line
            assert httpx.get(f"{first.base}/health").status_code == 200
        log = first.log.read_text()
        assert "the database lock's connection was lost; taking the lock again" in log, log
        assert "the database lock was taken again" in log, log
    finally:
        admin.dispose()


def test_a_server_whose_database_another_took_ends_stimulation_and_stops(
    tmp_path: Path,
    postgres_schema_url: str,  # noqa: F811  (the fixture)
) -> None:
    # another server took the lock in the moment the first had lost it: it has marked the
    # first's live sessions interrupted; the first ends its stimulation, says why and exits
    env = {"TREMORLAB_DATABASE_URL": postgres_schema_url, "TREMORLAB_DATABASE_LOCK_CHECK_S": "0.5"}
    data = tmp_path / "one"
    data.mkdir()
    headers = {"Authorization": f"Bearer {make_user_token(data, env=env)}"}
    admin = create_engine(postgres_schema_url, isolation_level="AUTOCOMMIT")
    server = Server(data, env=env).start()
    assert server.proc is not None
    try:
        with httpx.Client(base_url=server.base, headers=headers, timeout=60) as c:
            sid = start_stimulating_session(c, "TAKEN-1", FAST_FES)
        with admin.connect() as conn, admin.connect() as other:
            held = _wait_for_holder(conn, None, 10)
            # "another server" waits for the lock before the first's is ended: a waiter is
            # granted it as it is released, ahead of the first server's next try
            waiting = threading.Thread(
                target=other.execute,
                args=(text("SELECT pg_advisory_lock(29804, hashtext(current_schema()))"),),
            )
            waiting.start()
            deadline = time.monotonic() + 10
            while not conn.execute(
                text("SELECT count(*) FROM pg_locks WHERE classid = 29804 AND NOT granted")
            ).scalar():
                assert time.monotonic() < deadline, "the second connection is not waiting"
                time.sleep(0.02)
            conn.execute(text("SELECT pg_terminate_backend(:p, 5000)"), {"p": held})
            waiting.join(timeout=10)
            assert lock_holder(conn) == other.execute(text("SELECT pg_backend_pid()")).scalar()
            assert server.proc.wait(timeout=60) == 2
            other.execute(text("SELECT pg_advisory_unlock(29804, hashtext(current_schema()))"))
        log = server.log.read_text()
        assert (
            "tremorlab: this server lost its database lock and another TremorLab server is "
            "running on the database postgresql+psycopg://"
        ) in log, log
        assert "Application shutdown complete" in log, log  # its sessions stopped and stored
    finally:
        server.stop()
        admin.dispose()
    with Server(data, env=env) as again, httpx.Client(base_url=again.base, headers=headers) as c:
        assert c.get(f"{API}/sessions/{sid}").json()["status"] == "completed"
        events = c.get(f"{API}/sessions/{sid}/stimulation-events", params={"limit": 500}).json()
        reasons = [e["reason"] for e in events["items"] if e["kind"] in ("stop", "estop")]
        # (on a loaded machine an earlier stop may be the safety layer's, for stale data)
        assert "another server took the database" in reasons, reasons


def test_a_client_that_keeps_a_request_open_does_not_hold_the_stop(tmp_path: Path) -> None:
    """An upload stalled halfway kept the server waiting for ever after SIGTERM ('Waiting for
    connections to close'): docker stop then killed it before its live sessions were stored."""
    import socket

    from tremorlab.cli.serve import GRACEFUL_SHUTDOWN_S

    token = make_user_token(tmp_path / "data")
    server = Server(tmp_path / "data").start()
    assert server.proc is not None
    try:
        host, port = server.base.removeprefix("http://").split(":")
        stalled = socket.create_connection((host, int(port)))
        stalled.sendall(
            b"POST /api/v1/recordings HTTP/1.1\r\nHost: x\r\nContent-Length: 100000\r\n"
            + f"Authorization: Bearer {token}\r\n".encode()
            + b"Content-Type: multipart/form-data; boundary=b\r\n\r\n--b\r\n"
            + b"x" * 100
        )
        time.sleep(0.5)
        t0 = time.monotonic()
        server.proc.send_signal(signal.SIGTERM)
        code = server.proc.wait(timeout=GRACEFUL_SHUTDOWN_S + 20)
        waited = time.monotonic() - t0
        stalled.close()
    finally:
        server.stop()
    assert code == -signal.SIGTERM
    assert waited < GRACEFUL_SHUTDOWN_S + 10  # not until the client lets go
    assert "Application shutdown complete" in server.log.read_text()


@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGQUIT])
def test_a_server_ended_by_sighup_or_sigquit_stops_its_stimulation_first(
    tmp_path: Path, sig: signal.Signals
) -> None:
    # a foreground server whose terminal or ssh session closed gets SIGHUP; Ctrl-\ sends
    # SIGQUIT. uvicorn answers SIGINT and SIGTERM only: before, either ended the server at once,
    # its sessions run as threads stimulating until the device's watchdog, nothing stored
    env = {"TREMORLAB_LIVE_ISOLATION": "thread"}
    data = tmp_path / "data"
    data.mkdir()
    headers = {"Authorization": f"Bearer {make_user_token(data, env=env)}"}
    server = Server(data, env=env).start()
    assert server.proc is not None
    try:
        with httpx.Client(base_url=server.base, headers=headers, timeout=60) as c:
            sid = start_stimulating_session(c, f"HUP-{sig.name}", FAST_FES)
        server.proc.send_signal(sig)
        assert server.proc.wait(timeout=60) == -sig  # ended by the signal, after its shutdown
    finally:
        server.stop()
    log = server.log.read_text()
    assert "Application shutdown complete" in log, log
    with Server(data, env=env) as again, httpx.Client(base_url=again.base, headers=headers) as c:
        assert c.get(f"{API}/sessions/{sid}").json()["status"] == "completed"
        events = c.get(f"{API}/sessions/{sid}/stimulation-events", params={"limit": 500}).json()
        reasons = [e["reason"] for e in events["items"] if e["kind"] in ("stop", "estop")]
        assert "the server is shutting down" in reasons, reasons
