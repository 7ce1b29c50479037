"""A whole closed-loop live session through the REST API and the WebSocket, on the virtual
patient and the emulated stimulator (real ptys, real pyserial, the EKF)."""

import os
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import pytest

from tests.api.conftest import Actor, TestClient, make_settings
from tremorlab.api.app import create_app
from tremorlab.scheduling import probe_realtime
from tremorlab.store import Store

API = "/api/v1"
FAST_FES = {
    "current_ma": [20, 20],
    "pw_min_us": [100, 100],
    "pw_max_us": [300, 300],
    "settle_s": 0.5,
    "baseline_s": 1.0,
    "hold_s": 0.5,
}


def _wait(
    client: TestClient, sid: int, actor: Actor, cond: Any, timeout_s: float
) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        st: dict[str, Any] = client.get(f"{API}/live/sessions/{sid}", headers=actor.headers).json()
        if cond(st):
            return st
        assert time.monotonic() < deadline, st
        time.sleep(0.1)


def _realtime_threads(pid: int) -> list[int]:
    """The SCHED_FIFO priorities of a process's threads, sorted (from /proc: fields 40-41)."""
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except FileNotFoundError:  # the thread ended meanwhile
            continue
        rt_priority, policy = int(fields[37]), int(fields[38])
        if policy & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO:
            out.append(rt_priority)
    return sorted(out)


def stimulating_session(client: TestClient, actor: Actor) -> int:
    """A virtual-patient session with FES, enabled and stimulating (the emulated stimulator);
    its id."""
    body = {
        "patient_id": _patient(client, actor),
        "source": {"kind": "virtual", "rate_hz": 100},
        "fes": FAST_FES,
    }
    sid: int = client.post(f"{API}/live/sessions", json=body, headers=actor.headers).json()[
        "session_id"
    ]
    _wait(client, sid, actor, lambda s: s["tracking"], 20)
    assert (
        client.post(f"{API}/live/sessions/{sid}/fes/enable", headers=actor.headers).status_code
        == 200
    )
    _wait(client, sid, actor, lambda s: s["fes"]["controller"] == "stimulating", 20)
    return sid


def _patient(client: TestClient, actor: Actor) -> int:
    r = client.post(
        f"{API}/patients",
        json={"code": "LIVE-01", "body_mass_kg": 70, "height_m": 1.7},
        headers=actor.headers,
    )
    assert r.status_code == 201, r.text
    pid: int = r.json()["id"]
    return pid


def _virtual_session(client: TestClient, actor: Actor) -> int:
    """A new patient's live session of the virtual patient at 100 Hz, without FES: its id."""
    r = client.post(
        f"{API}/live/sessions",
        json={"patient_id": _patient(client, actor), "source": {"kind": "virtual", "rate_hz": 100}},
        headers=actor.headers,
    )
    assert r.status_code == 201, r.text
    sid: int = r.json()["session_id"]
    return sid


def test_closed_loop_session_end_to_end(
    client: TestClient, clinician: Actor, viewer: Actor
) -> None:
    pid = _patient(client, clinician)
    r = client.post(
        f"{API}/live/sessions",
        json={
            "patient_id": pid,
            "source": {"kind": "virtual", "rate_hz": 100, "tremor_hz": 5.0},
            "fes": FAST_FES,
        },
        headers=clinician.headers,
    )
    assert r.status_code == 201, r.text
    sid = r.json()["session_id"]
    assert client.get(f"{API}/sessions/{sid}", headers=viewer.headers).json()["status"] == "live"

    with client.websocket_connect(f"{API}/live/{sid}/stream?token={viewer.token}") as ws:
        hello = ws.receive_json()
        assert hello["type"] == "hello" and hello["session_id"] == sid and hello["fs_hz"] == 100
        first = ws.receive_json()
        while first["type"] != "update":
            first = ws.receive_json()
        assert first["channel"]["unit"] == "rad/s"
        # the session runs in its own process, which cannot count the server's viewers: its
        # updates say null (they said 0 with this viewer watching), the REST status the number
        assert first["counters"]["viewers"] is None
        st = client.get(f"{API}/live/sessions/{sid}", headers=viewer.headers).json()
        assert st["counters"]["viewers"] == 1

    st = _wait(client, sid, clinician, lambda s: s["tracking"], 10)
    if probe_realtime(11).startswith("SCHED_FIFO"):  # the default priority is permitted here
        assert st["scheduling"] == {"reader": "SCHED_FIFO 10", "stop_paths": "SCHED_FIFO 11"}
        # in the session's process: the reader at 10; the e-stop thread, the safety monitor
        # and the stimulator driver's ack reader at 11; every other thread normal (no stop
        # listener here, so no stop socket's thread: tests/api/test_stop_listener.py)
        assert _realtime_threads(st["process"]["pid"]) == [10, 11, 11, 11]
    assert (
        client.post(f"{API}/live/sessions/{sid}/record", headers=clinician.headers).status_code
        == 200
    )
    trial = {"task": "postural", "side": "right", "condition": "baseline"}
    assert (
        client.post(
            f"{API}/live/sessions/{sid}/trials", json=trial, headers=clinician.headers
        ).status_code
        == 200
    )
    _wait(client, sid, clinician, lambda s: s["recording"]["duration_s"] >= 8.0, 20)
    r = client.post(
        f"{API}/live/sessions/{sid}/trials",
        json={**trial, "condition": "fes"},
        headers=clinician.headers,
    )
    assert r.status_code == 200 and r.json()["trial"]["index"] == 2
    r = client.post(f"{API}/live/sessions/{sid}/fes/enable", headers=clinician.headers)
    assert r.status_code == 200, r.text
    on = _wait(client, sid, clinician, lambda s: s["fes"]["controller"] == "stimulating", 15)
    # 8 s of stimulation in the FES trial, however long the controller took to start (on a
    # loaded machine the pipeline lags, and an absolute end left some runs 1 s of it)
    on_s = on["recording"]["duration_s"]
    _wait(client, sid, clinician, lambda s: s["recording"]["duration_s"] >= on_s + 8.0, 30)

    # a viewer may not change the session, but may stop the stimulation
    assert (
        client.post(f"{API}/live/sessions/{sid}/record", headers=viewer.headers).status_code == 403
    )
    r = client.post(f"{API}/live/sessions/{sid}/estop", headers=viewer.headers)
    assert r.status_code == 200 and r.json()["fes"]["state"] == "estopped"

    r = client.post(f"{API}/live/sessions/{sid}/stop", headers=clinician.headers)
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["state"] == "completed" and out["recording_id"]
    assert [rep["trial_index"] for rep in out["reports"]] == [1, 2]
    (att,) = out["attenuation"]
    assert att["trial_index"] == 2 and att["baseline_trial_index"] == 1
    # no stimulation in the baseline trial; the FES trial began before FES was enabled
    assert not [n for n in att["notes"] if "baseline" in n], att["notes"]
    # the virtual wrist's impedance model (B_a = 0.05) lets co-contraction damp the tremor
    assert att["power_pct"] > 10 and att["spectral_pct"] > 10

    stored = client.get(f"{API}/sessions/{sid}", headers=viewer.headers).json()
    assert (
        stored["status"] == "completed" and stored["summary"]["attenuation"][0]["trial_index"] == 2
    )
    rec = client.get(f"{API}/recordings/{out['recording_id']}", headers=viewer.headers).json()
    assert rec["source"] == "live" and rec["session_id"] == sid
    trials = client.get(f"{API}/trials", params={"session_id": sid}, headers=viewer.headers).json()
    assert [t["condition"] for t in trials["items"]] == ["baseline", "fes"]
    assert all(t["recording_id"] == out["recording_id"] and t["end_s"] for t in trials["items"])
    events = client.get(
        f"{API}/sessions/{sid}/stimulation-events", params={"limit": 500}, headers=viewer.headers
    ).json()
    assert events["total"] <= 500
    kinds = {e["kind"] for e in events["items"]}
    assert {"arm", "update", "estop"} <= kinds
    assert max(e["pulse_width_us"] for e in events["items"]) <= 300
    assert max(e["current_ma"] for e in events["items"]) <= 20
    # each change's UTC instant, within the session's (it was null), and the frequency the
    # device gives for 30 Hz: a 33.5 ms period (it said 30, the one asked for)
    at = [datetime.fromisoformat(e["at"]) for e in events["items"]]
    begun, ended = (datetime.fromisoformat(stored[k]) for k in ("started_at", "ended_at"))
    assert begun <= min(at) and max(at) <= ended, (begun, at[0], at[-1], ended)
    assert {e["frequency_hz"] for e in events["items"]} == {1000 / 33.5}
    # placed in the recording (docs/live.md): FES was enabled just after the FES trial began
    # (8.18 against 8.17 s in one run; the trial's time counts samples, `at` the wall clock:
    # 0.5 s of slack for a loaded machine's lag; time_s counts from the session's start instead)
    t_arm = min(datetime.fromisoformat(e["at"]) for e in events["items"] if e["kind"] == "arm")
    arm_s = (t_arm - datetime.fromisoformat(rec["start_time"])).total_seconds()
    fes_trial = trials["items"][1]
    assert fes_trial["start_s"] - 0.5 < arm_s < fes_trial["start_s"] + 0.5, (arm_s, fes_trial)
    report = client.get(f"{API}/reports/{out['reports'][0]['report_id']}", headers=viewer.headers)
    assert report.json()["result"]["dominant"]["peak_frequency_hz"] == pytest.approx(5.0, abs=0.8)
    assert client.get(f"{API}/live/sessions/{sid}", headers=viewer.headers).status_code == 404


def test_stream_needs_credentials_and_a_running_session(
    client: TestClient, clinician: Actor
) -> None:
    from starlette.websockets import WebSocketDisconnect

    with client.websocket_connect(f"{API}/live/1/stream") as ws:
        msg = ws.receive_json()  # the sentence first, then the close (1008): a browser sees both
        assert msg == {
            "type": "error",
            "message": "sign in (or give an API token as ?token=) to watch a live session",
        }
        with pytest.raises(WebSocketDisconnect) as err:
            ws.receive_json()
        assert err.value.code == 1008 and err.value.reason == msg["message"]
    with client.websocket_connect(f"{API}/live/999/stream?token={clinician.token}") as ws:
        msg = ws.receive_json()
        assert msg["type"] == "error" and "no running live session 999" in msg["message"]
        with pytest.raises(WebSocketDisconnect) as err:  # the same sentence as the close reason
            ws.receive_json()
        assert err.value.code == 1008 and err.value.reason == msg["message"]


def test_bad_starts_change_nothing(client: TestClient, clinician: Actor, admin: Actor) -> None:
    pid = _patient(client, clinician)
    r = client.post(
        f"{API}/live/sessions",
        json={"patient_id": pid, "source": {"kind": "serial", "port": "/dev/nonexistent"}},
        headers=clinician.headers,
    )
    assert r.status_code == 400
    assert r.json()["detail"].startswith("the IMU port /dev/nonexistent does not exist")
    r = client.post(f"{API}/live/sessions", json={"patient_id": 999}, headers=clinician.headers)
    assert r.status_code == 404
    r = client.post(
        f"{API}/live/sessions",
        json={"patient_id": pid, "source": {"kind": "virtual", "rate_hz": 5000}},
        headers=clinician.headers,
    )
    assert r.status_code == 422
    assert client.get(f"{API}/sessions", headers=clinician.headers).json()["total"] == 0
    # the start that failed at its port had made its session's row: the trail says it went, why
    trail = client.get(f"{API}/audit?entity=session", headers=admin.headers)
    events = trail.json()["items"]  # newest first
    assert [e["action"] for e in events] == ["delete", "create"]
    assert events[0]["entity_id"] == events[1]["entity_id"]
    assert "did not start: the IMU port /dev/nonexistent does not exist" in str(events[0]["detail"])


def test_sessions_as_threads_of_the_server_do_not_run_real_time(
    store: Store, clinician: Actor
) -> None:
    # an e-stop reaches a threaded session on one of the server's ordinary threads: its reader
    # must not outrank it
    app = create_app(make_settings(store, live_isolation="thread"), store=store)
    with TestClient(app) as client:
        sid = _virtual_session(client, clinician)
        try:
            st = _wait(client, sid, clinician, lambda s: s["source"]["state"] == "streaming", 10)
            off = "normal (real-time priority off)"
            assert st["scheduling"] == {"reader": off, "stop_paths": off}
        finally:
            client.post(f"{API}/live/sessions/{sid}/stop", headers=clinician.headers)


def test_an_attenuation_figure_says_what_contaminates_it() -> None:
    from tremorlab.api.live import _attenuation
    from tremorlab.live.session import TrialMark

    def trial(index: int, condition: str, n: int, stimulated: int) -> TrialMark:
        return TrialMark(
            index,
            "postural",
            None,
            condition,
            10.0 * index,
            10.0 * index + 9.0,
            power_sum=0.01 * n,
            power_n=n,
            stimulated_n=stimulated,
        )

    clean = _attenuation((trial(1, "baseline", 500, 0), trial(2, "fes", 500, 500)), {})
    assert clean[0]["notes"] == []
    # stimulation left on in the baseline (FES armed before it), an e-stop halfway through
    (row,) = _attenuation((trial(1, "baseline", 500, 100), trial(2, "fes", 500, 250)), {})
    assert row["notes"] == [
        "stimulation was on for 20 % of baseline trial 1",
        "stimulation was on for only 50 % of trial 2",
    ]


def test_the_sites_ceilings_hold_in_a_live_session(store: Store, clinician: Actor) -> None:
    # TREMORLAB_FES_MAX_CURRENT_MA and _CHARGE_PER_PHASE_UC: a patient above them is refused
    # before anything is stored or opened; under them, the session process's safety layer caps
    # every pulse (20 mA × 300 µs would be 6 µC)
    settings = make_settings(
        store, fes_max_current_ma=19.0, fes_max_charge_per_phase_uc=4.0, fes_max_frequency_hz=45.0
    )
    with TestClient(create_app(settings, store=store)) as client:
        pid = _patient(client, clinician)
        start = {"patient_id": pid, "source": {"kind": "virtual", "rate_hz": 100}}
        r = client.post(
            f"{API}/live/sessions", json={**start, "fes": FAST_FES}, headers=clinician.headers
        )
        assert r.status_code == 422
        assert r.json()["detail"] == (
            "channel 1: 20 mA is above this site's ceiling of 19 mA (TREMORLAB_FES_MAX_CURRENT_MA)"
        )
        # 4 µC allows 210 µs at 19 mA, no longer than a shortest comfortable pulse of 250 µs
        slow = {**FAST_FES, "current_ma": [19, 19], "pw_min_us": [250, 100]}
        r = client.post(
            f"{API}/live/sessions", json={**start, "fes": slow}, headers=clinician.headers
        )
        assert r.status_code == 422
        assert r.json()["detail"].endswith(
            "no longer than the shortest comfortable one (250 µs) "
            "(TREMORLAB_FES_MAX_CHARGE_PER_PHASE_UC)"
        )
        # TREMORLAB_FES_MAX_FREQUENCY_HZ: on the frequency asked, and, in the session process's
        # safety layer, on the one the stimulator gives for it (45 Hz is 45.45 Hz on the
        # RehaStim 2's grid); neither start leaves a session or a file behind
        under = {**FAST_FES, "current_ma": [19, 19]}
        for frequency_hz, detail in (
            (50, "a stimulation frequency of 50 Hz is above this site's ceiling of 45 Hz"),
            (45, "the stimulator gives 45.4545 Hz for the 45 Hz asked, above this site's ceiling"),
        ):
            r = client.post(
                f"{API}/live/sessions",
                json={**start, "fes": {**under, "frequency_hz": frequency_hz}},
                headers=clinician.headers,
            )
            assert r.status_code == 422, r.text
            assert r.json()["detail"].startswith(detail), r.json()["detail"]
            assert r.json()["detail"].endswith(" (TREMORLAB_FES_MAX_FREQUENCY_HZ)")
        assert client.get(f"{API}/sessions", headers=clinician.headers).json()["total"] == 0
        assert not any(store.recordings_dir.rglob("*")), list(store.recordings_dir.rglob("*"))
        fes = {**FAST_FES, "current_ma": [19, 19]}
        r = client.post(
            f"{API}/live/sessions", json={**start, "fes": fes}, headers=clinician.headers
        )
        assert r.status_code == 201, r.text
        sid = r.json()["session_id"]
        try:
            st = _wait(client, sid, clinician, lambda s: s["tracking"], 10)
            # the patient under the ceilings: its ranges, and the controller's ceiling such that
            # the extensor (u_e = 2.79 u_f) stays at or below 0.55 of its range, 210 µs = 4 µC
            assert [m["pw_max_us"] for m in st["fes"]["limits"]] == [300.0, 300.0]
            assert st["fes"]["u_ceiling"] == pytest.approx(0.55)
            assert st["fes"]["site_limits"] == {
                "max_current_ma": 19.0,
                "max_charge_per_phase_uc": 4.0,
                "max_frequency_hz": 45.0,
            }
            r = client.post(f"{API}/live/sessions/{sid}/fes/enable", headers=clinician.headers)
            assert r.status_code == 200, r.text
            _wait(client, sid, clinician, lambda s: s["fes"]["controller"] == "stimulating", 15)
            time.sleep(3.0)
        finally:
            client.post(f"{API}/live/sessions/{sid}/stop", headers=clinician.headers)
        events = client.get(
            f"{API}/sessions/{sid}/stimulation-events",
            params={"limit": 500},
            headers=clinician.headers,
        ).json()["items"]
        on = [e for e in events if e["current_ma"] > 0]
        assert max(e["charge_uc"] for e in on) <= 4.0
        # and the flexor at eq. 7's share of it, u_f = 0.55 / 2.79: 139 µs
        assert max(e["pulse_width_us"] for e in on if e["channel"] == "1") <= 140.0
        assert max(e["pulse_width_us"] for e in on) == 210.0  # 4 µC / 19 mA, to the device's µs


def test_the_stimulation_frequency_is_asked_for_and_the_log_says_what_the_device_gives(
    client: TestClient, clinician: Actor
) -> None:
    # before, every API session stimulated at 30 Hz (FesIn had no frequency) and its log said
    # 30 Hz, where the device's 0.5 ms period grid gives 29.85
    pid = _patient(client, clinician)
    start = {"patient_id": pid, "source": {"kind": "virtual", "rate_hz": 100}}
    for bad in (5, 150, "fast"):
        r = client.post(
            f"{API}/live/sessions",
            json={**start, "fes": {**FAST_FES, "frequency_hz": bad}},
            headers=clinician.headers,
        )
        assert r.status_code == 422 and "frequency_hz" in r.text, r.text
    assert client.get(f"{API}/sessions", headers=clinician.headers).json()["total"] == 0
    r = client.post(
        f"{API}/live/sessions",
        json={**start, "fes": {**FAST_FES, "frequency_hz": 33}},
        headers=clinician.headers,
    )
    assert r.status_code == 201, r.text
    sid = r.json()["session_id"]
    try:
        st = _wait(client, sid, clinician, lambda s: s["tracking"], 10)
        # 33 Hz is a 30.30 ms period; the RehaStim 2 gives 30.5 ms (code 59): 32.79 Hz
        assert st["fes"]["frequency_hz"] == 33.0
        assert st["fes"]["delivered_frequency_hz"] == pytest.approx(32.787, abs=1e-3)
        r = client.post(f"{API}/live/sessions/{sid}/fes/enable", headers=clinician.headers)
        assert r.status_code == 200, r.text
        _wait(client, sid, clinician, lambda s: (s.get("emulator") or {}).get("active"), 15)
    finally:
        client.post(f"{API}/live/sessions/{sid}/stop", headers=clinician.headers)
    events = client.get(
        f"{API}/sessions/{sid}/stimulation-events", params={"limit": 500}, headers=clinician.headers
    ).json()["items"]
    assert events and {e["frequency_hz"] for e in events} == {1000 / 30.5}


def test_a_device_at_another_rate_is_noted_in_the_stored_session(
    store: Store, clinician: Actor
) -> None:
    # the virtual IMU's clock made to run at 200 samples a second in a 100 Hz session: the
    # status says so while it runs, and the stored session's notes keep it (every figure of its
    # reports is off by the same factor)
    app = create_app(make_settings(store, live_isolation="thread"), store=store)
    with TestClient(app) as client:
        start = {"patient_id": _patient(client, clinician), "source": {"kind": "virtual"}}
        r = client.post(f"{API}/live/sessions", json=start, headers=clinician.headers)
        assert r.status_code == 201, r.text
        sid = r.json()["session_id"]
        session = app.state.live._running[sid].session
        streamer = session._sources.streamer
        original = streamer._frame
        streamer._frame = lambda s: original(s)._replace(device_time_s=s.index / 200)
        # measured from the first frame on the new clock: a loaded machine had streamed some
        # at 100 Hz before, and the warning read 200.2 Hz (as tests/live's twin once did)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            pipe = session._pipeline
            last = pipe._clock_last if pipe is not None else None
            if last is not None and last[1] == last[0] / 200:
                break
            time.sleep(0.02)
        else:
            raise AssertionError("no frame on the device's new clock in 10 s")
        pipe._clock_from = None
        st = _wait(client, sid, clinician, lambda s: s["source"]["rate_warning"], 30)
        warning = st["source"]["rate_warning"]
        assert warning.startswith("The IMU's own clock gives 200 Hz, not the 100 Hz"), warning
        out = client.post(f"{API}/live/sessions/{sid}/stop", headers=clinician.headers).json()
        assert warning in out["notes"]
        stored = client.get(f"{API}/sessions/{sid}", headers=clinician.headers).json()
        assert warning in stored["summary"]["notes"]


def test_a_close_reason_fits_its_123_bytes_at_a_characters_end() -> None:
    from tremorlab.api.routes.live import _close_reason

    assert _close_reason("no running live session 999") == "no running live session 999"
    long = "é" * 100  # 200 bytes of UTF-8
    cut = _close_reason(long)
    assert len(cut.encode()) <= 123 and cut == "é" * 61


def test_a_recording_without_a_sample_leaves_no_file(store: Store, clinician: Actor) -> None:
    # a serial IMU that sends nothing: recording is asked for, no frame comes. Before, the stop
    # said the recording could not be stored and left the empty file in recordings/live/, on
    # no record, through a cascade delete of its session
    import pty

    master, slave = pty.openpty()
    try:
        app = create_app(make_settings(store, live_isolation="thread"), store=store)
        with TestClient(app) as client:
            source = {"kind": "serial", "port": os.ttyname(slave), "protocol": "tlb"}
            r = client.post(
                f"{API}/live/sessions",
                json={"patient_id": _patient(client, clinician), "source": source},
                headers=clinician.headers,
            )
            assert r.status_code == 201, r.text
            sid = r.json()["session_id"]
            r = client.post(f"{API}/live/sessions/{sid}/record", headers=clinician.headers)
            assert r.status_code == 200, r.text
            path = Path(r.json()["recording"]["path"])
            assert path.exists()
            out = client.post(f"{API}/live/sessions/{sid}/stop", headers=clinician.headers)
            body = out.json()
            assert body["recording_id"] is None
            assert any(n.startswith("No samples were recorded") for n in body["notes"]), body
            assert not path.exists()
    finally:
        os.close(master)
        os.close(slave)


def test_a_stream_whose_hello_fails_keeps_no_viewer(
    app: Any, client: TestClient, clinician: Actor
) -> None:
    # the session's status failing after the viewer subscribed (a session ending meanwhile, or
    # a status that raised): the viewer was kept, counted, with updates queued for nobody
    from starlette.websockets import WebSocketDisconnect

    from tremorlab.store.errors import NotFoundError

    h = clinician.headers
    start = {"patient_id": _patient(client, clinician), "source": {"kind": "virtual"}}
    sid = client.post(f"{API}/live/sessions", json=start, headers=h).json()["session_id"]
    manager = app.state.live
    hub = manager._running[sid].hub
    try:

        def gone(session_id: int) -> dict[str, Any]:
            raise NotFoundError(f"there is no running live session {session_id}")

        manager.status = gone
        with client.websocket_connect(f"{API}/live/{sid}/stream?token={clinician.token}") as ws:
            assert ws.receive_json()["type"] == "error"
            with pytest.raises(WebSocketDisconnect):
                ws.receive_json()
        del manager.status  # the class's own again
        assert hub.viewers == 0
    finally:
        client.post(f"{API}/live/sessions/{sid}/stop", headers=h)


def test_a_stream_ends_when_its_token_is_revoked(
    client: TestClient, clinician: Actor, viewer: Actor, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The credential was checked once, at the connect: a revoked token's viewer (a user
    deactivated, a sign-in ended) went on receiving updates until the session ended."""
    from starlette.websockets import WebSocketDisconnect

    from tremorlab.api.routes import live as live_routes

    monkeypatch.setattr(live_routes, "STREAM_RECHECK_S", 0.3)
    sid = _virtual_session(client, clinician)
    try:
        with client.websocket_connect(f"{API}/live/{sid}/stream?token={viewer.token}") as ws:
            assert ws.receive_json()["type"] == "hello"
            mine = client.get(f"{API}/tokens", headers=viewer.headers).json()["items"]
            assert (
                client.delete(f"{API}/tokens/{mine[0]['id']}", headers=viewer.headers).status_code
                == 200
            )
            deadline = time.monotonic() + 20
            with pytest.raises(WebSocketDisconnect) as err:
                while time.monotonic() < deadline:
                    msg = ws.receive_json()
                    if msg["type"] == "error":
                        assert "token" in msg["message"], msg
            assert err.value.code == 1008
    finally:
        client.post(f"{API}/live/sessions/{sid}/stop", headers=clinician.headers)


def test_the_shutdown_waits_for_a_stop_being_stored(
    store: Store, clinician: Actor, monkeypatch: pytest.MonkeyPatch
) -> None:
    """uvicorn cuts requests off 5 s into a shutdown (a stalled upload must not hold it): a
    clinician's stop then still storing its session was cut off too, and the session, left
    'live' without its recording, came back 'interrupted'. The shutdown waits for it."""
    import threading

    from tremorlab.api.live import LiveManager
    from tremorlab.store import sessions as store_sessions

    slow = threading.Event()
    persist = LiveManager._persist

    def slow_persist(self: LiveManager, *args: Any) -> Any:
        slow.set()
        time.sleep(1.5)  # a long session's reports
        return persist(self, *args)

    monkeypatch.setattr(LiveManager, "_persist", slow_persist)
    app = create_app(make_settings(store), store=store)
    with TestClient(app) as client:
        sid = _virtual_session(client, clinician)
        manager = app.state.live
        stopping = threading.Thread(target=manager.stop, args=(sid,), kwargs={"actor_id": None})
        stopping.start()
        assert slow.wait(30)
    # the lifespan has ended (the server's shutdown): the stop had finished storing (its
    # thread then only returns: joined for a moment, not for the storing)
    with store.session() as db:
        assert store_sessions.get_session(db, sid).status.value == "completed"
    stopping.join(5)
    assert not stopping.is_alive()


@pytest.mark.parametrize("isolation", ["thread", "process"])
def test_a_disable_then_stop_and_save_is_no_fault(
    store: Store, clinician: Actor, isolation: str
) -> None:
    # "Disable FES", then "Stop and save": the stop's answer, which the live page shows, keeps
    # the clinician's request (before, the session's end made it a fault, shown in red)
    app = create_app(make_settings(store, live_isolation=isolation), store=store)
    with TestClient(app) as client:
        sid = stimulating_session(client, clinician)
        r = client.post(f"{API}/live/sessions/{sid}/fes/disable", headers=clinician.headers)
        assert r.status_code == 200, r.text
        assert r.json()["fes"]["stop_requested"] is True
        out = client.post(f"{API}/live/sessions/{sid}/stop", headers=clinician.headers).json()
        fes = out["fes"]
        assert fes["state"] == "stopped" and fes["stop_requested"] is True, fes
        assert fes["stop_reason"].startswith("FES disabled by the clinician; then "), fes
