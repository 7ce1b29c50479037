"""A live trial's condition is stored lower-case, as POST /trials stores it, so that the
?condition= filter (which lower-cases its value) finds it; live bodies refuse NUL characters."""

from tests.api.conftest import Actor, TestClient

API = "/api/v1"


def test_a_live_trials_condition_is_stored_lower_case(client: TestClient, clinician: Actor) -> None:
    h = clinician.headers
    pid = client.post(f"{API}/patients", json={"code": "LIVE-TR"}, headers=h).json()["id"]
    r = client.post(
        f"{API}/live/sessions",
        json={"patient_id": pid, "source": {"kind": "virtual", "rate_hz": 100}},
        headers=h,
    )
    assert r.status_code == 201, r.text
    sid = r.json()["session_id"]
    try:
        assert client.post(f"{API}/live/sessions/{sid}/record", headers=h).status_code == 200
        r = client.post(
            f"{API}/live/sessions/{sid}/trials",
            json={"task": "rest", "condition": "x\x00"},
            headers=h,
        )
        assert r.status_code == 422, r.text  # PostgreSQL cannot store NUL: it had been a 500
        assert "NUL" in r.json()["detail"]
        r = client.post(
            f"{API}/live/sessions/{sid}/trials",
            json={"task": "rest", "condition": "FES"},
            headers=h,
        )
        assert r.status_code == 200, r.text
        # before, the trial was stored as 'FES' and ?condition=FES (looked up as 'fes') missed it
        found = client.get(f"{API}/trials?condition=FES&session_id={sid}", headers=h).json()
        assert [t["condition"] for t in found["items"]] == ["fes"]
    finally:
        assert client.post(f"{API}/live/sessions/{sid}/stop", headers=h).status_code == 200
