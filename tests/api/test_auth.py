"""Authentication and roles on every endpoint: cookies with CSRF, tokens, the denied cases."""

import re
from typing import Any

import pytest
from fastapi import FastAPI

from tests.api.conftest import PASSWORD, SECRET, Actor, TestClient
from tremorlab.store import credentials

OPEN = {("GET", "/health"), ("POST", "/api/v1/auth/login")}
LOGIN = ("POST", "/api/v1/auth/login")
# changes a viewer may make to their own credentials
VIEWER_MAY = {
    ("POST", "/api/v1/auth/logout"),
    ("POST", "/api/v1/users/me/password"),
    ("DELETE", "/api/v1/tokens/{token_id}"),
    # anyone watching a patient must be able to stop the stimulation
    ("POST", "/api/v1/live/sessions/{session_id}/estop"),
    ("POST", "/api/v1/live/sessions/{session_id}/fes/disable"),
    # and keep the means to when the sign-in ends (a stop key)
    ("POST", "/api/v1/live/sessions/{session_id}/stop-key"),
}
ADMIN_ONLY = {
    ("GET", "/api/v1/users"),
    ("POST", "/api/v1/users"),
    ("GET", "/api/v1/users/{user_id}"),
    ("PATCH", "/api/v1/users/{user_id}"),
    ("GET", "/api/v1/audit"),
}


def _operations(app: FastAPI) -> list[tuple[str, str]]:
    ops = []
    for path, item in app.openapi()["paths"].items():
        for method in item:
            ops.append((method.upper(), path))
    return sorted(ops)


def _url(path: str) -> str:
    return re.sub(r"\{[^}]+\}", "1", path)


def _call(client: TestClient, method: str, path: str, **kwargs: Any) -> Any:
    return client.request(method, _url(path), **kwargs)


def test_every_endpoint_but_health_and_login_needs_authentication(
    app: FastAPI, client: TestClient
) -> None:
    ops = _operations(app)
    assert len(ops) > 30
    for method, path in ops:
        r = _call(client, method, path)
        if (method, path) in OPEN:
            assert r.status_code != 401, (method, path)
            continue
        assert r.status_code == 401, (method, path, r.status_code)
        assert r.headers["www-authenticate"] == "Bearer"
        assert "needs authentication" in r.json()["detail"]


def test_viewers_cannot_change_anything(app: FastAPI, client: TestClient, viewer: Actor) -> None:
    for method, path in _operations(app):
        if method == "GET" or (method, path) in VIEWER_MAY or (method, path) == LOGIN:
            continue
        r = _call(client, method, path, headers=viewer.headers, json={})
        assert r.status_code == 403, (method, path, r.status_code, r.text)
        assert r.json()["detail"].startswith("'viewer' is a viewer")


def test_only_admins_manage_users(client: TestClient, clinician: Actor, admin: Actor) -> None:
    for method, path in ADMIN_ONLY:
        r = _call(client, method, path, headers=clinician.headers, json={})
        assert r.status_code == 403 and "only admins" in r.json()["detail"], (method, path)
        assert _call(client, method, path, headers=admin.headers, json={}).status_code != 403


def test_viewers_can_read(client: TestClient, viewer: Actor) -> None:
    for path in ("/api/v1/patients", "/api/v1/sessions", "/api/v1/recordings", "/api/v1/reports"):
        assert client.get(path, headers=viewer.headers).status_code == 200


def test_a_revoked_token_is_refused(client: TestClient, clinician: Actor, admin: Actor) -> None:
    tokens = client.get("/api/v1/tokens", headers=clinician.headers).json()["items"]
    assert client.get("/api/v1/patients", headers=clinician.headers).status_code == 200
    r = client.delete(f"/api/v1/tokens/{tokens[0]['id']}", headers=admin.headers)
    assert r.status_code == 200 and r.json()["revoked_at"] is not None
    r = client.get("/api/v1/patients", headers=clinician.headers)
    assert r.status_code == 401 and r.json() == {"detail": "the API token has been revoked"}


def test_wrong_tokens_are_refused(client: TestClient) -> None:
    for value in ("Bearer tlk_nonsense", "Bearer ", "Basic dXNlcjpwYXNz"):
        r = client.get("/api/v1/patients", headers={"Authorization": value})
        assert r.status_code == 401, value


def _login(client: TestClient, username: str = "clinician") -> dict[str, Any]:
    r = client.post("/api/v1/auth/login", json={"username": username, "password": PASSWORD})
    assert r.status_code == 200, r.text
    body: dict[str, Any] = r.json()
    return body


@pytest.mark.usefixtures("actors")
def test_login_sets_a_strict_httponly_session_cookie(client: TestClient) -> None:
    r = client.post("/api/v1/auth/login", json={"username": "clinician", "password": PASSWORD})
    assert r.status_code == 200
    cookies = r.headers.get_list("set-cookie")
    session = next(c for c in cookies if c.startswith("tremorlab_session="))
    csrf = next(c for c in cookies if c.startswith("tremorlab_csrf="))
    assert "HttpOnly" in session and "SameSite=strict" in session and "Path=/" in session
    assert "HttpOnly" not in csrf and "SameSite=strict" in csrf
    token = session.split(";")[0].split("=", 1)[1]
    assert r.json()["csrf_token"] == credentials.csrf_token(SECRET, token)
    assert r.json()["user"]["username"] == "clinician"
    assert "password" not in r.text and "hash" not in r.text


@pytest.mark.usefixtures("actors")
def test_cookie_changes_need_the_csrf_token(client: TestClient) -> None:
    body = _login(client)
    assert client.get("/api/v1/patients").status_code == 200  # reads need no CSRF token
    me = client.get("/api/v1/auth/me").json()
    assert me["auth"] == "session" and me["csrf_token"] == body["csrf_token"]
    r = client.post("/api/v1/patients", json={"code": "P-1"})
    assert r.status_code == 403 and "CSRF token" in r.json()["detail"]
    r = client.post("/api/v1/patients", json={"code": "P-1"}, headers={"X-CSRF-Token": "0" * 64})
    assert r.status_code == 403
    r = client.post(
        "/api/v1/patients", json={"code": "P-1"}, headers={"X-CSRF-Token": body["csrf_token"]}
    )
    assert r.status_code == 201


@pytest.mark.usefixtures("actors")
def test_logout_ends_the_session(client: TestClient) -> None:
    body = _login(client)
    old_cookie = client.cookies.get("tremorlab_session")
    assert client.post("/api/v1/auth/logout").status_code == 403  # CSRF applies to logout too
    r = client.post("/api/v1/auth/logout", headers={"X-CSRF-Token": body["csrf_token"]})
    assert r.status_code == 204
    assert client.get("/api/v1/patients").status_code == 401
    client.cookies.set("tremorlab_session", old_cookie or "")
    r = client.get("/api/v1/patients")
    assert r.status_code == 401 and "ended" in r.json()["detail"]


@pytest.mark.usefixtures("actors")
def test_wrong_passwords_and_unknown_users_get_the_same_answer(client: TestClient) -> None:
    a = client.post("/api/v1/auth/login", json={"username": "clinician", "password": "nope!"})
    b = client.post("/api/v1/auth/login", json={"username": "nobody", "password": PASSWORD})
    assert a.status_code == b.status_code == 401
    assert a.json() == b.json() == {"detail": "wrong username or password"}
    assert "tremorlab_session" not in client.cookies


def test_a_bearer_token_wins_over_a_cookie(client: TestClient, viewer: Actor) -> None:
    _login(client, "clinician")
    r = client.post("/api/v1/patients", json={"code": "P-1"}, headers=viewer.headers)
    assert r.status_code == 403  # acting as the viewer, whatever the cookie says


@pytest.mark.usefixtures("actors")
def test_every_cookie_change_needs_the_csrf_token(app: FastAPI, client: TestClient) -> None:
    # "the browser's session cookie, which must come with its X-CSRF-Token on anything but
    # GET/HEAD/OPTIONS": every POST, PUT, PATCH and DELETE of the API, the stops included,
    # whoever signs in (an admin here, so that no role check answers first)
    _login(client, "admin")
    changes = [(m, p) for m, p in _operations(app) if m not in ("GET", "HEAD", "OPTIONS")]
    assert {m for m, _ in changes} >= {"POST", "PATCH", "DELETE"}
    for method, path in changes:
        if (method, path) == LOGIN:
            continue
        r = _call(client, method, path, json={})
        assert r.status_code == 403, (method, path, r.status_code, r.text)
        assert "CSRF token" in r.json()["detail"], (method, path)
