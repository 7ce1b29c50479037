"""A session running live keeps its rows until it stops: deletes of it, of its trials and of its
patient are refused (409), and the stop stores its recording and trials as usual."""

import time

from tests.api.conftest import Actor, TestClient
from tremorlab.store import Store

API = "/api/v1"


def test_a_running_session_cannot_be_deleted(
    client: TestClient, clinician: Actor, store: Store
) -> None:
    h = clinician.headers
    pid = client.post(f"{API}/patients", json={"code": "LIVE-DEL"}, headers=h).json()["id"]
    r = client.post(
        f"{API}/live/sessions",
        json={"patient_id": pid, "source": {"kind": "virtual", "rate_hz": 100}},
        headers=h,
    )
    assert r.status_code == 201, r.text
    sid = r.json()["session_id"]
    assert client.post(f"{API}/live/sessions/{sid}/record", headers=h).status_code == 200
    r = client.post(f"{API}/live/sessions/{sid}/trials", json={"task": "rest"}, headers=h)
    assert r.status_code == 200, r.text
    (trial,) = client.get(f"{API}/trials?session_id={sid}", headers=h).json()["items"]
    tid = trial["id"]
    deadline = time.monotonic() + 20
    while (
        client.get(f"{API}/live/sessions/{sid}", headers=h).json()["recording"]["duration_s"] < 2.0
    ):
        assert time.monotonic() < deadline
        time.sleep(0.1)

    running = f"while live session {sid} runs: stop it first (POST {API}/live/sessions/{sid}/stop)"
    for path, what in (
        (f"/trials/{tid}", f"trial {tid}"),
        (f"/sessions/{sid}", f"session {sid}"),
        (f"/sessions/{sid}?cascade=true", f"session {sid}"),
        (f"/patients/{pid}?cascade=true", f"patient {pid}"),
    ):
        r = client.delete(f"{API}{path}", headers=h)
        assert r.status_code == 409, (path, r.text)
        assert r.json() == {"detail": f"cannot delete {what} {running}"}
    assert client.get(f"{API}/trials/{tid}", headers=h).status_code == 200

    # before, the deletes went through: the stop then answered 404 ("there is no session N")
    # and the recording stayed in recordings/live/ without a row
    r = client.post(f"{API}/live/sessions/{sid}/stop", headers=h)
    assert r.status_code == 200, r.text
    rec_id = r.json()["recording_id"]
    assert rec_id is not None
    trial = client.get(f"{API}/trials/{tid}", headers=h).json()
    assert trial["recording_id"] == rec_id and trial["end_s"] is not None
    assert client.get(f"{API}/sessions/{sid}", headers=h).json()["status"] == "completed"

    # once stopped, it can go like any other session
    r = client.delete(f"{API}/sessions/{sid}?cascade=true", headers=h)
    assert r.status_code == 200, r.text
    assert r.json()["deleted"]["recordings"] == [rec_id]
    assert not list((store.recordings_dir / "live").glob("*.tlrec"))
