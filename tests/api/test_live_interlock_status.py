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
