"""Stops when the database cannot answer: an e-stop through the real API stops the emulated
stimulator while the SQLite file is locked by another writer, and while the PostgreSQL server
is unreachable (a TCP relay in front of the real server, cut); the credentials stops fall
back on are forgotten when they end."""

import contextlib
import socket
import sqlite3
import threading
import time
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import update
from sqlalchemy.engine import make_url

from tests.api.conftest import PASSWORD, Actor, TestClient, make_settings
from tests.api.test_live_api import FAST_FES, _patient, _wait
from tremorlab.api import create_app
from tremorlab.api.errors import DATABASE_UNAVAILABLE
from tremorlab.api.stopauth import StopCredentials
from tremorlab.config import Settings
from tremorlab.store import Role, Store, credentials, open_store, users
from tremorlab.store.models import ApiToken
from tremorlab.store.types import utcnow

API = "/api/v1"


def _stimulating(client: TestClient, actor: Actor) -> int:
    """A virtual-patient session whose emulated stimulator is on."""
    r = client.post(
        f"{API}/live/sessions",
        json={
            "patient_id": _patient(client, actor),
            "source": {"kind": "virtual", "rate_hz": 100},
            "fes": FAST_FES,
        },
        headers=actor.headers,
    )
    assert r.status_code == 201, r.text
    sid: int = r.json()["session_id"]
    _wait(client, sid, actor, lambda s: s["tracking"], 20)
    r = client.post(f"{API}/live/sessions/{sid}/fes/enable", headers=actor.headers)
    assert r.status_code == 200, r.text
    _wait(client, sid, actor, lambda s: s["emulator"]["active"], 20)
    return sid


def _live(client: TestClient, sid: int, actor: Actor) -> dict[str, Any]:
    status: dict[str, Any] = client.get(f"{API}/live/sessions/{sid}", headers=actor.headers).json()
    return status


def test_remembered_credentials_keep_no_secret_and_end_with_the_credential() -> None:
    remembered = StopCredentials()
    soon = utcnow() + timedelta(hours=1)
    a = remembered.remember("secret-a", user_id=1, username="a", via="token", expires_at=None)
    remembered.remember("secret-b", user_id=1, username="a", via="session", expires_at=soon)
    remembered.remember("secret-c", user_id=2, username="c", via="token", expires_at=soon)
    assert remembered.get("secret-a") == a and a.user_id == 1 and a.expires_at is None
    assert remembered.get("nobody") is None and len(remembered) == 3
    assert "secret-a" not in repr(remembered._by_hash)  # by SHA-256 only
    remembered.forget_user(1)
    assert remembered.get("secret-a") is None and remembered.get("secret-b") is None
    assert remembered.get("secret-c") is not None
    remembered.forget_hash(credentials.secret_hash("secret-c"))
    assert len(remembered) == 0
    remembered.remember("old", user_id=3, username="o", via="token", expires_at=utcnow())
    assert remembered.get("old") is None and len(remembered) == 0  # past its own expiry


def test_a_stop_needs_a_credential_that_is_still_valid(
    client: TestClient, store: Store, admin: Actor, viewer: Actor
) -> None:
    sid = 999_999  # no such session: an authorised stop answers 404, a refused one 401
    estop = f"{API}/live/sessions/{sid}/estop"
    assert client.post(estop).status_code == 401
    assert client.post(estop, headers=viewer.headers).status_code == 404
    assert client.post(f"{API}/live/sessions/{sid}/fes/disable", headers=viewer.headers).json() == {
        "detail": f"there is no running live session {sid}"
    }
    # revoked through this server: forgotten at once
    with store.session() as db:
        row, token = credentials.create_api_token(db, actor=None, user=viewer.user)
    other = {"Authorization": f"Bearer {token}"}
    assert client.post(estop, headers=other).status_code == 404
    assert client.delete(f"{API}/tokens/{row.id}", headers=viewer.headers).status_code == 200
    r = client.post(estop, headers=other)
    assert r.status_code == 401 and r.json()["detail"] == "the API token has been revoked"
    # expired in the database behind the server's back: the database answers, so it is refused
    with store.session() as db:
        db.execute(
            update(ApiToken)
            .where(ApiToken.token_hash == credentials.secret_hash(viewer.token))
            .values(expires_at=utcnow() - timedelta(seconds=1))
        )
        db.commit()
    r = client.post(estop, headers=viewer.headers)
    assert r.status_code == 401 and r.json()["detail"] == "the API token has expired"
    # a deactivated user, and a browser session without its CSRF token
    with store.session() as db:
        user = users.create_user(
            db, actor=None, username="nurse", password=PASSWORD, role=Role.viewer
        )
        _, nurse_token = credentials.create_api_token(db, actor=None, user=user)
    nurse = {"Authorization": f"Bearer {nurse_token}"}
    assert client.post(estop, headers=nurse).status_code == 404
    r = client.patch(f"{API}/users/{user.id}", json={"is_active": False}, headers=admin.headers)
    assert r.status_code == 200
    assert client.post(estop, headers=nurse).status_code == 401
    r = client.post(f"{API}/auth/login", json={"username": "admin", "password": PASSWORD})
    assert r.status_code == 200
    assert client.post(estop).status_code == 403  # the cookie, no X-CSRF-Token
    csrf = {"X-CSRF-Token": r.json()["csrf_token"]}
    assert client.post(estop, headers=csrf).status_code == 404
    assert client.post(f"{API}/auth/logout", headers=csrf).status_code == 204


def test_estop_while_another_writer_holds_the_sqlite_database(
    client: TestClient, store: Store, clinician: Actor, viewer: Actor
) -> None:
    sid = _stimulating(client, clinician)
    assert _live(client, sid, viewer)["emulator"]["active"]
    # the viewer's token was last used over a minute ago: checking it must write (last use)
    with store.session() as db:
        db.execute(
            update(ApiToken)
            .where(ApiToken.token_hash == credentials.secret_hash(viewer.token))
            .values(last_used_at=utcnow() - timedelta(minutes=5))
        )
        db.commit()
    path = make_url(str(store.engine.url)).database
    assert path is not None
    holder = sqlite3.connect(path, timeout=0, isolation_level=None)
    try:
        holder.execute("BEGIN IMMEDIATE")  # a writer that does not let go (10 s busy timeout)
        with pytest.raises(sqlite3.OperationalError, match="locked"):
            sqlite3.connect(path, timeout=0, isolation_level=None).execute("BEGIN IMMEDIATE")
        r = client.post(f"{API}/live/sessions/{sid}/estop", headers=viewer.headers)
        assert r.status_code == 200, r.text
        assert r.json()["fes"]["state"] == "estopped"
        # the clinician's token was used just now: reading the status only reads
        st = _wait(client, sid, clinician, lambda s: not s["emulator"]["active"], 5)
        assert st["fes"]["stop_reason"].startswith("e-stop")
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    r = client.post(f"{API}/live/sessions/{sid}/stop", headers=clinician.headers)
    assert r.status_code == 200, r.text


class _Relay:
    """A TCP relay on 127.0.0.1 to ``target``: ``cut()`` closes it and every connection
    through it (the server is unreachable: connections are refused), ``restore()`` listens
    again on the same port."""

    def __init__(self, target: tuple[str, int]) -> None:
        self.target = target
        self._conns: list[socket.socket] = []
        self._lock = threading.Lock()
        self._listener: socket.socket | None = None
        self.port = 0
        self.restore()

    def restore(self) -> None:
        listener = socket.socket()
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind(("127.0.0.1", self.port))
        listener.listen()
        self.port = listener.getsockname()[1]
        self._listener = listener
        threading.Thread(target=self._accept, args=(listener,), daemon=True).start()

    def cut(self) -> None:
        with self._lock:
            listener, self._listener = self._listener, None
            conns, self._conns = self._conns, []
        for s in [listener, *conns]:
            if s is not None:
                with contextlib.suppress(OSError):
                    s.shutdown(socket.SHUT_RDWR)
                s.close()

    def _accept(self, listener: socket.socket) -> None:
        while True:
            try:
                down, _ = listener.accept()
            except OSError:
                return
            up = socket.create_connection(self.target)
            with self._lock:
                self._conns += [down, up]
            for a, b in ((down, up), (up, down)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    @staticmethod
    def _pump(src: socket.socket, dst: socket.socket) -> None:
        try:
            while data := src.recv(65536):
                dst.sendall(data)
        except OSError:
            pass
        for s in (src, dst):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)


@pytest.fixture
def relayed_postgres(postgres_schema_url: str, tmp_path: Path) -> Iterator[tuple[Store, _Relay]]:
    url = make_url(postgres_schema_url)
    relay = _Relay((url.host or "127.0.0.1", url.port or 5432))
    relayed = url.set(host="127.0.0.1", port=relay.port).render_as_string(hide_password=False)
    try:
        with open_store(Settings(data_dir=tmp_path), url=relayed) as store:
            yield store, relay
    finally:
        relay.cut()


def test_estop_while_postgresql_is_unreachable(relayed_postgres: tuple[Store, _Relay]) -> None:
    store, relay = relayed_postgres
    with store.session() as db:
        actors = {}
        for role in (Role.clinician, Role.viewer):
            user = users.create_user(
                db, actor=None, username=f"pg-{role.value}", password=PASSWORD, role=role
            )
            _, token = credentials.create_api_token(db, actor=None, user=user)
            actors[role] = Actor(user, token)
        _, unseen = credentials.create_api_token(db, actor=None, user=actors[Role.viewer].user)
    clinician, viewer = actors[Role.clinician], actors[Role.viewer]
    with TestClient(create_app(make_settings(store), store=store)) as client:
        sid = _stimulating(client, clinician)
        assert _live(client, sid, viewer)["emulator"]["active"]  # the viewer's token is seen
        relay.cut()
        r = client.get(f"{API}/sessions/{sid}", headers=viewer.headers)
        assert r.status_code == 503 and r.json()["detail"] == DATABASE_UNAVAILABLE
        manager = client.app.state.live  # reading the status over the API needs the database
        # a credential the server has never seen cannot be checked, and is not taken
        r = client.post(
            f"{API}/live/sessions/{sid}/estop", headers={"Authorization": f"Bearer {unseen}"}
        )
        assert r.status_code == 503 and manager.status(sid)["emulator"]["active"]
        r = client.post(f"{API}/live/sessions/{sid}/estop", headers=viewer.headers)
        assert r.status_code == 200, r.text
        assert r.json()["fes"]["state"] == "estopped"
        deadline = time.monotonic() + 5
        while manager.status(sid)["emulator"]["active"]:
            assert time.monotonic() < deadline, manager.status(sid)
            time.sleep(0.05)
        assert manager.status(sid)["fes"]["stop_reason"].startswith("e-stop")
        relay.restore()  # the database is back: the session is stored as always
        r = client.post(f"{API}/live/sessions/{sid}/stop", headers=clinician.headers)
        assert r.status_code == 200, r.text
        stored = client.get(f"{API}/sessions/{sid}", headers=viewer.headers).json()
        assert stored["status"] == "completed"
