"""The stimulation journal: what the safety layer logs, on disk as it happens, read back."""

from pathlib import Path

from tremorlab.fes.safety import SafetyRecord, SafetyState
from tremorlab.fes.stimulation import ChannelCommand
from tremorlab.live.journal import StimulationJournal, journal_path, read_journal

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
    journal = StimulationJournal(path, started_monotonic_s=9.5)
    assert read_journal(path) == (0.0, ())  # nothing written yet: no file
    for r in RECORDS[:2]:
        journal.add(r)
    journal.flush()  # what the recorder thread does every 0.1 s
    assert read_journal(path) == (9.5, RECORDS[:2])  # readable while the session runs
    journal.add(RECORDS[2])
    journal.close()
    with path.open("a", encoding="utf-8") as f:
        f.write('{"t": 12.0, "kind": "upd')  # a writer killed mid-line
    assert read_journal(path) == (9.5, RECORDS)
