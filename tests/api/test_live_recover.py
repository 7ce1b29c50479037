"""The recovery at a server's start: each session once, and not again at every start."""

import asyncio
from datetime import UTC, datetime

import pytest

from tests.api.conftest import Actor, TestClient, make_settings
from tests.api.test_live_api import API, stimulating_session
from tremorlab.api import live as api_live
from tremorlab.api.app import create_app
from tremorlab.fes.safety import SafetyRecord, SafetyState
from tremorlab.fes.stimulation import ChannelCommand
from tremorlab.live.journal import JournalHeader, StimulationJournal, journal_path
from tremorlab.store import SessionStatus, Store, patients, sessions


def test_a_session_is_recovered_once_not_at_every_start(store: Store) -> None:
    # a live session whose recording cannot be read (torn at its very start) and whose
    # journal ends armed: before, one start recovered it twice ([1, 1]), and every later start
    # again (its unreadable recording was tried again, the summary rewritten)
    with store.session() as db:
        p = patients.create_patient(db, actor=None, code="REV-DUP")
        s = sessions.create_session(db, actor=None, patient_id=p.id, status=SessionStatus.live)
        sid = s.id
    path = api_live.live_recording_path(store.recordings_dir, sid)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"not a tlrec")  # a recording torn at its very start
    j = StimulationJournal(journal_path(path), JournalHeader(100.0, datetime.now(UTC), 30.0))
    on = (ChannelCommand(1, 20.0, 200.0),)
    j.add(SafetyRecord(100.5, "arm", SafetyState.ARMED))
    j.add(SafetyRecord(101.0, "update", SafetyState.ARMED, on, (4.0,)))
    j.close()
    mgr = api_live.LiveManager(store, make_settings(store), asyncio.new_event_loop())
    first = mgr.recover()
    second = mgr.recover()
    third = mgr.recover()
    with store.session() as db:
        summ = sessions.get_session(db, sid).summary
    assert first == [sid] and second == [] and third == []
    assert summ is not None and "recording_error" in summ and summ["stimulation_records"] == 3
    assert not journal_path(path).exists()  # stored, with the stop it lacked


def test_a_journal_whose_log_was_stored_is_removed_not_kept_for_ever(
    store: Store, clinician: Actor, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the stop's storing failed after its stimulation log was committed: before, the journal
    # was kept, and every start found it, said so and rewrote the session's summary
    settings = make_settings(store, live_isolation="thread")
    h = clinician.headers
    with TestClient(create_app(settings, store=store), raise_server_exceptions=False) as client:
        sid = stimulating_session(client, clinician)

        def late_failure(*_args: object, **_kwargs: object) -> None:
            raise RuntimeError("after the events were committed")

        with monkeypatch.context() as m:
            m.setattr(api_live, "_attenuation", late_failure)
            r = client.post(f"{API}/live/sessions/{sid}/stop", headers=h)
            assert r.status_code == 503  # the stop is done; its storing failed, and says so
            # the cause in the log only (a driver's text names hosts and users)
            assert "(an error the server's log names)" in r.json()["detail"]
            assert "after the events were committed" not in r.json()["detail"]
    journal = journal_path(api_live.live_recording_path(store.recordings_dir, sid))
    assert journal.exists()
    with TestClient(create_app(settings, store=store)) as client:
        stored = client.get(f"{API}/sessions/{sid}/stimulation-events", headers=h).json()
    assert not journal.exists()
    mgr = api_live.LiveManager(store, settings, asyncio.new_event_loop())
    assert mgr.recover() == []  # nothing left for the next start
    with TestClient(create_app(settings, store=store)) as client:  # and nothing stored twice
        again = client.get(f"{API}/sessions/{sid}/stimulation-events", headers=h).json()
    assert again["total"] == stored["total"] > 0
