"""The recovery at a server's start: each session once, and not again at every start."""

import asyncio
import os
import threading
from datetime import UTC, datetime
from pathlib import Path

import pytest

from tests.api.conftest import Actor, TestClient, make_settings
from tests.api.test_live_api import API, stimulating_session
from tremorlab.api import live as api_live
from tremorlab.api.app import create_app
from tremorlab.fes.safety import SafetyRecord, SafetyState
from tremorlab.fes.stimulation import ChannelCommand
from tremorlab.live.journal import (
    JournalHeader,
    StimulationJournal,
    hold_session_files,
    journal_path,
    session_lock_path,
)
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


def _live_session_with_a_journal(store: Store, code: str) -> tuple[int, Path, StimulationJournal]:
    """A session left live, its journal begun (header and arm written; more may follow)."""
    with store.session() as db:
        p = patients.create_patient(db, actor=None, code=code)
        sid = sessions.create_session(db, actor=None, patient_id=p.id, status=SessionStatus.live).id
    path = api_live.live_recording_path(store.recordings_dir, sid)
    j = StimulationJournal(journal_path(path), JournalHeader(100.0, datetime.now(UTC), 30.0))
    j.add(SafetyRecord(100.5, "arm", SafetyState.ARMED))
    j.flush(sync=True)
    return sid, path, j


def test_the_start_waits_for_a_session_process_a_killed_server_left_stopping(
    store: Store,
) -> None:
    # a server killed outright leaves its session processes stopping by themselves, writing
    # last. Before, a server started again meanwhile stored the journal as it was, and removed
    # it: the process's last records (its stimulation, its stop) were lost
    sid, path, journal = _live_session_with_a_journal(store, "REV-ORPHAN")
    held = hold_session_files(path)  # the session process, still stopping
    mgr = api_live.LiveManager(store, make_settings(store), asyncio.new_event_loop())
    done: list[list[int]] = []
    starting = threading.Thread(target=lambda: done.append(mgr.recover()))
    try:
        starting.start()
        starting.join(0.3)
        assert not done  # waiting for it
        on = (ChannelCommand(1, 20.0, 200.0),)
        journal.add(SafetyRecord(101.0, "update", SafetyState.ARMED, on, (4.0,)))
        journal.add(SafetyRecord(102.0, "stop", SafetyState.STOPPED, message="session ended"))
        journal.close()
    finally:
        os.close(held)  # the process ends
    starting.join(10)
    assert done == [[sid]]
    with store.session() as db:
        summary = sessions.get_session(db, sid).summary
    assert summary is not None and summary["stimulation_records"] == 3  # arm, update, stop
    assert not session_lock_path(path).exists()


def test_a_session_process_that_does_not_end_is_waited_for_and_then_stored(
    store: Store, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    # one deadline for all (not 30 s each), then stored as it is, and said: left live, its
    # session would have waited for another start (its stop answering 404 until then)
    sid, path, journal = _live_session_with_a_journal(store, "REV-HELD")
    journal.close()
    held = hold_session_files(path)
    try:
        monkeypatch.setattr(api_live, "ORPHAN_WAIT_S", 0.1)
        mgr = api_live.LiveManager(store, make_settings(store), asyncio.new_event_loop())
        assert mgr.recover() == [sid]
    finally:
        os.close(held)
    with store.session() as db:
        assert sessions.get_session(db, sid).status == SessionStatus.interrupted
    assert f"session {sid}: a process of it still holds {sid}.lock after 0 s" in caplog.text
