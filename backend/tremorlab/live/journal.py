"""A live session's stimulation log on disk as it happens, beside its recording.

The safety layer keeps its log in memory and the server stores it when the session stops; a
session whose process dies, or a server killed mid-session, took it with them. The journal is
one JSON line per :class:`~tremorlab.fes.safety.SafetyRecord` in
``<recordings>/live/<session id>.stimulation.jsonl``, after a first line, the
:class:`JournalHeader`: the session's clock at its start (monotonic s, and the UTC instant it
stands for) and the stimulation frequency, so that a journal read back gives each change its
time from the session start, its UTC instant and its frequency. Records are queued in memory
by the safety layer (O(1), under the stimulator's lock: nothing slows a stop) and written by the
session's recorder thread every 0.1 s, fsynced at least every 0.5 s, as the recording is: a
crash loses at most the last moments. A torn last line (a writer killed mid-line) is skipped
when read back.
"""

import fcntl
import json
import logging
import os
import threading
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TextIO

from tremorlab.fes.safety import SafetyRecord, SafetyState
from tremorlab.fes.stimulation import ChannelCommand

__all__ = [
    "JournalHeader",
    "StimulationJournal",
    "closed_log",
    "hold_session_files",
    "journal_path",
    "read_journal",
    "session_lock_path",
    "wait_for_session_files",
]

log = logging.getLogger(__name__)

_FSYNC_INTERVAL_S = 0.5


@dataclass(frozen=True, slots=True)
class JournalHeader:
    """What the safety layer's records need to be stored: their clock and the frequency.

    Attributes
    ----------
    started_monotonic_s : float, s
        The session's start on its monotonic clock (the records' ``time_s`` are on it).
    started_at : datetime or None
        The UTC instant of that start (None in a journal written before it was kept).
    frequency_hz : float or None, Hz
        The stimulation frequency the device gives (``Stimulator.delivered_frequency_hz`` of
        the one the safety layer starts it at; a journal written before 2026-12-23 holds the
        one asked for; None: unknown).
    """

    started_monotonic_s: float = 0.0
    started_at: datetime | None = None
    frequency_hz: float | None = None

    def _encode(self) -> dict[str, Any]:
        return {
            "started_monotonic_s": self.started_monotonic_s,
            "started_unix_s": self.started_at.timestamp() if self.started_at else None,
            "frequency_hz": self.frequency_hz,
        }

    @classmethod
    def _decode(cls, item: dict[str, Any]) -> "JournalHeader":
        unix, freq = item.get("started_unix_s"), item.get("frequency_hz")
        return cls(
            float(item["started_monotonic_s"]),
            datetime.fromtimestamp(float(unix), UTC) if unix is not None else None,
            float(freq) if freq is not None else None,
        )


def journal_path(recording_path: Path) -> Path:
    """Where the journal of the session recording to ``recording_path`` goes."""
    return recording_path.with_name(f"{recording_path.stem}.stimulation.jsonl")


def session_lock_path(recording_path: Path) -> Path:
    """The lock a session process holds on its recording and journal while it lives."""
    return recording_path.with_name(f"{recording_path.stem}.lock")


def hold_session_files(recording_path: Path) -> int:
    """Lock the session's files for as long as this process lives (the descriptor is the
    lock; the system lets go of it when the process ends, however it ends). A server killed
    outright leaves its session processes stopping by themselves, writing last: a server
    started again meanwhile waits for them (:func:`wait_for_session_files`) before it stores
    what they leave. Raises OSError."""
    path = session_lock_path(recording_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise
    return fd


def wait_for_session_files(recording_path: Path, timeout_s: float) -> bool:
    """True once no process holds the session's files (at once when none did; the lock is
    then removed), False if one still does after ``timeout_s``. Never raises: a lock that
    cannot be read (its permissions, a failing disk) is logged and taken as free."""
    path = session_lock_path(recording_path)
    try:
        return _wait_for_lock(path, timeout_s)
    except OSError as err:
        log.error("the lock %s could not be read (%s): taken as free", path, err)
        return True


def _wait_for_lock(path: Path, timeout_s: float) -> bool:
    try:
        fd = os.open(path, os.O_RDWR | os.O_CLOEXEC)
    except FileNotFoundError:
        return True
    try:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    return False
                time.sleep(0.05)
        path.unlink(missing_ok=True)  # (ours now: no process of the session is left)
        return True
    finally:
        os.close(fd)


class StimulationJournal:
    """Queue records (:meth:`add`, any thread), write them (:meth:`flush`, one thread)."""

    def __init__(self, path: Path, header: JournalHeader) -> None:
        self.path = path
        self.header = header
        self._pending: list[SafetyRecord] = []
        self._lock = threading.Lock()
        self._file: TextIO | None = None
        self._synced_s = -float("inf")
        self.failed = False

    def add(self, record: SafetyRecord) -> None:
        with self._lock:
            self._pending.append(record)

    def flush(self, *, sync: bool = False) -> None:
        """Write what is queued; fsync when ``sync`` or 0.5 s after the last. A failing disk
        is logged once and the journal stops (the log in memory is still stored at the stop)."""
        with self._lock:
            pending, self._pending = self._pending, []
        if self.failed or not (pending or sync):
            return
        try:
            if self._file is None:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._file = self.path.open("a", encoding="utf-8")
                self._file.write(json.dumps(self.header._encode()) + "\n")
            self._file.write("".join(json.dumps(_encode(r)) + "\n" for r in pending))
            self._file.flush()
            now = time.monotonic()
            if sync or now - self._synced_s >= _FSYNC_INTERVAL_S:
                os.fsync(self._file.fileno())
                self._synced_s = now
        except OSError as err:
            self.failed = True
            log.error("the stimulation journal %s could not be written: %s", self.path, err)

    def close(self) -> None:
        """Flush and close; never raises: a full disk fails the journal (logged), not the
        session's stop, which goes on and stores the log it holds in memory (before, the
        close's OSError ended a session process at its stop, and its e-stop was lost)."""
        self.flush(sync=True)
        if self._file is not None:
            try:
                self._file.close()
            except OSError as err:
                self.failed = True
                log.error("the stimulation journal %s could not be closed: %s", self.path, err)
            self._file = None


def read_journal(path: Path) -> tuple[JournalHeader, tuple[SafetyRecord, ...]]:
    """The header and the records of the journal at ``path`` (an empty header and none if
    there is no journal); a line that cannot be read (a torn tail) is skipped."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        return JournalHeader(), ()
    header, records = JournalHeader(), []
    for k, line in enumerate(lines):
        try:
            item = json.loads(line)
            if k == 0:
                header = JournalHeader._decode(item)
            else:
                records.append(_decode(item))
        except (ValueError, KeyError, TypeError, OverflowError, OSError):
            continue
    return header, tuple(records)


def closed_log(
    records: tuple[SafetyRecord, ...],
    header: JournalHeader,
    *,
    why: str,
    ended_unix_s: float | None = None,
) -> tuple[SafetyRecord, ...]:
    """``records`` of a session that ended without its stop (its process died, its server was
    killed), with a last ``stop`` record when they end with the safety layer armed: the output
    may have been on, and the device's own watchdog ended it; the log says so rather than
    showing current that never stopped (or, with a tail lost, no stimulation at all).

    ``why`` says how the session ended; ``ended_unix_s`` when (the journal's last write, say),
    put on the records' clock through the header (no earlier than the last record)."""
    if not records or records[-1].state != SafetyState.ARMED:
        return records
    at_s = records[-1].time_s
    if ended_unix_s is not None and header.started_at is not None:
        mapped = header.started_monotonic_s + (ended_unix_s - header.started_at.timestamp())
        at_s = max(at_s, mapped)
    # every channel the log used, off (a record without channels would store no event)
    used = sorted({c.channel for r in records for c in r.channels})
    stop = SafetyRecord(
        time_s=at_s,
        kind="stop",
        state=SafetyState.STOPPED,
        channels=tuple(ChannelCommand(ch) for ch in used),
        charge_per_phase_uc=tuple(0.0 for _ in used),
        message=(
            f"{why}, its log ending armed (the output possibly on) with no stop: the "
            "stimulator's port closed with it, and the device's own watchdog ends its output "
            "within 1.2 s of its last packet (added when the session was stored)"
        ),
    )
    return (*records, stop)


def _encode(r: SafetyRecord) -> dict[str, Any]:
    return {
        "t": r.time_s,
        "kind": r.kind,
        "state": r.state.value,
        "channels": [[c.channel, c.current_ma, c.pulse_width_us] for c in r.channels],
        "charge_uc": list(r.charge_per_phase_uc),
        "message": r.message,
    }


def _decode(item: dict[str, Any]) -> SafetyRecord:
    return SafetyRecord(
        time_s=float(item["t"]),
        kind=str(item["kind"]),
        state=SafetyState(item["state"]),
        channels=tuple(ChannelCommand(int(c), float(i), float(w)) for c, i, w in item["channels"]),
        charge_per_phase_uc=tuple(float(q) for q in item["charge_uc"]),
        message=str(item["message"]),
    )
