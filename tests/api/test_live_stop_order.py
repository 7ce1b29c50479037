"""Stimulation ends before anything waits for the database, and as soon as the server is told
to stop: a stop request, the server's shutdown, SIGTERM to a real server."""

import signal
from pathlib import Path
from typing import Any

import httpx
import pytest
import sqlalchemy.exc

from tests.api.conftest import Actor, TestClient, make_settings
from tests.api.test_live_api import API, FAST_FES, _wait
from tests.server import Server, make_user_token, start_stimulating_session
from tests.store.samples import sine_csv
from tremorlab.api import live as api_live
from tremorlab.api.app import create_app
from tremorlab.store import Store, Task, patients, recordings, sessions


def _stimulating_session(client: TestClient, clinician: Actor, code: str) -> int:
    """A virtual-patient FES session, recording, a trial open, stimulating; its id."""
    sid = _fes_session(client, clinician, code)
    _stimulate(client, clinician, sid)
    return sid


def _fes_session(client: TestClient, clinician: Actor, code: str) -> int:
    """A new patient and a virtual-patient FES session just started; its id."""
    h = clinician.headers
    r = client.post(f"{API}/patients", json={"code": code}, headers=h)
    assert r.status_code == 201, r.text
    r = client.post(
        f"{API}/live/sessions", json={"patient_id": r.json()["id"], "fes": FAST_FES}, headers=h
    )
    assert r.status_code == 201, r.text
    sid: int = r.json()["session_id"]
    return sid


def _stimulate(client: TestClient, clinician: Actor, sid: int) -> None:
    """Session ``sid`` recording, a trial open, stimulating."""
    h = clinician.headers
    _wait(client, sid, clinician, lambda s: s["tracking"], 15)
    assert client.post(f"{API}/live/sessions/{sid}/record", headers=h).status_code == 200
    r = client.post(f"{API}/live/sessions/{sid}/trials", json={"condition": "fes"}, headers=h)
    assert r.status_code == 200, r.text
    assert client.post(f"{API}/live/sessions/{sid}/fes/enable", headers=h).status_code == 200
    _wait(client, sid, clinician, lambda s: (s.get("emulator") or {}).get("active"), 30)


def _last_stop_reason(client: TestClient, actor: Actor, sid: int) -> str:
    """Why the stimulation last switched on stopped: the first stop after the last arm."""
    found: list[dict[str, Any]] = []
    while True:  # every page
        page = client.get(
            f"{API}/sessions/{sid}/stimulation-events",
            params={"limit": 500, "offset": len(found)},
            headers=actor.headers,
        ).json()
        found += page["items"]
        if len(found) >= page["total"] or not page["items"]:
            break
    arms = [k for k, e in enumerate(found) if e["kind"] == "arm"]
    assert arms, found
    stops = [e["reason"] for e in found[arms[-1] :] if e["kind"] in ("stop", "estop")]
    assert stops, found
    return str(stops[0])


def test_a_stop_ends_stimulation_before_it_touches_the_database(
    client: TestClient, clinician: Actor, monkeypatch: pytest.MonkeyPatch
) -> None:
    sid = _stimulating_session(client, clinician, "ORDER-1")
    session = client.app.state.live.get(sid)  # type: ignore[attr-defined]
    alive_at_first_write: list[bool] = []

    def update_trial(*_args: Any, **_kwargs: Any) -> Any:  # a database that is down or locked
        alive_at_first_write.append(session._alive())
        raise sqlalchemy.exc.OperationalError("UPDATE trials", {}, Exception("database is down"))

    monkeypatch.setattr(api_live.store_sessions, "update_trial", update_trial)
    r = client.post(f"{API}/live/sessions/{sid}/stop", headers=clinician.headers)
    # the database failed the stop's storing; before, it failed the stop itself (trial end
    # first), and the session went on stimulating
    assert r.status_code == 503
    assert r.json()["detail"].startswith("the session was stopped and its stimulation is off")
    # the session's process (stimulation off, the stimulator's port closed) had ended
    assert alive_at_first_write == [False]
    assert client.get(f"{API}/live/sessions/{sid}", headers=clinician.headers).status_code == 404


def test_at_shutdown_every_session_stops_stimulating_before_any_is_stopped(
    store: Store, clinician: Actor
) -> None:
    app = create_app(make_settings(store), store=store)
    with TestClient(app) as client:
        # both started, then both brought to stimulation (the second's axis is chosen while
        # the first is brought to stimulation, not after)
        sids = [_fes_session(client, clinician, f"ORDER-{k}") for k in (2, 3)]
        for sid in sids:
            _stimulate(client, clinician, sid)
        for sid in sids:  # on a loaded machine a session may have stopped for stale data
            st = client.get(f"{API}/live/sessions/{sid}", headers=clinician.headers).json()
            if not st["emulator"]["active"]:
                client.post(f"{API}/live/sessions/{sid}/fes/enable", headers=clinician.headers)
                _wait(client, sid, clinician, lambda s: s["emulator"]["active"], 30)
    # the lifespan's end: every session's stimulation stopped at once, then each session
    with TestClient(create_app(make_settings(store), store=store)) as client:
        reasons = [_last_stop_reason(client, clinician, sid) for sid in sids]
    assert reasons == ["the server is shutting down"] * 2


def test_sigterm_ends_a_real_servers_stimulation_and_stores_the_session(tmp_path: Path) -> None:
    data = tmp_path / "data"
    data.mkdir()
    headers = {"Authorization": f"Bearer {make_user_token(data)}"}
    server = Server(data).start()
    assert server.proc is not None
    try:
        with httpx.Client(base_url=server.base, headers=headers, timeout=60) as c:
            sid = start_stimulating_session(c, "TERM-1", FAST_FES)
        server.proc.send_signal(signal.SIGTERM)
        assert server.proc.wait(timeout=60) == -signal.SIGTERM
    finally:
        server.stop()
    with Server(data) as again, httpx.Client(base_url=again.base, headers=headers) as c:
        assert c.get(f"{API}/sessions/{sid}").json()["status"] == "completed"
        events = c.get(f"{API}/sessions/{sid}/stimulation-events", params={"limit": 500}).json()
        stops = [e for e in events["items"] if e["kind"] in ("stop", "estop")]
        assert stops and stops[0]["reason"] == "the server is shutting down", stops


def test_the_shutdown_stop_is_for_good(client: TestClient, clinician: Actor) -> None:
    # uvicorn waits for open requests before the lifespan's end: an FES enable among them
    # armed the stimulator again after the shutdown's stop
    sid = _stimulating_session(client, clinician, "ORDER-4")
    client.app.state.live.stop_all_stimulation("the server is shutting down")  # type: ignore[attr-defined]
    _wait(client, sid, clinician, lambda s: not s["emulator"]["active"], 5)
    r = client.post(f"{API}/live/sessions/{sid}/fes/enable", headers=clinician.headers)
    assert r.status_code >= 400 and "the server is shutting down" in r.json()["detail"], r.text
    assert not client.get(f"{API}/live/sessions/{sid}", headers=clinician.headers).json()[
        "emulator"
    ]["active"]


def test_a_trial_whose_stored_end_failed_keeps_its_own_end(
    store: Store, clinician: Actor, monkeypatch: pytest.MonkeyPatch
) -> None:
    # ending a trial closes it in the session at once; its stored end may fail (the database
    # down). The next trial then must not write its own start as that trial's end (the trial
    # had ended earlier): the stop stores the end the session marked
    h = clinician.headers
    with TestClient(
        create_app(make_settings(store), store=store), raise_server_exceptions=False
    ) as client:
        r = client.post(f"{API}/patients", json={"code": "TRIAL-END"}, headers=h)
        sid = client.post(
            f"{API}/live/sessions",
            json={"patient_id": r.json()["id"], "source": {"kind": "virtual", "rate_hz": 100}},
            headers=h,
        ).json()["session_id"]
        _wait(client, sid, clinician, lambda s: s["tracking"], 15)
        assert client.post(f"{API}/live/sessions/{sid}/record", headers=h).status_code == 200
        r = client.post(f"{API}/live/sessions/{sid}/trials", json={"condition": "one"}, headers=h)
        assert r.status_code == 200, r.text
        _wait(client, sid, clinician, lambda s: s["recording"]["duration_s"] >= 1.0, 15)
        real_update = api_live.store_sessions.update_trial

        def update_trial(*_args: Any, **_kwargs: Any) -> Any:  # the database is down
            raise sqlalchemy.exc.OperationalError("UPDATE trials", {}, Exception("database down"))

        monkeypatch.setattr(api_live.store_sessions, "update_trial", update_trial)
        r = client.post(f"{API}/live/sessions/{sid}/trials/end", headers=h)
        assert r.status_code >= 500
        monkeypatch.setattr(api_live.store_sessions, "update_trial", real_update)
        st = client.get(f"{API}/live/sessions/{sid}", headers=h).json()
        (one,) = st["trials"]
        assert st["trial"] is None and one["end_s"] is not None  # ended in the session
        # 1.5 s after trial one's end, as the session marked it (an absolute 2.5 s had room
        # for only 0.5 s of a loaded machine's lateness in the end's marking and this look)
        _wait(
            client,
            sid,
            clinician,
            lambda s: s["recording"]["duration_s"] >= one["end_s"] + 1.5,
            15,
        )
        r = client.post(f"{API}/live/sessions/{sid}/trials", json={"condition": "two"}, headers=h)
        assert r.status_code == 200, r.text
        two_start = r.json()["trial"]["start_s"]
        assert two_start > one["end_s"] + 1.0
        # a sample into trial two before the stop: a stop within the same sample period leaves
        # trial two empty, kept without the recording (the test below); not what this test is
        # about
        _wait(client, sid, clinician, lambda s: s["recording"]["duration_s"] > two_start, 15)
        r = client.post(f"{API}/live/sessions/{sid}/stop", headers=h)
        assert r.status_code == 200, r.text
        trials = client.get(f"{API}/trials", params={"session_id": sid}, headers=h).json()
    first, second = trials["items"]
    assert first["end_s"] == pytest.approx(one["end_s"])  # not two_start
    assert second["start_s"] == pytest.approx(two_start)


def test_after_the_stop_for_good_no_session_starts_and_one_starting_is_halted(
    client: TestClient, clinician: Actor, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the stop for good (shutdown, or the database taken by another server) halted only the
    # sessions running at that moment: one whose start was in flight (a session process takes
    # seconds to start) could then be armed, and new ones could start
    h = clinician.headers
    manager = client.app.state.live  # type: ignore[attr-defined]
    real_start = api_live.ProcessSession.start

    def start_then_halt_all(self: Any) -> None:  # the stop comes while this one starts
        real_start(self)
        manager.stop_all_stimulation("another server took the database")

    monkeypatch.setattr(api_live.ProcessSession, "start", start_then_halt_all)
    r = client.post(f"{API}/patients", json={"code": "LATCH-1"}, headers=h)
    start = {"patient_id": r.json()["id"], "fes": FAST_FES}
    r = client.post(f"{API}/live/sessions", json=start, headers=h)
    assert r.status_code == 201, r.text
    sid = r.json()["session_id"]
    _wait(client, sid, clinician, lambda s: s["tracking"], 15)
    r = client.post(f"{API}/live/sessions/{sid}/fes/enable", headers=h)
    assert r.status_code >= 400 and "another server took the database" in r.text, r.text
    st = client.get(f"{API}/live/sessions/{sid}", headers=h).json()
    assert not st["fes"]["enabled"] and not st["emulator"]["active"]
    monkeypatch.setattr(api_live.ProcessSession, "start", real_start)
    r = client.post(f"{API}/live/sessions", json=start, headers=h)
    assert r.status_code == 409, r.text
    assert r.json()["detail"] == ("no live session can start now: another server took the database")


def test_a_trial_that_starts_where_the_recording_ends_is_kept_without_it(store: Store) -> None:
    # a stop within a sample period of a trial's start leaves that trial no sample: linking it
    # to the recording failed ("the trial starts at 20.0 s but recording 1 lasts 20.000 s"),
    # and the whole stop's storing with it (the session stored as interrupted); now it stays
    # without the recording, said in a note, and the trials before it are linked
    with store.session() as db:
        patient = patients.create_patient(db, actor=None, code="PD-EMPTY")
        session = sessions.create_session(db, actor=None, patient_id=patient.id)
        path = recordings.staging_path(store.recordings_dir, "live.csv")
        path.write_bytes(sine_csv(duration_s=20.0))
        rec = recordings.ingest_recording(
            db,
            recordings_dir=store.recordings_dir,
            actor=None,
            file=path,
            original_name="live.csv",
            session_id=session.id,
        )
        made = {
            i: sessions.create_trial(
                db, actor=None, session_id=session.id, task=Task.rest, start_s=start_s
            ).id
            for i, start_s in ((1, 2.0), (2, rec.duration_s))
        }
        notes = api_live._attach_recording(db, None, made, rec)
        assert notes == [
            "Trial 2 holds no sample: it starts at 20.000 s, where the recording ends (20.000 s)"
        ]
        one, two = (sessions.get_trial(db, made[i]) for i in (1, 2))
        assert (one.recording_id, two.recording_id) == (rec.id, None)


def test_a_stimulation_log_whose_storing_failed_is_stored_at_the_next_start(
    store: Store, clinician: Actor, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the database fails once while a stopped session is stored: it is marked interrupted and
    # its journal kept. Before, nothing ever stored that journal (the recovery looked only at
    # sessions still live): its whole stimulation log, the e-stop included, never reached the
    # database
    from sqlalchemy.exc import OperationalError

    from tests.api.test_live_api import stimulating_session
    from tremorlab.live.journal import journal_path

    settings = make_settings(store, live_isolation="thread")
    h = clinician.headers
    with TestClient(create_app(settings, store=store), raise_server_exceptions=False) as client:
        sid = stimulating_session(client, clinician)
        assert client.post(f"{API}/live/sessions/{sid}/estop", headers=h).status_code == 200

        def locked(_db: object, **_kw: object) -> int:
            raise OperationalError("INSERT", {}, Exception("database is locked"))

        with monkeypatch.context() as m:
            m.setattr(api_live.store_events, "add_stimulation_events", locked)
            r = client.post(f"{API}/live/sessions/{sid}/stop", headers=h)
            assert r.status_code == 503
            # said as it is (before, the database's "nothing was changed, try again")
            assert r.json()["detail"] == (
                "the session was stopped and its stimulation is off, but storing it failed "
                "(the database was unavailable): its recording and stimulation log are kept on "
                "the server and are stored when it next starts; tell the administrator"
            )
            assert "Retry-After" not in r.headers  # a second stop answers 404
    journal = journal_path(api_live.live_recording_path(store.recordings_dir, sid))
    assert journal.exists()  # kept
    with TestClient(create_app(settings, store=store)) as client:  # the server starts again
        session = client.get(f"{API}/sessions/{sid}", headers=h).json()
        assert session["status"] == "interrupted"
        assert session["summary"]["recovered_at_start"] is True
        assert "storing the session failed" in session["summary"]["error"]  # still said
        events = client.get(
            f"{API}/sessions/{sid}/stimulation-events", params={"limit": 500}, headers=h
        ).json()["items"]
        kinds = [e["kind"] for e in events]
        assert "arm" in kinds and "estop" in kinds, kinds
        assert not journal.exists()  # stored
    with TestClient(create_app(settings, store=store)) as client:  # and again: nothing more
        again = client.get(f"{API}/sessions/{sid}/stimulation-events", headers=h).json()
        assert again["total"] == len(events)
