"""Access control on every route of the OpenAPI and on the live WebSocket.

The routes come from ``app.openapi()`` (and the app's WebSocket routes), so a new route is
checked without anyone editing this file; which checks apply to which route is decided in
tests/hardening/access.py, and docs/security.md shows the same table (a test here fails when the
doc misses a route). Each check sends a real request through the real app and store.
"""

import dataclasses
import re
import uuid
import warnings
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path
from typing import Any

import pytest
from fastapi import FastAPI
from sqlalchemy import update

from tests.api.conftest import PASSWORD, Actor, TestClient, make_settings
from tests.hardening.access import (
    BODY_IDS,
    CHECKS,
    DOC,
    MISSING,
    UPLOAD,
    WEBSOCKET,
    checks_for,
    doc_section,
    operations,
    security_table,
)
from tests.server import free_port
from tests.store.samples import sine_csv
from tremorlab.api.app import create_app
from tremorlab.api.errors import DATABASE_UNAVAILABLE
from tremorlab.store import Store, credentials, make_engine
from tremorlab.store.models import ApiToken, LoginSession
from tremorlab.store.types import utcnow

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from starlette.websockets import WebSocketDisconnect

# bodies valid enough to reach the handler (so that a missing id is what answers)
BODIES: dict[tuple[str, str], Any] = {
    ("PATCH", "/api/v1/users/{user_id}"): {"full_name": "X"},
    ("PATCH", "/api/v1/patients/{patient_id}"): {"notes": "x"},
    ("PATCH", "/api/v1/sessions/{session_id}"): {"notes": "x"},
    ("PATCH", "/api/v1/trials/{trial_id}"): {"notes": "x"},
    ("PATCH", "/api/v1/recordings/{recording_id}"): {"notes": "x"},
    ("POST", "/api/v1/reports/{report_id}/tmd-recommendations"): {},
    ("POST", "/api/v1/live/sessions/{session_id}/trials"): {},
    **BODY_IDS,
}


def _ops(app: FastAPI, check: str) -> list[tuple[str, str]]:
    ops = [op for op in operations(app) if check in checks_for(*op)]
    assert ops, f"no route has the check {check}"
    return ops


def _http(app: FastAPI, check: str) -> list[tuple[str, str]]:
    return [op for op in _ops(app, check) if op[0] != "WS"]


def _url(path: str, value: int = 1) -> str:
    return re.sub(r"\{[^}]+\}", str(value), path)


def _call(c: TestClient, op: tuple[str, str], *, value: int = 1, **kw: Any) -> Any:
    method, path = op
    kw.setdefault("json", BODIES.get(op, {}))
    return c.request(method, _url(path, value), **kw)


def _sign_in(c: TestClient, username: str = "admin") -> str:
    r = c.post("/api/v1/auth/login", json={"username": username, "password": PASSWORD})
    assert r.status_code == 200, r.text
    csrf: str = r.json()["csrf_token"]
    return csrf


def _stream_refused(c: TestClient, url: str, **kw: Any) -> bool:
    """Refused as a browser can tell: accepted, a sentence, then closed with 1008 (refused at
    the handshake, a browser sees only 1006 and tries again)."""
    try:
        with c.websocket_connect(url, **kw) as ws:
            msg = ws.receive_json()
            if msg.get("type") != "error" or not msg.get("message"):
                return False
            ws.receive_json()
    except WebSocketDisconnect as err:
        return err.code == 1008 and bool(err.reason)
    return False


@pytest.fixture
def cookie_client(app: FastAPI, actors: dict[str, Actor]) -> Iterator[TestClient]:
    with TestClient(app) as c:
        yield c


# --- the doc -------------------------------------------------------------------------------------
def test_the_doc_lists_every_route_with_its_checks(app: FastAPI) -> None:
    text = DOC.read_text(encoding="utf-8")
    table = doc_section(text)
    missing = [f"{m} {p}" for m, p in operations(app) if f"| `{m} {p}` |" not in table]
    assert not missing, f"docs/security.md misses {missing}: run python -m tests.hardening.access"
    assert table == security_table(app), (
        "docs/security.md is stale: python -m tests.hardening.access"
    )
    assert len(operations(app)) >= 55 and all(name in table for name in CHECKS)


# --- authentication ----------------------------------------------------------------------------
def test_open_routes_need_no_credentials(client: TestClient, actors: dict[str, Actor]) -> None:
    assert client.get("/health").json()["status"] == "ok"
    r = client.post("/api/v1/auth/login", json={"username": "admin", "password": "wrong one"})
    assert r.status_code == 401 and r.json() == {"detail": "wrong username or password"}
    assert client.post(
        "/api/v1/auth/login", json={"username": "admin", "password": PASSWORD}
    ).is_success


def test_no_credentials(app: FastAPI, client: TestClient) -> None:
    for op in _http(app, "no-auth"):
        r = _call(client, op)
        assert r.status_code == 401, (op, r.status_code, r.text)
        assert r.headers["www-authenticate"] == "Bearer"
        assert r.json()["detail"].startswith("this endpoint needs authentication"), op
    assert _stream_refused(client, "/api/v1/live/1/stream")


def _expire_token(store: Store, token: str) -> None:
    with store.session() as db:
        db.execute(
            update(ApiToken)
            .where(ApiToken.prefix == token[:12])
            .values(expires_at=utcnow() - timedelta(seconds=1))
        )
        db.commit()


def _expire_sessions(store: Store) -> None:
    with store.session() as db:
        db.execute(update(LoginSession).values(expires_at=utcnow() - timedelta(seconds=1)))
        db.commit()


def test_expired_credentials(
    app: FastAPI, store: Store, client: TestClient, cookie_client: TestClient, admin: Actor
) -> None:
    with store.session() as db:
        _, token = credentials.create_api_token(
            db, actor=None, user=admin.user, expires_at=utcnow() + timedelta(hours=1)
        )
    headers = {"Authorization": f"Bearer {token}"}
    assert client.get("/api/v1/auth/me", headers=headers).status_code == 200
    _expire_token(store, token)
    csrf = _sign_in(cookie_client)
    _expire_sessions(store)
    for op in _http(app, "expired"):
        r = _call(client, op, headers=headers)
        assert r.status_code == 401 and r.json()["detail"] == "the API token has expired", op
        r = _call(cookie_client, op, headers={"X-CSRF-Token": csrf})
        assert r.status_code == 401, (op, r.text)
        assert r.json()["detail"] == "the session has expired: sign in again", op
    assert _stream_refused(client, f"/api/v1/live/1/stream?token={token}")
    assert _stream_refused(cookie_client, "/api/v1/live/1/stream")


def test_revoked_credentials(app: FastAPI, store: Store, client: TestClient, admin: Actor) -> None:
    with store.session() as db:
        row, token = credentials.create_api_token(db, actor=None, user=admin.user)
    assert client.delete(f"/api/v1/tokens/{row.id}", headers=admin.headers).status_code == 200
    headers = {"Authorization": f"Bearer {token}"}
    for op in _http(app, "revoked"):
        r = _call(client, op, headers=headers)
        assert r.status_code == 401 and r.json()["detail"] == "the API token has been revoked", op
    assert _stream_refused(client, f"/api/v1/live/1/stream?token={token}")


def test_a_signed_out_session_is_refused_everywhere(
    app: FastAPI, app_client_pair: tuple[TestClient, str, str]
) -> None:
    c, old_cookie, csrf = app_client_pair
    c.cookies.set("tremorlab_session", old_cookie)
    for op in _http(app, "revoked"):
        r = _call(c, op, headers={"X-CSRF-Token": csrf})
        assert r.status_code == 401 and r.json()["detail"] == "the session has ended: sign in again"
    assert _stream_refused(c, "/api/v1/live/1/stream")


@pytest.fixture
def app_client_pair(
    cookie_client: TestClient,
) -> tuple[TestClient, str, str]:
    csrf = _sign_in(cookie_client)
    old = cookie_client.cookies.get("tremorlab_session") or ""
    assert cookie_client.post("/api/v1/auth/logout", headers={"X-CSRF-Token": csrf}).is_success
    return cookie_client, old, csrf


def test_cookie_changes_without_csrf(app: FastAPI, cookie_client: TestClient) -> None:
    csrf = _sign_in(cookie_client)
    ops = _http(app, "csrf")
    for op in ops:
        r = _call(cookie_client, op, value=MISSING)
        assert r.status_code == 403, (op, r.status_code)
        assert "needs the session's CSRF token in the X-CSRF-Token header" in r.json()["detail"]
        r = _call(cookie_client, op, value=MISSING, headers={"X-CSRF-Token": "f" * 64})
        assert r.status_code == 403, op
    logout = ("POST", "/api/v1/auth/logout")
    for op in [*(o for o in ops if o != logout), logout]:  # with the token: past the check
        r = _call(cookie_client, op, value=MISSING, headers={"X-CSRF-Token": csrf})
        assert r.status_code != 403 or "CSRF" not in r.text, op


# --- roles -------------------------------------------------------------------------------------
def test_viewers_cannot_change_anything(app: FastAPI, client: TestClient, viewer: Actor) -> None:
    for op in _http(app, "viewer-403"):
        r = _call(client, op, headers=viewer.headers)
        assert r.status_code == 403, (op, r.status_code, r.text)
        assert r.json()["detail"] in (
            "'viewer' is a viewer: viewers can read but not change anything",
            "'viewer' is a viewer: only admins can do this",
        ), op


def test_what_viewers_may_do(
    app: FastAPI, client: TestClient, viewer: Actor, clinician: Actor
) -> None:
    codes = {}
    for op in _http(app, "viewer-ok"):
        codes[op[1]] = _call(client, op, value=MISSING, headers=viewer.headers).status_code
    assert codes["/api/v1/live/sessions/{session_id}/estop"] == 404  # allowed, but no session
    assert codes["/api/v1/live/sessions/{session_id}/fes/disable"] == 404
    assert codes["/api/v1/tokens/{token_id}"] == 404
    assert codes["/api/v1/users/me/password"] == 422  # allowed, the body was empty
    assert codes["/api/v1/auth/logout"] == 204
    mine = client.get("/api/v1/tokens", headers=viewer.headers).json()["items"][0]["id"]
    theirs = client.get("/api/v1/tokens", headers=clinician.headers).json()["items"][0]["id"]
    r = client.delete(f"/api/v1/tokens/{theirs}", headers=viewer.headers)
    # as for a token that does not exist (it was 403 "only admins...": another user's token ids
    # could be told from ids that do not exist)
    assert r.status_code == 404 and r.json()["detail"] == f"there is no API token {theirs}"
    assert (
        client.get("/api/v1/tokens", headers=clinician.headers).json()["items"][0]["revoked_at"]
        is None
    )
    assert client.delete(f"/api/v1/tokens/{mine}", headers=viewer.headers).status_code == 200


def test_clinicians_cannot_do_admin_actions(
    app: FastAPI, client: TestClient, clinician: Actor
) -> None:
    for op in _http(app, "clinician-403"):
        r = _call(client, op, headers=clinician.headers)
        assert r.status_code == 403, (op, r.text)
        assert r.json()["detail"] == "'clinician' is a clinician: only admins can do this"
    r = client.post("/api/v1/tokens", json={"user_id": 1}, headers=clinician.headers)
    assert r.status_code == 403  # a token for another user


# --- records that do not exist ------------------------------------------------------------------
def test_ids_that_do_not_exist(app: FastAPI, client: TestClient, admin: Actor) -> None:
    for op in _http(app, "404"):
        if op == UPLOAD:
            continue
        r = _call(client, op, value=MISSING, headers=admin.headers)
        assert r.status_code == 404, (op, r.status_code, r.text)
        detail = r.json()["detail"]
        assert str(MISSING) in detail and "\n" not in detail, (op, detail)
    r = client.post(
        "/api/v1/recordings",
        files={"file": ("a.csv", sine_csv(duration_s=2.0))},
        data={"session_id": str(MISSING)},
        headers=admin.headers,
    )
    assert r.status_code == 404 and r.json()["detail"] == f"there is no session {MISSING}"


def test_the_stream(client: TestClient, cookie_client: TestClient, viewer: Actor) -> None:
    """The WebSocket: an unknown session, a cookie from another site, a viewer's cookie."""
    with client.websocket_connect(f"/api/v1/live/{MISSING}/stream?token={viewer.token}") as ws:
        msg = ws.receive_json()
        assert msg == {"type": "error", "message": f"there is no running live session {MISSING}"}
        with pytest.raises(WebSocketDisconnect) as err:
            ws.receive_json()
        assert err.value.code == 1008
    _sign_in(cookie_client, "viewer")
    assert _stream_refused(
        cookie_client, "/api/v1/live/1/stream", headers={"origin": "https://evil.example"}
    )
    with cookie_client.websocket_connect(
        f"/api/v1/live/{MISSING}/stream", headers={"origin": "http://testserver"}
    ) as ws:
        assert ws.receive_json()["type"] == "error"  # authenticated: told there is no session
    assert _stream_refused(client, "/api/v1/live/1/stream?token=tlk_not-a-token")


# --- uploads -------------------------------------------------------------------------------------
def _leftovers(store: Store) -> list[str]:
    rec = store.recordings_dir
    return sorted(str(p.relative_to(rec)) for p in rec.rglob("*") if p.is_file())


def test_oversize_uploads(store: Store, clinician: Actor) -> None:
    limit = 64 * 1024
    small = dataclasses.replace(store, max_recording_bytes=limit)
    big = sine_csv(duration_s=120.0)
    assert len(big) > 2 * limit
    with TestClient(create_app(make_settings(store), store=small)) as c:
        h = clinician.headers
        r = c.post("/api/v1/recordings", files={"file": ("big.csv", big)}, headers=h)
        assert r.status_code == 413, r.text
        assert re.fullmatch(
            # cut off as it passed the limit, said in units a person reads (before: "the upload
            # is 0.1 MiB", what had arrived, "over the 0 MiB limit")
            r"the upload passed the 64\.0 KiB limit \(TREMORLAB_MAX_RECORDING_BYTES\)",
            r.json()["detail"],
        )
        boundary = uuid.uuid4().hex
        body = _multipart(boundary, "big.csv", big)
        declared = {
            **h,
            "Content-Type": f"multipart/form-data; boundary={boundary}",
            "Content-Length": str(limit + 2 * 2**20),  # refused on the header alone
        }
        r = c.post("/api/v1/recordings", content=body[:1000], headers=declared)
        assert r.status_code == 413

        def chunks() -> Iterator[bytes]:  # no Content-Length: refused while streaming
            for i in range(0, len(body), 8192):
                yield body[i : i + 8192]

        ctype = {**h, "Content-Type": f"multipart/form-data; boundary={boundary}"}
        r = c.post("/api/v1/recordings", content=chunks(), headers=ctype)
        assert r.status_code == 413, r.text
        assert c.get("/api/v1/recordings", headers=h).json()["total"] == 0
    assert _leftovers(store) == []


def _multipart(boundary: str, filename: str, content: bytes) -> bytes:
    name = filename.encode("utf-8", "surrogateescape")
    return (
        f"--{boundary}\r\n".encode()
        + b'Content-Disposition: form-data; name="file"; filename="'
        + name
        + b'"\r\nContent-Type: text/csv\r\n\r\n'
        + content
        + f"\r\n--{boundary}--\r\n".encode()
    )


PATH_LIKE = [
    "../../etc/passwd.csv",
    "/etc/cron.d/evil.csv",
    "..\\..\\windows\\system32\\evil.csv",
    "C:\\Users\\x\\evil.csv",
    "....//....//evil.csv",
    "a\x00b.csv",
    "line\tbreak\x1b[31m.csv",
    "%2e%2e%2f%2e%2e%2fevil.csv",
    "./.hidden.csv",
    "..",
    "/",
    "x" * 400 + ".csv",
]


def test_path_like_file_names(store: Store, client: TestClient, clinician: Actor) -> None:
    outside = sorted(p.name for p in store.recordings_dir.parent.parent.iterdir())
    data = sine_csv(duration_s=2.0)
    stored = []
    for name in PATH_LIKE:
        boundary = uuid.uuid4().hex
        r = client.post(
            "/api/v1/recordings",
            content=_multipart(boundary, name, data),
            headers={
                **clinician.headers,
                "Content-Type": f"multipart/form-data; boundary={boundary}",
            },
        )
        assert r.status_code in (201, 422), (name, r.status_code, r.text)
        if r.status_code == 422:  # no suffix left to tell the format: refused, one sentence
            assert name in ("..", "/") and "cannot tell the format" in r.json()["detail"]
            continue
        rec = r.json()
        original = rec["original_name"]
        assert "/" not in original and "\\" not in original and original.isprintable(), name
        assert original not in ("", ".", "..") and len(original) <= 255, name
        assert original.endswith(".csv"), (name, original)
        stored.append(rec)
        got = client.get(f"/api/v1/recordings/{rec['id']}/file", headers=clinician.headers)
        assert got.status_code == 200 and got.content == data
        disposition = got.headers["content-disposition"]
        assert disposition.isprintable() and "/" not in disposition.split("filename", 1)[1]
    assert len(stored) == len(PATH_LIKE) - 2
    files = {p.name for p in store.recordings_dir.iterdir() if p.is_file()}
    assert len(files) == len(stored) and all(re.fullmatch(r"[0-9a-f]{32}\.csv", f) for f in files)
    assert _leftovers(store) == sorted(files)  # no staging left, nothing in subdirectories
    assert sorted(p.name for p in store.recordings_dir.parent.parent.iterdir()) == outside


# --- the database away --------------------------------------------------------------------------
def test_every_route_answers_503_without_a_database(store: Store, tmp_path: Path) -> None:
    """In process, against a PostgreSQL port nobody listens on (tests/hardening/
    test_database_outage.py stops a real server)."""
    down = Store(
        engine=make_engine(f"postgresql+psycopg://postgres@127.0.0.1:{free_port()}/none"),
        recordings_dir=tmp_path / "recordings",
        reports_dir=tmp_path / "reports",
        max_recording_bytes=2**20,
    )
    app = create_app(make_settings(store), store=down)
    c = TestClient(app)  # no lifespan: the server could not even start its live sessions
    headers = {"Authorization": "Bearer tlk_whatever"}
    for op in _http(app, "503"):
        r = _call(c, op, headers=headers, json=BODIES.get(op, {"username": "a", "password": "b"}))
        assert r.status_code == 503, (op, r.status_code, r.text)
        assert r.json() == {"detail": DATABASE_UNAVAILABLE} and r.headers["retry-after"] == "5"
    with c.websocket_connect("/api/v1/live/1/stream?token=tlk_whatever") as ws:
        with pytest.raises(WebSocketDisconnect) as err:
            ws.receive_json()
        assert err.value.code == 1013 and err.value.reason == DATABASE_UNAVAILABLE
    assert WEBSOCKET in operations(app)
