"""``GET/PUT /api/v1/viz``: the viewer's address and what the shared scene shows."""

import time
import urllib.request
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi import FastAPI

from tests.api.conftest import TestClient
from tests.store.samples import sine_csv
from tests.viz.conftest import Actor, make_settings
from tremorlab.api.app import create_app
from tremorlab.store import Store

API = "/api/v1"


@pytest.fixture
def app(store: Store) -> FastAPI:
    return create_app(make_settings(store, viser_port=0), store=store)


@pytest.fixture
def client(app: FastAPI) -> Iterator[TestClient]:
    with TestClient(app) as c:
        yield c


def test_get_gives_a_viewer_url_that_serves_the_viewer(client: TestClient, viewer: Actor) -> None:
    r = client.get(f"{API}/viz", headers=viewer.headers)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["available"] is True
    assert body["mode"] == "idle"
    assert body["url"].startswith("http://127.0.0.1:")
    page = urllib.request.urlopen(body["url"], timeout=5).read().decode()
    assert "<html" in page.lower()


def test_switched_off(store: Store, viewer: Actor, clinician: Actor) -> None:
    app = create_app(make_settings(store, viser_enabled=False), store=store)
    with TestClient(app) as client:
        body = client.get(f"{API}/viz", headers=viewer.headers).json()
        assert body["available"] is False
        assert "TREMORLAB_VISER_ENABLED=false" in body["detail"]
        r = client.put(f"{API}/viz", headers=clinician.headers, json={"show": "idle"})
        assert r.status_code == 422


def test_viewers_may_not_change_the_shared_scene(client: TestClient, viewer: Actor) -> None:
    r = client.put(f"{API}/viz", headers=viewer.headers, json={"show": "idle"})
    assert r.status_code == 403


def _recommendation(client: TestClient, actor: Actor) -> int:
    """A real recommendation: an uploaded 6 Hz sine, its report, two TMDs for 75.4 kg, 1.75 m."""
    rec = client.post(
        f"{API}/recordings",
        files={"file": ("w.csv", sine_csv(freq_hz=6.0, seed=1))},
        headers=actor.headers,
    ).json()
    report = client.post(f"{API}/recordings/{rec['id']}/reports", json={}, headers=actor.headers)
    made = client.post(
        f"{API}/reports/{report.json()['id']}/tmd-recommendations",
        json={"n": 2, "body_mass_kg": 75.4, "height_m": 1.75},
        headers=actor.headers,
    )
    assert made.status_code == 201, made.text
    rec_id: int = made.json()["id"]
    return rec_id


def test_put_shows_a_recommendation_and_back_to_rest(
    client: TestClient, clinician: Actor, app: FastAPI
) -> None:
    rec_id = _recommendation(client, clinician)
    r = client.put(
        f"{API}/viz",
        headers=clinician.headers,
        json={"show": "tmd", "recommendation_id": rec_id, "exaggeration": 8},
    )
    assert r.status_code == 200, r.text
    body = r.json()
    assert (body["mode"], body["recommendation_id"], body["exaggeration"]) == ("tmd", rec_id, 8)
    # 2% of the arm's 3.77 kg (Winter: 5% of 75.4 kg), split in two
    assert body["status"] == "2 TMDs, 75 g"
    assert len(app.state.viz.scene.tmd_handles) == 2
    r = client.put(f"{API}/viz", headers=clinician.headers, json={"show": "idle"})
    assert r.json()["mode"] == "idle"
    assert app.state.viz.scene.tmd_handles == []


def test_put_refuses_unknown_and_incomplete_targets(client: TestClient, clinician: Actor) -> None:
    r = client.put(
        f"{API}/viz", headers=clinician.headers, json={"show": "tmd", "recommendation_id": 99}
    )
    assert r.status_code == 404
    assert r.json()["detail"] == "there is no TMD recommendation 99"
    r = client.put(f"{API}/viz", headers=clinician.headers, json={"show": "live"})
    assert r.status_code == 422
    assert "needs the session_id" in r.json()["detail"]
    r = client.put(
        f"{API}/viz", headers=clinician.headers, json={"show": "idle", "exaggeration": 0}
    )
    assert r.status_code == 422


def _wait_viz(client: TestClient, actor: Actor, cond: Any, timeout_s: float) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        body: dict[str, Any] = client.get(f"{API}/viz", headers=actor.headers).json()
        if cond(body):
            return body
        assert time.monotonic() < deadline, body
        time.sleep(0.05)


def test_follows_a_live_virtual_patient_until_it_stops(
    client: TestClient, clinician: Actor, app: FastAPI
) -> None:
    """The scene subscribes to a real session (virtual patient on a pty, the EKF) and turns
    the wrist by the exaggerated tremor angle; the session's stop ends it."""
    r = client.post(
        f"{API}/patients",
        json={"code": "VIZ-LIVE", "body_mass_kg": 82, "height_m": 1.81},
        headers=clinician.headers,
    )
    pid = r.json()["id"]
    started = client.post(
        f"{API}/live/sessions",
        json={"patient_id": pid, "source": {"kind": "virtual", "rate_hz": 100, "tremor_hz": 6}},
        headers=clinician.headers,
    )
    assert started.status_code == 201, started.text
    sid = started.json()["session_id"]
    r = client.put(
        f"{API}/viz", json={"show": "live", "session_id": sid}, headers=clinician.headers
    )
    assert r.status_code == 200, r.text
    assert (r.json()["mode"], r.json()["session_id"]) == ("live", sid)
    # The patient's own segments (Winter 2009 for 82 kg, 1.81 m): the forearm starts 0.186 H out.
    scene = app.state.viz.scene
    assert scene.fore.position[0] == pytest.approx(0.186 * 1.81)
    body = _wait_viz(client, clinician, lambda b: b["updates_shown"] >= 20, 20)
    assert body["status"] == "Live"
    angles = set()
    for _ in range(20):
        angles.add(round(float(scene.pose.wrist_rad), 6))
        time.sleep(0.03)
    assert len(angles) > 3  # the wrist moves with the tremor
    client.post(f"{API}/live/sessions/{sid}/stop", headers=clinician.headers)
    body = _wait_viz(client, clinician, lambda b: b["status"] == "Session ended", 10)
    assert scene.pose.wrist_rad == 0.0


def test_following_a_session_that_is_not_running_is_404(
    client: TestClient, clinician: Actor
) -> None:
    r = client.put(f"{API}/viz", json={"show": "live", "session_id": 42}, headers=clinician.headers)
    assert r.status_code == 404
    assert r.json()["detail"] == "there is no session 42"
    pid = client.post(
        f"{API}/patients", json={"code": "VIZ-DONE"}, headers=clinician.headers
    ).json()["id"]
    done = client.post(
        f"{API}/sessions", json={"patient_id": pid}, headers=clinician.headers
    ).json()["id"]
    r = client.put(
        f"{API}/viz", json={"show": "live", "session_id": done}, headers=clinician.headers
    )
    assert r.status_code == 404
    assert r.json()["detail"] == f"there is no running live session {done}"
    assert client.get(f"{API}/viz", headers=clinician.headers).json()["mode"] == "idle"
