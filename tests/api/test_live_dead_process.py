"""A session process that dies (killed, out of memory) mid-session: its status stops claiming
stimulation, an e-stop answers with the truth, and the session can be stopped and stored
(interrupted, with its recording and trials)."""

import os
import signal

from tests.api.conftest import Actor, TestClient
from tests.api.test_live_api import API, FAST_FES, _wait


def test_a_dead_session_process_is_said_so_and_can_be_stopped_and_stored(
    client: TestClient, clinician: Actor
) -> None:
    h = clinician.headers
    pid = client.post(f"{API}/patients", json={"code": "DEAD-1"}, headers=h).json()["id"]
    r = client.post(f"{API}/live/sessions", json={"patient_id": pid, "fes": FAST_FES}, headers=h)
    assert r.status_code == 201, r.text
    sid = r.json()["session_id"]
    _wait(client, sid, clinician, lambda s: s["tracking"], 30)
    assert client.post(f"{API}/live/sessions/{sid}/record", headers=h).status_code == 200
    for condition in ("baseline", "fes"):  # a baseline long enough for a report, then FES
        trial = {"task": "rest", "condition": condition}
        r = client.post(f"{API}/live/sessions/{sid}/trials", json=trial, headers=h)
        assert r.status_code == 200, r.text
        if condition == "baseline":
            _wait(client, sid, clinician, lambda s: s["recording"]["duration_s"] >= 6.5, 30)
    assert client.post(f"{API}/live/sessions/{sid}/fes/enable", headers=h).status_code == 200
    _wait(client, sid, clinician, lambda s: (s.get("emulator") or {}).get("active"), 30)
    st = _wait(client, sid, clinician, lambda s: s["recording"]["duration_s"] >= 13.0, 30)
    for _attempt in range(5):  # killed while stimulating: the scene under test
        if (st.get("emulator") or {}).get("active") and st["fes"]["state"] == "armed":
            break
        # the session had stopped it itself (on a loaded machine its IMU data went stale: a
        # stop of ours, confirmed, not the one this test is about): again
        assert client.post(f"{API}/live/sessions/{sid}/fes/enable", headers=h).status_code == 200
        st = _wait(client, sid, clinician, lambda s: (s.get("emulator") or {}).get("active"), 30)
    os.kill(st["process"]["pid"], signal.SIGKILL)
    st = _wait(client, sid, clinician, lambda s: not s["process"]["alive"], 10)
    # before, the status went on saying "armed", "stimulating", and an e-stop answered so
    assert st["state"] == "failed"
    assert st["fes"]["state"] == "stopped" and st["fes"]["enabled"] is False
    assert "watchdog" in st["fes"]["stop_reason"] and st["fes"]["stop_confirmed"] is False
    r = client.post(f"{API}/live/sessions/{sid}/estop", headers=h)
    assert r.status_code == 200 and r.json()["fes"]["state"] == "stopped"
    # before, the stop failed ("the live session process has ended") and the session hung on
    out = client.post(f"{API}/live/sessions/{sid}/stop", headers=h)
    assert out.status_code == 200, out.text
    assert out.json()["state"] == "interrupted" and out.json()["recording_id"] is not None
    # its trials keep their power sums and stimulated counts from the last status: before,
    # they were rebuilt without them, and the FES trial's tracker figure was lost
    (att,) = out.json()["attenuation"]
    assert att["trial_index"] == 2 and att["baseline_trial_index"] == 1
    assert att["power_pct"] is not None and att["spectral_pct"] is not None, att
    assert not [n for n in att["notes"] if "baseline" in n], att["notes"]
    assert client.get(f"{API}/live/sessions", headers=h).json() == []
    stored = client.get(f"{API}/sessions/{sid}", headers=h).json()
    assert stored["status"] == "interrupted" and "died" in stored["summary"]["error"]
    base, t = client.get(f"{API}/trials", params={"session_id": sid}, headers=h).json()["items"]
    assert base["end_s"] == t["start_s"]  # 6.6 and 6.61 before: the time was read twice
    assert t["recording_id"] == out.json()["recording_id"] and t["end_s"] >= 12.0
    # the stimulation log, from its journal (before, it died with the process)
    events = client.get(
        f"{API}/sessions/{sid}/stimulation-events", params={"limit": 500}, headers=h
    ).json()["items"]
    kinds = {e["kind"] for e in events}
    assert {"arm", "update"} <= kinds, kinds
    assert any(e["current_ma"] > 0 for e in events if e["kind"] == "update")


def test_a_session_process_that_never_stimulated_is_not_said_unconfirmed(
    client: TestClient, clinician: Actor
) -> None:
    # its stimulator's stop cannot have gone unconfirmed: it never armed. Before, every dead
    # process said stop_confirmed false, and the dashboard told the clinician to remove the
    # electrodes of a session that never stimulated
    h = clinician.headers
    pid = client.post(f"{API}/patients", json={"code": "DEAD-2"}, headers=h).json()["id"]
    r = client.post(f"{API}/live/sessions", json={"patient_id": pid, "fes": FAST_FES}, headers=h)
    sid = r.json()["session_id"]
    st = _wait(client, sid, clinician, lambda s: s["tracking"], 30)
    assert st["fes"]["state"] == "disarmed"
    os.kill(st["process"]["pid"], signal.SIGKILL)
    st = _wait(client, sid, clinician, lambda s: not s["process"]["alive"], 10)
    assert st["state"] == "failed" and st["fes"]["state"] == "stopped"
    assert st["fes"]["stop_confirmed"] is True
    assert client.post(f"{API}/live/sessions/{sid}/stop", headers=h).status_code == 200
