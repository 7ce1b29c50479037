"""The stop listener of a real ``tremorlab serve``: its own port and process, reaching the
session's process through its stop socket; the same rules of who may stop as the main port,
with the credentials the server mirrors to it; CORS for the server's own pages only."""

import asyncio
import logging
import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.api.test_live_api import FAST_FES, _realtime_threads
from tests.server import Server, child_pids, free_port, make_user_token
from tremorlab.api.stopauth import StopCredential, StopCredentials
from tremorlab.api.stoplistener import MIRROR_MAX_AGE_S, StopListener, _StopApp
from tremorlab.scheduling import probe_realtime
from tremorlab.store.credentials import secret_hash

API = "/api/v1"


def _until(cond: Any, timeout_s: float, what: str, get: Any = None) -> Any:
    """Poll until ``cond()`` is truthy (or, with ``get``, until ``cond(get())``); the value."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = cond() if get is None else get()
        if value if get is None else cond(value):
            return value
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


class Rig:
    def __init__(self, server: Server, main: httpx.Client, token: str, port: int) -> None:
        self.server, self.main, self.token = server, main, token
        self.listener = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10)
        self.port = port

    def status(self, sid: int) -> dict[str, Any]:
        st: dict[str, Any] = self.main.get(f"{API}/live/sessions/{sid}").json()
        return st

    def stimulating(self) -> int:
        pid = self.main.post(f"{API}/patients", json={"code": f"SL-{time.monotonic_ns()}"})
        r = self.main.post(
            f"{API}/live/sessions",
            json={
                "patient_id": pid.json()["id"],
                "source": {"kind": "virtual", "rate_hz": 100},
                "fes": FAST_FES,
            },
        )
        assert r.status_code == 201, r.text
        sid: int = r.json()["session_id"]
        _until(lambda: self.status(sid)["tracking"], 30, "tracking")
        assert self.main.post(f"{API}/live/sessions/{sid}/fes/enable").status_code == 200
        _until(lambda: self.status(sid)["emulator"]["active"], 30, "stimulation")
        return sid


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    data = tmp_path_factory.mktemp("stop-listener") / "data"
    token = make_user_token(data)
    env = {"TREMORLAB_STOP_LISTENER_PORT": str(free_port())}
    with (
        Server(data, env=env) as server,
        httpx.Client(
            base_url=server.base, headers={"Authorization": f"Bearer {token}"}, timeout=60
        ) as main,
    ):
        port = _until(
            lambda: main.get(f"{API}/live/stop-listener").json()["port"], 30, "the listener"
        )
        assert port == int(env["TREMORLAB_STOP_LISTENER_PORT"])
        yield Rig(server, main, token, port)


def test_an_estop_through_the_listener_stops_the_stimulator(rig: Rig) -> None:
    sid = rig.stimulating()
    if probe_realtime(11).startswith("SCHED_FIFO"):  # the default priorities are permitted
        # the reader at 10; the e-stop thread, the stop socket's (the listener's way in), the
        # safety monitor and the stimulator driver's ack reader at 11
        assert _realtime_threads(rig.status(sid)["process"]["pid"]) == [10, 11, 11, 11, 11]
    bearer = {"Authorization": f"Bearer {rig.token}"}
    t0 = time.monotonic()
    r = rig.listener.post(f"{API}/live/sessions/{sid}/estop", headers=bearer)
    t1 = time.monotonic()
    assert r.status_code == 200, r.text
    assert r.json()["fes"]["state"] == "estopped" and r.json()["session_id"] == sid
    st = _until(lambda s: not s["emulator"]["active"], 5, "the stop", lambda: rig.status(sid))
    # the emulator's stop came inside the request (one clock: the machine's monotonic one)
    assert [t for t in st["emulator"]["stops_s"] if t0 <= t <= t1], (t0, t1, st["emulator"])
    assert st["fes"]["stop_reason"] == "e-stop pressed" and st["fes"]["stop_requested"] is False
    # released on the main port, enabled again, then FES disable through the listener
    assert rig.main.post(f"{API}/live/sessions/{sid}/estop/reset").status_code == 200
    assert rig.main.post(f"{API}/live/sessions/{sid}/fes/enable").status_code == 200
    _until(lambda: rig.status(sid)["emulator"]["active"], 30, "stimulation again")
    r = rig.listener.post(f"{API}/live/sessions/{sid}/fes/disable", headers=bearer)
    assert r.status_code == 200 and r.json()["fes"]["enabled"] is False
    # the clinician's own stop, not a fault (the dashboard says "Stimulation off", not red)
    assert r.json()["fes"]["stop_reason"] == "FES disabled by the clinician"
    assert r.json()["fes"]["stop_requested"] is True
    _until(lambda: not rig.status(sid)["emulator"]["active"], 5, "the stop")
    assert rig.main.post(f"{API}/live/sessions/{sid}/stop").status_code == 200
    # an ended session is not there any more
    r = rig.listener.post(f"{API}/live/sessions/{sid}/estop", headers=bearer)
    assert r.status_code == 404
    assert r.json() == {"detail": f"there is no running live session {sid}"}


def test_connections_that_never_finish_a_request_leave_the_listener_serving(rig: Rig) -> None:
    # before: 31 connections that sent part of a request and nothing more filled the
    # listener's 32 (uvicorn counts connections), no timeout closed them, and every e-stop
    # through it answered 503 while they stayed open (a port scanner, a monitoring probe)
    from tremorlab.api.stoplistener import HEAD_TIMEOUT_S

    sid = rig.stimulating()
    idle = []
    for _ in range(40):
        sock = socket.create_connection(("127.0.0.1", rig.port), timeout=10)
        sock.sendall(b"POST /api/v1/live/sess")  # and nothing more
        idle.append(sock)
    try:
        time.sleep(0.2)
        bearer = {"Authorization": f"Bearer {rig.token}"}
        r = rig.listener.post(f"{API}/live/sessions/{sid}/estop", headers=bearer)
        assert r.status_code == 200, r.text
        assert r.json()["fes"]["state"] == "estopped"
        # and the listener closes each of them (its end: recv returns nothing)
        t0 = time.monotonic()
        for sock in idle:
            sock.settimeout(max(0.1, 3 * HEAD_TIMEOUT_S - (time.monotonic() - t0)))
            assert sock.recv(1024) == b"", "an idle connection is still open"
    finally:
        for sock in idle:
            sock.close()
        rig.main.post(f"{API}/live/sessions/{sid}/stop")


def test_a_stop_key_alone_stops_through_the_listener_until_its_session_ends(rig: Rig) -> None:
    """The page that lost its sign-in sends its stop key to the listener too (before, the
    listener had only the signed-in credentials: 401, and the stop took the main port)."""
    sid = rig.stimulating()
    other = rig.stimulating()
    key = rig.main.post(f"{API}/live/sessions/{sid}/stop-key").json()["stop_key"]
    with_key = {"X-TremorLab-Stop-Key": key}
    # the preflight lets the server's pages send the header
    pre = rig.listener.options(
        f"{API}/live/sessions/{sid}/estop",
        headers={
            "Origin": rig.server.base,
            "Access-Control-Request-Headers": "x-tremorlab-stop-key",
        },
    )
    assert (
        pre.status_code == 204
        and "X-TremorLab-Stop-Key" in pre.headers["access-control-allow-headers"]
    )
    # the key of one session does not stop another, nor is it taken for a sign-in
    r = rig.listener.post(f"{API}/live/sessions/{other}/estop", headers=with_key)
    assert r.status_code == 401 and "main port" in r.json()["detail"], r.text
    assert rig.status(other)["emulator"]["active"]
    r = _until(  # the mirror has it a moment after the server issued it
        lambda x: x.status_code != 401,
        5,
        "the mirror",
        lambda: rig.listener.post(f"{API}/live/sessions/{sid}/estop", headers=with_key),
    )
    assert r.status_code == 200, r.text
    assert r.json()["fes"]["state"] == "estopped"
    _until(lambda: not rig.status(sid)["emulator"]["active"], 5, "the stop")
    assert rig.main.post(f"{API}/live/sessions/{sid}/estop/reset").status_code == 200
    assert rig.main.post(f"{API}/live/sessions/{sid}/fes/enable").status_code == 200
    _until(lambda: rig.status(sid)["emulator"]["active"], 30, "stimulation again")
    r = rig.listener.post(f"{API}/live/sessions/{sid}/fes/disable", headers=with_key)
    assert r.status_code == 200 and r.json()["fes"]["enabled"] is False
    log = rig.server.log.read_text()
    assert "with a stop key via the stop listener" in log
    # the server's own INFO lines are kept, with their time, level and source (they were
    # dropped: nothing configured TremorLab's loggers)
    assert re.search(
        r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d+ INFO tremorlab\.api\.stoplistener: stop "
        r"listener on 127\.0\.0\.1:\d+$",
        log,
        re.MULTILINE,
    ), log
    # the session ends: the listener forgets its keys (the main port says 404: forget it)
    for s in (sid, other):
        assert rig.main.post(f"{API}/live/sessions/{s}/stop").status_code == 200
    _until(
        lambda: (
            rig.listener.post(f"{API}/live/sessions/{sid}/estop", headers=with_key).status_code
            == 401
        ),
        5,
        "the mirror to forget",
    )
    with httpx.Client(base_url=rig.server.base, timeout=30) as anonymous:
        r = anonymous.post(f"{API}/live/sessions/{sid}/estop", headers=with_key)
        assert r.status_code == 404


def test_stop_keys_reach_a_mirror_started_later_and_their_ends_reach_it_in_order() -> None:
    server, mirror = StopCredentials(), StopCredentials()
    server.remember_stop_key("h1", session_id=3, holder="clin")
    server.remember_stop_key("h2", session_id=4, holder="nurse")
    server.start_mirror(mirror.apply)  # what the server holds, then each change
    server.forget_stop_keys(["h2"])
    server.remember_stop_key(secret_hash("k3"), session_id=4, holder="clin")
    assert mirror._stop_keys == {"h1": (3, "clin"), secret_hash("k3"): (4, "clin")}
    assert mirror.stop_key_holder(4, "k3") == "clin"
    assert mirror.stop_key_holder(3, "k3") is None  # another session's key
    server.forget_stop_keys([])  # nothing to tell
    server.forget_stop_keys(["h1", secret_hash("k3")])
    assert mirror._stop_keys == {} and mirror.stop_key_holder(4, "k3") is None


def test_the_listener_serves_only_stops_and_only_known_credentials(rig: Rig) -> None:
    lst = rig.listener
    bearer = {"Authorization": f"Bearer {rig.token}"}
    assert lst.get(f"{API}/patients", headers=bearer).status_code == 404
    assert lst.post(f"{API}/live/sessions/1/stop", headers=bearer).status_code == 404
    assert lst.get(f"{API}/live/sessions/1/estop", headers=bearer).status_code == 405
    assert lst.post(f"{API}/live/sessions/1/estop").status_code == 401
    assert lst.post(f"{API}/live/sessions/999999/estop", headers=bearer).status_code == 404
    # a token the server has never checked: the listener cannot (it has no database)
    other = make_user_token(rig.server.data_dir, username="nurse", role="viewer")
    r = lst.post(f"{API}/live/sessions/999999/estop", headers={"Authorization": f"Bearer {other}"})
    assert r.status_code == 401 and "main port" in r.json()["detail"]
    # used once with the server, it is mirrored; revoked through the server, it is forgotten
    h = {"Authorization": f"Bearer {other}"}
    assert rig.main.get(f"{API}/live/sessions", headers=h).status_code == 200
    _until(
        lambda x: x.status_code == 404,
        5,
        "the mirror",
        lambda: lst.post(f"{API}/live/sessions/999999/estop", headers=h),
    )
    mine = rig.main.get(f"{API}/tokens", headers=h).json()["items"]
    assert rig.main.delete(f"{API}/tokens/{mine[0]['id']}", headers=h).status_code == 200
    _until(
        lambda: lst.post(f"{API}/live/sessions/999999/estop", headers=h).status_code == 401,
        5,
        "the mirror to forget",
    )


def test_a_browser_session_needs_its_csrf_token_and_the_servers_own_origin(rig: Rig) -> None:
    with httpx.Client(base_url=rig.server.base, timeout=30) as browser:
        r = browser.post(
            f"{API}/auth/login", json={"username": "clin", "password": "correct horse battery"}
        )
        assert r.status_code == 200, r.text
        csrf = r.json()["csrf_token"]
        assert browser.get(f"{API}/auth/me").status_code == 200  # the session is checked
        cookie = {"Cookie": f"tremorlab_session={browser.cookies['tremorlab_session']}"}
    url = f"{API}/live/sessions/999999/estop"
    page = {"Origin": rig.server.base}  # http://127.0.0.1:<main port>
    pre = rig.listener.options(
        url,
        headers={
            **page,
            "Access-Control-Request-Method": "POST",
            "Access-Control-Request-Headers": "x-csrf-token",
        },
    )
    assert pre.status_code == 204
    assert pre.headers["access-control-allow-origin"] == rig.server.base
    assert pre.headers["access-control-allow-credentials"] == "true"
    assert "X-CSRF-Token" in pre.headers["access-control-allow-headers"]
    foreign = {"Origin": "http://evil.example"}
    assert rig.listener.options(url, headers=foreign).status_code == 403
    # when the database does not answer within TREMORLAB_STOP_AUTH_WAIT_S (20 ms), the listener
    # accepts only credentials it has seen verified: a new sign-in gets 401 until its mirror
    # has it (a loaded machine, make test on 2026-12-23, failed the first request so)
    r = _until(
        lambda x: x.status_code != 401,
        5,
        "the mirror",
        lambda: rig.listener.post(url, headers={**page, **cookie}),
    )
    assert r.status_code == 403 and "CSRF" in r.json()["detail"]
    r = rig.listener.post(url, headers={**page, **cookie, "X-CSRF-Token": csrf})
    assert r.status_code == 404 and r.headers["access-control-allow-origin"] == rig.server.base
    r = rig.listener.post(url, headers={**foreign, **cookie, "X-CSRF-Token": csrf})
    assert "access-control-allow-origin" not in r.headers  # the browser keeps the answer


def test_the_listener_ends_with_the_server_and_a_taken_port_leaves_stops_on_the_main_port(
    tmp_path: Path,
) -> None:
    taken = free_port()
    with socket.socket() as blocker:
        blocker.bind(("127.0.0.1", taken))
        blocker.listen()
        data = tmp_path / "data"
        token = make_user_token(data)
        env = {"TREMORLAB_STOP_LISTENER_PORT": str(taken)}
        with (
            Server(data, env=env) as server,
            httpx.Client(
                base_url=server.base, headers={"Authorization": f"Bearer {token}"}, timeout=30
            ) as c,
        ):
            _until(lambda: "stop listener is off" in server.log.read_text(), 30, "the warning")
            assert c.get(f"{API}/live/stop-listener").json() == {"port": None}
    port = free_port()
    with (
        Server(data, env={"TREMORLAB_STOP_LISTENER_PORT": str(port)}) as server,
        httpx.Client(
            base_url=server.base, headers={"Authorization": f"Bearer {token}"}, timeout=30
        ) as c,
    ):
        _until(lambda: c.get(f"{API}/live/stop-listener").json()["port"], 30, "the listener")
        assert httpx.post(f"http://127.0.0.1:{port}/").status_code == 404
    with pytest.raises(httpx.ConnectError):  # gone with the server
        httpx.post(f"http://127.0.0.1:{port}/", timeout=5)


_LISTENER_CHILD = """
import sys
import tremorlab.cli  # the console script's main module, re-run as __mp_main__ by spawn
import tremorlab.api.stoplistener as listener
import uvicorn
from pathlib import Path
from tremorlab.api.stopauth import StopCredentials
app = listener._StopApp(StopCredentials(), Path("."), "s" * 40, None)
uvicorn.Config(app, lifespan="off", ws="none").load()  # what its server loads to serve
heavy = ["numpy", "scipy", "sqlalchemy", "fastapi", "pydantic", "argon2"]
print(sorted(m for m in sys.modules if m.startswith("tremorlab")))
print([m for m in heavy if m in sys.modules])
"""


def test_the_listeners_process_imports_neither_the_store_nor_the_numerics() -> None:
    # the listener's spawned process imports its module afresh: with the store, the live
    # runtime and the numerical packages behind it, that took 3.7 s here (stops went to the
    # main port for that long after every server start); now its project modules are these,
    # and no numerics, ORM or web framework beyond starlette and uvicorn
    out = subprocess.run(
        [sys.executable, "-c", _LISTENER_CHILD], capture_output=True, text=True, check=True
    ).stdout.splitlines()
    assert out[0] == str(
        sorted(
            f"tremorlab{suffix}"
            for suffix in (
                "",
                ".api",
                ".api.cookies",
                ".api.stopauth",
                ".api.stoplistener",
                ".cli",
                ".clock",
                ".digests",
                ".errors",
                ".live",
                ".live.stopsocket",
                ".scheduling",
            )
        )
    )
    assert out[1] == "[]"


def test_a_listener_stopped_before_it_listens_is_ended_at_once(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    # a server stopped seconds after its start: the listener's process is still importing;
    # it holds nothing yet, so it is killed rather than waited for (it had delayed every such
    # stop by its start-up, 3 s here), and no "the stop listener is off" warning follows
    listener = StopListener(
        host="127.0.0.1",
        port=free_port(),
        socket_dir=tmp_path,
        session_secret="secret-" + "x" * 32,
        priority=0,
        credentials=StopCredentials(),
    )
    with caplog.at_level(logging.INFO, logger="tremorlab"):
        listener.start()
        listener.stop()
    assert listener._proc.exitcode == -signal.SIGKILL
    assert not listener.running
    assert not [r for r in caplog.records if "stop listener" in r.getMessage()]


def _asgi(tmp_path: Path, remembered: StopCredentials, page_port: int = 8000) -> httpx.AsyncClient:
    """The listener's app in this process (no server): its rules, without a session."""
    app = _StopApp(remembered, tmp_path, "secret-" + "x" * 32, page_port)
    return httpx.AsyncClient(
        transport=httpx.ASGITransport(app=app), base_url="http://clinic.local:8001"
    )


def test_ctrl_c_reaching_the_servers_children_leaves_them_to_the_servers_stop(rig: Rig) -> None:
    # Ctrl-C in a terminal sends SIGINT to the whole process group; the server answers it by
    # stopping every session, stimulation first. Before, its children died of it first: the
    # session process without stopping its stimulator, the listener with a traceback
    assert rig.server.proc is not None
    sid = rig.stimulating()
    children = child_pids(rig.server.proc.pid)  # the listener, the session, report workers...
    assert len(children) >= 3, children
    for pid in children:
        os.kill(pid, signal.SIGINT)
    time.sleep(0.5)
    assert child_pids(rig.server.proc.pid) == children
    assert rig.status(sid)["emulator"]["active"]
    bearer = {"Authorization": f"Bearer {rig.token}"}
    r = rig.listener.post(f"{API}/live/sessions/{sid}/estop", headers=bearer)
    assert r.status_code == 200 and r.json()["fes"]["state"] == "estopped", r.text
    _until(lambda: not rig.status(sid)["emulator"]["active"], 5, "the stop")
    assert rig.main.post(f"{API}/live/sessions/{sid}/stop").status_code == 200
    assert "KeyboardInterrupt" not in rig.server.log.read_text()


def test_the_listeners_rules_status_codes_and_origins(tmp_path: Path) -> None:
    remembered = StopCredentials()
    remembered.remember(
        "tok", user_id=1, username="u", via="token", expires_at=None, checked_from_s=0.0
    )
    bearer = {"Authorization": "Bearer tok"}

    async def run() -> None:
        async with _asgi(tmp_path, remembered) as c:
            url = f"{API}/live/sessions/7/estop"
            assert (await c.post(url, headers=bearer)).status_code == 404  # no socket file
            # a socket file nobody listens on (a session process that died): 503, not 404
            dead = socket.socket(socket.AF_UNIX)
            dead.bind(str(tmp_path / "7.sock"))
            try:
                r = await c.post(url, headers=bearer)
                assert r.status_code == 503 and "main port" in r.json()["detail"]
            finally:
                dead.close()
            # not a plain decimal session id: not a stop path
            assert (await c.post(f"{API}/live/sessions/²/estop", headers=bearer)).status_code == 404
            # CORS: the server's own pages (its port, or a proxy's default port) only
            for origin, allowed in [
                ("http://clinic.local:8000", True),
                ("https://clinic.local", True),
                ("http://clinic.local:8080", False),  # another service of the same host
                ("http://elsewhere.example:8000", False),
            ]:
                pre = await c.options(url, headers={"Origin": origin})
                assert (pre.status_code == 204) is allowed, origin
                answer = await c.post(url, headers={**bearer, "Origin": origin})
                assert ("access-control-allow-origin" in answer.headers) is allowed, origin

    asyncio.run(run())


def test_the_listener_refuses_a_credential_the_server_has_not_checked_lately(
    tmp_path: Path,
) -> None:
    mirror = StopCredentials()
    old = StopCredential(
        user_id=1,
        username="u",
        via="token",
        expires_at=None,
        verified_at_s=time.monotonic() - MIRROR_MAX_AGE_S - 1,
    )
    mirror.apply(("remember", secret_hash("tok"), old))

    async def run() -> list[int]:
        async with _asgi(tmp_path, mirror) as c:
            url = f"{API}/live/sessions/7/estop"
            codes = [(await c.post(url, headers={"Authorization": "Bearer tok"})).status_code]
            mirror.apply(
                ("remember", secret_hash("tok"), replace(old, verified_at_s=time.monotonic()))
            )
            codes.append((await c.post(url, headers={"Authorization": "Bearer tok"})).status_code)
            return codes

    assert asyncio.run(run()) == [401, 404]  # refused; then checked lately: authorised
