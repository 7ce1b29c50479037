"""Stop keys: a page that loses its sign-in keeps its e-stop (docs/live.md, "Stop keys").

A browser session ends after 8 h, or by a sign-out in another tab, while a live session may
still stimulate; the page then shows the sign-in screen. With the stop key it took while signed
in, its e-stop and FES disable still reach that session's stimulator, and nothing else.
"""

import time

from tests.api.conftest import PASSWORD, Actor, TestClient
from tests.api.test_live_api import _wait
from tests.api.test_live_stops import _stimulating

API = "/api/v1"
HEADER = "X-TremorLab-Stop-Key"


def _until(cond, timeout_s: float) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline
        time.sleep(0.05)


def test_a_signed_out_page_stops_stimulation_with_its_stop_key(
    client: TestClient, clinician: Actor, viewer: Actor
) -> None:
    sid = _stimulating(client, clinician)
    try:
        # signed in through the browser's way: the session cookie and its CSRF token
        r = client.post(
            f"{API}/auth/login", json={"username": viewer.user.username, "password": PASSWORD}
        )
        assert r.status_code == 200, r.text
        csrf = {"X-CSRF-Token": r.json()["csrf_token"]}
        r = client.post(f"{API}/live/sessions/{sid}/stop-key", headers=csrf)
        assert r.status_code == 200, r.text
        key = r.json()["stop_key"]
        assert r.json()["session_id"] == sid and len(key) >= 40
        assert client.post(f"{API}/auth/logout", headers=csrf).status_code == 204
        client.cookies.clear()
        # signed out: no stop without the key ...
        r = client.post(f"{API}/live/sessions/{sid}/estop")
        assert r.status_code == 401
        assert _wait(client, sid, clinician, lambda s: s["emulator"]["active"], 5)
        # ... and with it, the e-stop reaches the stimulator
        r = client.post(f"{API}/live/sessions/{sid}/estop", headers={HEADER: key})
        assert r.status_code == 200, r.text
        assert r.json()["fes"]["state"] == "estopped"
        _wait(client, sid, clinician, lambda s: not s["emulator"]["active"], 5)
        # FES disable too (after a reset and a new enable by the clinician)
        headers = clinician.headers
        assert client.post(f"{API}/live/sessions/{sid}/estop/reset", headers=headers).is_success
        assert client.post(f"{API}/live/sessions/{sid}/fes/enable", headers=headers).is_success
        _wait(client, sid, clinician, lambda s: s["emulator"]["active"], 20)
        r = client.post(f"{API}/live/sessions/{sid}/fes/disable", headers={HEADER: key})
        assert r.status_code == 200 and r.json()["fes"]["enabled"] is False
        # it can stop only: the rest needs a sign-in
        for method, path in (
            ("POST", "estop/reset"),
            ("POST", "fes/enable"),
            ("POST", "stop"),
            ("GET", ""),
            ("POST", "stop-key"),
        ):
            url = f"{API}/live/sessions/{sid}/{path}".rstrip("/")
            assert client.request(method, url, headers={HEADER: key}).status_code == 401, path
        # a wrong key is refused in a sentence, a signed-in user's stop needs none
        r = client.post(f"{API}/live/sessions/{sid}/estop", headers={HEADER: "x" * 43})
        assert r.status_code == 401
        assert r.json()["detail"] == (
            f"this stop key is not one of live session {sid}: sign in to stop it"
        )
        wrong = {HEADER: "x" * 43, **viewer.headers}
        assert client.post(f"{API}/live/sessions/{sid}/estop", headers=wrong).status_code == 200
    finally:
        assert client.post(f"{API}/live/sessions/{sid}/stop", headers=clinician.headers).is_success
    # the key ends with its session: the page is told the session is gone (and forgets it);
    # a key never issued learns nothing of which sessions run (401, as for no key)
    r = client.post(f"{API}/live/sessions/{sid}/estop", headers={HEADER: key})
    assert r.status_code == 404
    assert r.json()["detail"] == f"there is no running live session {sid}"
    assert (
        client.post(f"{API}/live/sessions/{sid}/estop", headers={HEADER: "y" * 43}).status_code
        == 401
    )
    r = client.post(f"{API}/live/sessions/{sid + 1}/estop", headers={HEADER: key})
    assert r.status_code == 401  # another session's key


def test_nobody_can_push_out_another_users_stop_key(
    client: TestClient, clinician: Actor, viewer: Actor
) -> None:
    # each user keeps up to 16 keys of a session, their own oldest dropped first: a viewer (or a
    # tab that cannot store its key and asks at every poll) cannot void a clinician's key
    sid = _stimulating(client, clinician)
    manager = client.app.state.live  # type: ignore[attr-defined]
    try:
        url = f"{API}/live/sessions/{sid}/stop-key"
        key = client.post(url, headers=clinician.headers).json()["stop_key"]
        theirs = [client.post(url, headers=viewer.headers).json()["stop_key"] for _ in range(70)]
        r = client.post(f"{API}/live/sessions/{sid}/estop", headers={HEADER: key})
        assert r.status_code == 200, r.text
        assert manager.stop_key_holder(sid, key) == clinician.user.username
        assert [manager.stop_key_holder(sid, k) for k in theirs[-16:]] == [
            viewer.user.username
        ] * 16
        assert all(manager.stop_key_holder(sid, k) is None for k in theirs[:-16])
        assert len(manager._running[sid].stop_keys) == 17
        assert manager.stop_key_holder(sid + 1, key) is None  # another session's: no
        assert not any(k in manager._running[sid].stop_keys for k in [key, *theirs])  # hashes
    finally:
        client.post(f"{API}/live/sessions/{sid}/stop", headers=clinician.headers)


def test_a_key_asked_for_as_its_session_stops_is_not_issued(
    client: TestClient, clinician: Actor
) -> None:
    """The session stopped between the key's request finding it and keeping the key: the key
    was mirrored to the stop listener and never forgotten there, and the answer was 200."""
    from tests.api.test_live_api import _virtual_session

    sid = _virtual_session(client, clinician)
    manager = client.app.state.live  # type: ignore[attr-defined]
    found = manager._require

    def require_then_stop(session_id: int):  # type: ignore[no-untyped-def]
        running = found(session_id)
        manager._require = found  # (stop finds it too)
        manager.stop(session_id, actor_id=None)  # the interleaving
        return running

    manager._require = require_then_stop
    try:
        r = client.post(f"{API}/live/sessions/{sid}/stop-key", headers=clinician.headers)
    finally:
        manager._require = found
    assert r.status_code == 404, r.text
    assert client.app.state.stop_credentials._stop_keys == {}  # type: ignore[attr-defined]
