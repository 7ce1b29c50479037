"""Users, tokens and the audit trail over HTTP."""

from fastapi import FastAPI

from tests.api.conftest import PASSWORD, Actor, TestClient

API = "/api/v1"


def test_admins_manage_users(client: TestClient, admin: Actor) -> None:
    r = client.post(
        f"{API}/users",
        json={
            "username": "dr.new",
            "password": "s3cret-enough",
            "role": "clinician",
            "full_name": "Dr New",
        },
        headers=admin.headers,
    )
    assert r.status_code == 201 and r.json()["role"] == "clinician"
    assert "password" not in r.text
    uid = r.json()["id"]
    r = client.post(
        f"{API}/users",
        json={"username": "dr.new", "password": "s3cret-enough"},
        headers=admin.headers,
    )
    assert r.status_code == 409
    r = client.post(
        f"{API}/users", json={"username": "x y", "password": "short"}, headers=admin.headers
    )
    assert r.status_code == 422
    r = client.patch(
        f"{API}/users/{uid}", json={"role": "viewer", "is_active": False}, headers=admin.headers
    )
    assert r.status_code == 200 and (r.json()["role"], r.json()["is_active"]) == ("viewer", False)
    r = client.post(f"{API}/auth/login", json={"username": "dr.new", "password": "s3cret-enough"})
    assert r.status_code == 401  # deactivated
    r = client.patch(f"{API}/users/{admin.user.id}", json={"role": "viewer"}, headers=admin.headers)
    assert r.status_code == 409 and "last active admin" in r.json()["detail"]
    listed = client.get(f"{API}/users?role=admin", headers=admin.headers).json()
    assert [u["username"] for u in listed["items"]] == ["admin"]
    assert client.get(f"{API}/users/999", headers=admin.headers).status_code == 404


def test_users_change_their_own_password(client: TestClient, viewer: Actor) -> None:
    r = client.post(
        f"{API}/users/me/password",
        json={"current_password": "wrong", "new_password": "another long one"},
        headers=viewer.headers,
    )
    assert r.status_code == 422 and r.json() == {"detail": "the current password is wrong"}
    r = client.post(
        f"{API}/users/me/password",
        json={"current_password": PASSWORD, "new_password": "another long one"},
        headers=viewer.headers,
    )
    assert r.status_code == 200
    r = client.post(
        f"{API}/auth/login", json={"username": "viewer", "password": "another long one"}
    )
    assert r.status_code == 200


def test_tokens_are_shown_once_and_can_be_revoked(
    client: TestClient, clinician: Actor, viewer: Actor, admin: Actor
) -> None:
    r = client.post(f"{API}/tokens", json={"label": "matlab"}, headers=clinician.headers)
    assert r.status_code == 201
    made = r.json()
    assert made["token"].startswith(made["prefix"]) and made["user_id"] == clinician.user.id
    listed = client.get(f"{API}/tokens", headers=clinician.headers).json()["items"]
    assert {t["label"] for t in listed} == {"tests", "matlab"}
    assert all("token" not in t for t in listed)
    bearer = {"Authorization": f"Bearer {made['token']}"}
    assert client.get(f"{API}/auth/me", headers=bearer).json()["auth"] == "token"
    used = client.get(f"{API}/tokens", headers=clinician.headers).json()["items"]
    assert next(t for t in used if t["id"] == made["id"])["last_used_at"] is not None
    r = client.post(f"{API}/tokens", json={"label": "x"}, headers=viewer.headers)
    assert r.status_code == 403
    r = client.post(f"{API}/tokens", json={"user_id": viewer.user.id}, headers=clinician.headers)
    assert r.status_code == 403
    r = client.post(
        f"{API}/tokens",
        json={"user_id": viewer.user.id, "label": "for viewer"},
        headers=admin.headers,
    )
    assert r.status_code == 201 and r.json()["user_id"] == viewer.user.id
    r = client.delete(f"{API}/tokens/{made['id']}", headers=viewer.headers)
    assert r.status_code == 404  # another user's token: as though it did not exist
    r = client.delete(f"{API}/tokens/{made['id']}", headers=clinician.headers)
    assert r.status_code == 200 and r.json()["revoked_at"] is not None
    assert client.get(f"{API}/auth/me", headers=bearer).status_code == 401
    r = client.get(f"{API}/tokens?user_id={admin.user.id}", headers=clinician.headers)
    assert r.status_code == 403


def test_the_audit_trail_says_who_did_what(
    client: TestClient, clinician: Actor, admin: Actor
) -> None:
    p = client.post(f"{API}/patients", json={"code": "PD-1"}, headers=clinician.headers).json()
    client.patch(f"{API}/patients/{p['id']}", json={"diagnosis": "ET"}, headers=clinician.headers)
    client.delete(f"{API}/patients/{p['id']}", headers=clinician.headers)
    r = client.get(
        f"{API}/audit", params={"entity": "patient", "entity_id": p["id"]}, headers=admin.headers
    )
    events = r.json()["items"]
    assert [e["action"] for e in events] == ["delete", "update", "create"]
    assert {e["username"] for e in events} == {"clinician"}
    assert events[1]["detail"] == {"changes": {"diagnosis": [None, "ET"]}}
    assert events[0]["detail"]["record"]["code"] == "PD-1"
    r = client.get(f"{API}/audit?action=delete", headers=admin.headers)
    assert r.json()["total"] == 1


def _browser(app: FastAPI, username: str, password: str) -> tuple[TestClient, str]:
    """A separate browser signed in as ``username`` (its own cookie jar); returns its CSRF."""
    browser = TestClient(app)
    r = browser.post(f"{API}/auth/login", json={"username": username, "password": password})
    assert r.status_code == 200, r.text
    return browser, r.json()["csrf_token"]


def test_a_password_reset_ends_the_users_browser_sessions(
    app: FastAPI, client: TestClient, admin: Actor, clinician: Actor
) -> None:
    """Before, an admin's reset (PATCH /users/{id} with a password) left every browser
    signed in with the old password signed in, for up to TREMORLAB_SESSION_TTL_S."""
    elsewhere, _ = _browser(app, "clinician", PASSWORD)
    assert elsewhere.get(f"{API}/auth/me").status_code == 200
    r = client.patch(
        f"{API}/users/{clinician.user.id}",
        json={"password": "a new long password"},
        headers=admin.headers,
    )
    assert r.status_code == 200, r.text
    r = elsewhere.get(f"{API}/auth/me")
    assert r.status_code == 401 and r.json() == {"detail": "the session has ended: sign in again"}
    fresh, _ = _browser(app, "clinician", "a new long password")
    assert fresh.get(f"{API}/auth/me").status_code == 200
    # a change that is not a password leaves the sessions alone
    r = client.patch(
        f"{API}/users/{clinician.user.id}", json={"full_name": "Dr C"}, headers=admin.headers
    )
    assert r.status_code == 200 and fresh.get(f"{API}/auth/me").status_code == 200


def test_changing_ones_password_ends_ones_other_browser_sessions(
    app: FastAPI, viewer: Actor
) -> None:
    """Before, the other browsers (another computer, a stolen cookie) stayed signed in."""
    here, csrf = _browser(app, "viewer", PASSWORD)
    there, _ = _browser(app, "viewer", PASSWORD)
    r = here.post(
        f"{API}/users/me/password",
        json={"current_password": PASSWORD, "new_password": "another long one"},
        headers={"X-CSRF-Token": csrf},
    )
    assert r.status_code == 200, r.text
    assert here.get(f"{API}/auth/me").status_code == 200  # the browser that changed it
    r = there.get(f"{API}/auth/me")
    assert r.status_code == 401 and r.json() == {"detail": "the session has ended: sign in again"}
    # with an API token (no browser session of its own) every browser session ends
    r = TestClient(app).post(
        f"{API}/users/me/password",
        json={"current_password": "another long one", "new_password": "a third long one"},
        headers=viewer.headers,
    )
    assert r.status_code == 200, r.text
    assert here.get(f"{API}/auth/me").status_code == 401
