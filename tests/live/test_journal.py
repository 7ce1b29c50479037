"""The stimulation journal: what the safety layer logs, on disk as it happens, read back."""

import json
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

from tremorlab.api.live import _stimulation_samples
from tremorlab.fes.safety import SafetyRecord, SafetyState
from tremorlab.fes.stimulation import ChannelCommand
from tremorlab.live.journal import JournalHeader, StimulationJournal, journal_path, read_journal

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
