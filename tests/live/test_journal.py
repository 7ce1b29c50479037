"""The stimulation journal: what the safety layer logs, on disk as it happens, read back."""

import json
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

from tremorlab.api.live import _stimulation_samples
from tremorlab.fes.safety import SafetyRecord, SafetyState
from tremorlab.fes.stimulation import ChannelCommand
from tremorlab.live.journal import (
    JournalHeader,
    StimulationJournal,
    closed_log,
    journal_path,
    read_journal,
)

STARTED_AT = datetime(2026, 12, 23, 9, 30, 0, 250000, tzinfo=UTC)
HEADER = JournalHeader(9.5, STARTED_AT, 40.0)

RECORDS = (
    SafetyRecord(10.0, "arm", SafetyState.ARMED, (ChannelCommand(1),), (0.0,), "FES enabled"),
    SafetyRecord(
        10.5,
        "update",
        SafetyState.ARMED,
        (ChannelCommand(1, 12.0, 250.0), ChannelCommand(2, 8.0, 150.0)),
        (3.0, 1.2),
    ),
    SafetyRecord(11.0, "estop", SafetyState.ESTOPPED, (ChannelCommand(1),), (0.0,), "e-stop"),
)


def test_records_are_read_back_as_written_and_a_torn_tail_is_skipped(tmp_path: Path) -> None:
    path = journal_path(tmp_path / "7.tlrec")
    assert path.name == "7.stimulation.jsonl"
    journal = StimulationJournal(path, HEADER)
    assert read_journal(path) == (JournalHeader(), ())  # nothing written yet: no file
    for r in RECORDS[:2]:
        journal.add(r)
    journal.flush()  # what the recorder thread does every 0.1 s
    assert read_journal(path) == (HEADER, RECORDS[:2])  # readable while the session runs
    journal.add(RECORDS[2])
    journal.close()
    with path.open("a", encoding="utf-8") as f:
        f.write('{"t": 12.0, "kind": "upd')  # a writer killed mid-line
    assert read_journal(path) == (HEADER, RECORDS)


def test_stored_events_carry_the_session_time_the_utc_instant_and_the_frequency() -> None:
    # before, every stored event said 30 Hz whatever the device ran at, and its UTC instant
    # was always null: a stimulation change could not be placed in the recording
    events = _stimulation_samples(RECORDS, HEADER)
    assert [(e.kind, e.channel) for e in events] == [
        ("arm", "1"),
        ("update", "1"),
        ("update", "2"),
        ("estop", "1"),
    ]
    assert [e.time_s for e in events] == [0.5, 1.0, 1.0, 1.5]
    assert [e.at for e in events] == [STARTED_AT + timedelta(seconds=t) for t in (0.5, 1, 1, 1.5)]
    assert {e.frequency_hz for e in events} == {40.0}
    assert [e.charge_uc for e in events] == [0.0, 3.0, 1.2, 0.0]


def test_a_journal_from_before_the_header_held_the_instant_still_reads(tmp_path: Path) -> None:
    path = journal_path(tmp_path / "8.tlrec")
    StimulationJournal(path, HEADER).close()  # the header line alone
    assert json.loads(path.read_text().splitlines()[0]) == {
        "started_monotonic_s": 9.5,
        "started_unix_s": pytest.approx(STARTED_AT.timestamp()),
        "frequency_hz": 40.0,
    }
    path.write_text('{"started_monotonic_s": 9.5}\n')  # as journals were written until today
    header, records = read_journal(path)
    assert header == JournalHeader(9.5) and records == ()
    (arm,) = _stimulation_samples(RECORDS[:1], header)
    assert arm.at is None and arm.frequency_hz == 30.0  # the patient configuration's default


def test_a_log_that_ends_armed_is_closed_with_the_stop_it_lacks() -> None:
    # a session whose process died (or whose server was killed with it) mid-stimulation:
    # before, its stored log ended on an update at 12 mA, current that never stopped
    armed = RECORDS[:2]
    died_unix_s = STARTED_AT.timestamp() + 2.0  # the journal's last write, 2 s into the session
    closed = closed_log(armed, HEADER, why="the session's process died", ended_unix_s=died_unix_s)
    assert closed[:2] == armed
    stop = closed[2]
    assert (stop.kind, stop.state) == ("stop", SafetyState.STOPPED)
    assert stop.channels == (ChannelCommand(1), ChannelCommand(2))  # every channel used, off
    assert stop.time_s == pytest.approx(HEADER.started_monotonic_s + 2.0)  # on the records' clock
    assert stop.message.startswith("the session's process died, its log ending armed")
    assert "watchdog" in stop.message
    # no earlier than its last record (a journal's time from an unknown clock), and unknown when
    assert closed_log(armed, HEADER, why="x", ended_unix_s=0.0)[2].time_s == 10.5
    assert closed_log(armed, JournalHeader(), why="x", ended_unix_s=died_unix_s)[2].time_s == 10.5
    # stored as a stop of each channel at that time, from the session's start
    events = _stimulation_samples(closed, HEADER)
    assert [(e.kind, e.channel, e.charge_uc) for e in events[-2:]] == [
        ("stop", "1", 0.0),
        ("stop", "2", 0.0),
    ]
    assert events[-1].time_s == pytest.approx(2.0 + HEADER.started_monotonic_s - 9.5)
    # a log that ends stopped, e-stopped, disarmed, or is empty: as it is
    assert closed_log(RECORDS, HEADER, why="x") == RECORDS
    assert closed_log((), HEADER, why="x") == ()


def test_a_full_disk_at_the_close_fails_the_journal_not_the_stop(tmp_path: Path) -> None:
    # the data still buffered when the disk is full: the close raised ENOSPC, which ended a
    # session process at its stop and lost the log (the e-stop) it held in memory
    import errno

    journal = StimulationJournal(journal_path(tmp_path / "8.tlrec"), HEADER)
    journal.add(RECORDS[0])
    journal.flush()
    file = journal._file
    assert file is not None

    class Full:
        def __getattr__(self, name: str) -> object:
            return getattr(file, name)

        def close(self) -> None:
            file.close()
            raise OSError(errno.ENOSPC, "No space left on device")

    journal._file = Full()  # type: ignore[assignment]
    journal.close()  # does not raise
    assert journal.failed
