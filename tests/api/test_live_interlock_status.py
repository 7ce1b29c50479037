"""FES enable refused by the safety layer's interlock (a latched e-stop) is a 409: the request
conflicts with the session's state. Before, it fell through to 400, the status docs/api.md does
not list and the API gives a serial port that cannot be opened."""

from typing import Any

from fastapi import FastAPI

from tests.api.conftest import Actor, TestClient
from tremorlab.fes.safety import InterlockError

API = "/api/v1"
LATCHED = "the e-stop is latched: reset it before arming again"


class _Latched:
    """A live manager whose one session has its e-stop latched (what the safety layer says)."""

    def enable_fes(self, session_id: int) -> dict[str, Any]:
        raise InterlockError(LATCHED)


def test_fes_enable_while_the_estop_is_latched_is_a_conflict(
    app: FastAPI, client: TestClient, clinician: Actor
) -> None:
    real = app.state.live
    app.state.live = _Latched()
    try:
        r = client.post(f"{API}/live/sessions/7/fes/enable", json={}, headers=clinician.headers)
    finally:
        app.state.live = real
    assert r.status_code == 409 and r.json() == {"detail": LATCHED}
    responses = client.get("/openapi.json").json()["paths"][
        f"{API}/live/sessions/{{session_id}}/fes/enable"
    ]["post"]["responses"]
    assert "409" in responses


def test_fes_enable_on_a_sensor_that_stopped_is_a_conflict_through_the_session_process(
    client: TestClient, clinician: Actor
) -> None:
    # the session's own interlock (FES needs live data), raised in its process and answered
    # 409 like the safety layer's; it was a DeviceError, 400, "a device could not be opened"
    from tests.api.test_live_api import FAST_FES, _patient, _wait

    h = clinician.headers
    start = {"patient_id": _patient(client, clinician), "source": {"kind": "virtual"}}
    r = client.post(f"{API}/live/sessions", json={**start, "fes": FAST_FES}, headers=h)
    assert r.status_code == 201, r.text
    sid = r.json()["session_id"]
    try:
        _wait(client, sid, clinician, lambda s: s["tracking"], 30)
        assert (
            client.post(f"{API}/live/sessions/{sid}/virtual/unplug", headers=h).status_code == 200
        )
        _wait(client, sid, clinician, lambda s: s["source"]["state"] in ("lost", "stale"), 10)
        r = client.post(f"{API}/live/sessions/{sid}/fes/enable", headers=h)
        assert r.status_code == 409, r.text
        assert r.json()["detail"].endswith(": FES needs live data"), r.json()
    finally:
        client.post(f"{API}/live/sessions/{sid}/stop", headers=h)
