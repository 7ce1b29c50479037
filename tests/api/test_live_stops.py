"""Stops when the database cannot answer: an e-stop through the real API stops the emulated
stimulator while another writer holds the SQLite database (PostgreSQL stopped under a running
server: tests/hardening/test_database_outage.py); the credentials stops fall back on end with
the credential."""

import sqlite3
import time
from collections.abc import Iterator
from datetime import timedelta
from typing import Any

import pytest
from sqlalchemy import update
from sqlalchemy.engine import make_url

from tests.api.conftest import PASSWORD, Actor, TestClient, make_settings
from tests.api.test_live_api import FAST_FES, _patient, _wait
from tremorlab.api.app import create_app
from tremorlab.api.stopauth import StopCredentials
from tremorlab.store import Role, Store, credentials, users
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


def _change_token(store: Store, token: str, **values: Any) -> None:
    """Change an API token's row behind the server's back."""
    with store.session() as db:
        db.execute(
            update(ApiToken)
            .where(ApiToken.token_hash == credentials.secret_hash(token))
            .values(**values)
        )
        db.commit()


def _live(client: TestClient, sid: int, actor: Actor) -> dict[str, Any]:
    status: dict[str, Any] = client.get(f"{API}/live/sessions/{sid}", headers=actor.headers).json()
    return status


def test_remembered_credentials_keep_no_secret_and_end_with_the_credential() -> None:
    remembered = StopCredentials()
    soon = utcnow() + timedelta(hours=1)

    def remember(secret: str, user_id: int, expires: Any = soon, **kw: Any) -> Any:
        kw.setdefault("checked_from_s", time.monotonic())
        return remembered.remember(
            secret, user_id=user_id, username=f"u{user_id}", via="token", expires_at=expires, **kw
        )

    a = remember("secret-a", 1, expires=None)
    remember("secret-b", 1)
    remember("secret-c", 2)
    assert remembered.get("secret-a") == a and a.user_id == 1 and a.expires_at is None
    assert remembered.get("nobody") is None and len(remembered) == 3
    assert "secret-a" not in repr(remembered._by_hash)  # by SHA-256 only
    remembered.forget_user(1)
    assert remembered.get("secret-a") is None and remembered.get("secret-b") is None
    assert remembered.get("secret-c") is not None
    remembered.forget_hash(credentials.secret_hash("secret-c"))
    assert len(remembered) == 0
    remember("old", 3, expires=utcnow())
    assert remembered.get("old") is None and len(remembered) == 0  # past its own expiry
    # a check that began before a forget cannot bring the credential back; a later one can
    began = time.monotonic()
    remembered.forget("secret-d")
    assert remember("secret-d", 4, checked_from_s=began) is None
    assert remember("secret-d", 4) is not None
    began = time.monotonic()
    remembered.forget_user(4)
    assert remember("secret-e", 4, checked_from_s=began) is None and len(remembered) == 0
    # a mirror's copy refuses what the server has not checked within max_age_s
    remember("secret-f", 5)
    assert remembered.get("secret-f", max_age_s=60) is not None
    assert remembered.get("secret-f", max_age_s=0) is None


def test_the_mirror_gets_every_change_in_order_and_never_a_forgotten_credential() -> None:
    server, mirror = StopCredentials(), StopCredentials()
    sent: list[tuple[Any, ...]] = []

    def remember(secret: str, user_id: int) -> None:
        server.remember(
            secret,
            user_id=user_id,
            username="u",
            via="token",
            expires_at=None,
            checked_from_s=time.monotonic(),
        )

    remember("before", 1)  # remembered before the mirror starts: sent at its start
    server.start_mirror(sent.append)
    remember("after", 2)
    remember("after", 2)  # checked again, unchanged: not sent again within a minute
    server.forget("after")
    server.forget_user(1)
    assert [m[0] for m in sent] == ["remember", "remember", "forget_hash", "forget_user"]
    for message in sent:
        mirror.apply(message)
    assert len(mirror) == 0 and len(server) == 0
    remember("again", 3)
    mirror.apply(sent[-1])
    assert mirror.get("again") == server.get("again")
    server.stop_mirror()
    server.forget("again")
    assert sent[-1][0] == "remember"  # nothing more after the mirror stopped


@pytest.fixture
def patient_client(store: Store) -> Iterator[TestClient]:
    """A server whose stops wait up to 5 s for the database: what the database says decides
    (with the default 20 ms, a loaded machine's check came too late, and a remembered
    credential that had expired was taken: the test read 404 for 401)."""
    with TestClient(create_app(make_settings(store, stop_auth_wait_s=5.0), store=store)) as c:
        yield c


def test_a_stop_needs_a_credential_that_is_still_valid(
    patient_client: TestClient, store: Store, admin: Actor, viewer: Actor
) -> None:
    client = patient_client
    sid = 999_999  # no such session: an authorised stop answers 404, a refused one 401
    estop = f"{API}/live/sessions/{sid}/estop"
    assert client.post(estop).status_code == 401
    assert client.post(estop, headers=viewer.headers).status_code == 404
    assert client.post(f"{API}/live/sessions/{sid}/fes/disable", headers=viewer.headers).json() == {
        "detail": f"there is no running live session {sid}"
    }
    remembered: StopCredentials = client.app.state.stop_credentials
    # revoked through this server: forgotten at once (before any stop checks it again)
    with store.session() as db:
        row, token = credentials.create_api_token(db, actor=None, user=viewer.user)
    other = {"Authorization": f"Bearer {token}"}
    assert client.post(estop, headers=other).status_code == 404
    assert remembered.get(token) is not None
    assert client.delete(f"{API}/tokens/{row.id}", headers=viewer.headers).status_code == 200
    assert remembered.get(token) is None
    r = client.post(estop, headers=other)
    assert r.status_code == 401 and r.json()["detail"] == "the API token has been revoked"
    # expired in the database behind the server's back: the database answers, so it is
    # refused, and forgotten
    _change_token(store, viewer.token, expires_at=utcnow() - timedelta(seconds=1))
    r = client.post(estop, headers=viewer.headers)
    assert r.status_code == 401 and r.json()["detail"] == "the API token has expired"
    assert remembered.get(viewer.token) is None
    # a deactivated user: forgotten at the change
    with store.session() as db:
        user = users.create_user(
            db, actor=None, username="nurse", password=PASSWORD, role=Role.viewer
        )
        _, nurse_token = credentials.create_api_token(db, actor=None, user=user)
    nurse = {"Authorization": f"Bearer {nurse_token}"}
    assert client.post(estop, headers=nurse).status_code == 404
    r = client.patch(f"{API}/users/{user.id}", json={"is_active": False}, headers=admin.headers)
    assert r.status_code == 200 and remembered.get(nurse_token) is None
    assert client.post(estop, headers=nurse).status_code == 401
    # a browser session: its CSRF token needed; forgotten at logout
    r = client.post(f"{API}/auth/login", json={"username": "admin", "password": PASSWORD})
    assert r.status_code == 200
    assert client.post(estop).status_code == 403  # the cookie, no X-CSRF-Token
    csrf = {"X-CSRF-Token": r.json()["csrf_token"]}
    assert client.post(estop, headers=csrf).status_code == 404
    cookie = client.cookies["tremorlab_session"]
    assert remembered.get(cookie) is not None
    assert client.post(f"{API}/auth/logout", headers=csrf).status_code == 204
    assert remembered.get(cookie) is None and remembered.get(admin.token) is not None
    client.cookies.set("tremorlab_session", cookie)  # the old cookie, sent again
    r = client.post(estop, headers=csrf)
    assert r.status_code == 401 and r.json()["detail"] == "the session has ended: sign in again"


def test_estop_while_another_writer_holds_the_sqlite_database(
    client: TestClient, store: Store, clinician: Actor, viewer: Actor
) -> None:
    sid = _stimulating(client, clinician)
    assert _live(client, sid, viewer)["emulator"]["active"]
    # the viewer's token was last used over a minute ago: checking it must write (last use)
    _change_token(store, viewer.token, last_used_at=utcnow() - timedelta(minutes=5))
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
        assert st["fes"]["state"] == "estopped"
        # the stop reason is the first one: the e-stop's, unless a guard stopped the output
        # just before it (on a starved machine the stale-data guard once did, at 156 ms)
        reason = st["fes"]["stop_reason"]
        assert reason.startswith("e-stop") or reason.startswith("stale sensor data"), reason
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    r = client.post(f"{API}/live/sessions/{sid}/stop", headers=clinician.headers)
    assert r.status_code == 200, r.text
