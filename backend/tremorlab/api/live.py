"""The server's live sessions: start, drive and stop them, and store what they leave.

:class:`LiveManager` lives in the app's lifespan (``app.state.live``). It owns every running
:class:`~tremorlab.live.session.LiveSession` and its :class:`~tremorlab.live.hub.Hub`. Trials are
written to the database as they are marked, so a server killed mid-session loses none; at start
the manager marks sessions that were live in a dead process as *interrupted* and stores their
recovered recordings. Stopping a session stores the recording, the trials, the stimulation log,
one report per trial, and the FES attenuation against the baseline trial of the same task.
"""

import asyncio
import logging
import math
import os
import secrets
import shutil
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any, Literal

from sqlalchemy import select
from sqlalchemy.orm import Session

from tremorlab.api import reporting
from tremorlab.api.stopauth import StopCredentials
from tremorlab.config import Settings
from tremorlab.digests import secret_hash
from tremorlab.errors import ConfigError, RecordingError, TremorLabError
from tremorlab.fes.controller import PatientConfig
from tremorlab.fes.safety import SafetyRecord, SiteLimitError, SiteLimits
from tremorlab.live.hub import Hub, Subscription
from tremorlab.live.journal import (
    JournalHeader,
    closed_log,
    journal_path,
    read_journal,
    wait_for_session_files,
)
from tremorlab.live.process import ProcessSession
from tremorlab.live.session import LiveConfig, LiveOutcome, LiveSession, TrialMark
from tremorlab.live.sources import SourceSpec
from tremorlab.scheduling import try_realtime
from tremorlab.store import Store
from tremorlab.store import events as store_events
from tremorlab.store import recordings as store_recordings
from tremorlab.store import sessions as store_sessions
from tremorlab.store.db import DATABASE_ERRORS
from tremorlab.store.enums import RecordingSource, SessionStatus, Side, Task
from tremorlab.store.errors import ConflictError, NotFoundError, NotStoredError
from tremorlab.store.models import ClinicalSession, Recording, Trial, User
from tremorlab.store.types import utcnow

__all__ = ["LiveManager", "live_recording_path"]

log = logging.getLogger(__name__)


def _device(port: str) -> str:
    """The device a serial port's name stands for (its real path; a URL as it is)."""
    return port if "://" in port else os.path.realpath(port)


def _named_devices(spec: SourceSpec) -> list[tuple[str, str]]:
    """The devices a source opens, each with the name it was given: its IMU's port (or the
    USB serial number it is found by) and its stimulator's port (none for a virtual one)."""
    if spec.kind != "serial":
        return []
    out = [(_device(p), p) for p in (spec.port, spec.stimulator_port) if p]
    if spec.serial_number:
        out.append((f"usb-serial:{spec.serial_number}", f"the IMU {spec.serial_number}"))
    return out


def _devices(spec: SourceSpec) -> set[str]:
    return {device for device, _name in _named_devices(spec)}


def live_recording_path(recordings_dir: Path, session_id: int) -> Path:
    """Where a live session records: ``<recordings>/live/<session id>.tlrec``."""
    return recordings_dir / "live" / f"{session_id}.tlrec"


AnySession = LiveSession | ProcessSession


@dataclass
class _Running:
    session: AnySession
    hub: Hub
    patient_id: int
    trial_ids: dict[int, int]  # trial index -> stored trial id
    open_trial: int | None = None  # the runtime's open trial, as this manager marked it
    # stop keys (issue_stop_key): SHA-256 of the key -> the user it was issued to
    stop_keys: dict[str, str] = field(default_factory=dict)


# Stop keys kept per session and user, that user's oldest forgotten first: a page asks for one
# per session it shows, again after a reload. Per user, so that nobody's asking (a viewer's
# script, a tab that cannot store its key) can push out another user's key.
_STOP_KEYS_PER_USER = 16
# The keys of ended sessions, remembered (hash -> session id, the oldest forgotten first) so that
# a page that holds one is told its session has ended (404), while a key never issued is 401.
_ENDED_STOP_KEYS = 4096
# How long the shutdown waits for sessions being stored (a long session's reports take seconds)
STORE_WAIT_S = 120.0
# How long the start waits for a session process a killed server left stopping by itself (its
# stop, the recording's last write and fsyncs: seconds on a loaded disk)
ORPHAN_WAIT_S = 30.0


class LiveManager:
    """Every live session of this server (see the module docstring)."""

    def __init__(
        self,
        store: Store,
        settings: Settings,
        loop: asyncio.AbstractEventLoop,
        *,
        stop_credentials: StopCredentials | None = None,
    ) -> None:
        self.store = store
        self.settings = settings
        self.loop = loop
        # where the stop keys are mirrored for the stop listener (none: the main port alone)
        self.stop_credentials = stop_credentials
        self._running: dict[int, _Running] = {}
        self._starting: dict[object, SourceSpec] = {}  # starts under way, by reservation
        self._ended_stop_keys: dict[str, int] = {}  # see _ENDED_STOP_KEYS
        self._lock = threading.Lock()
        # sessions being stopped and stored (stop): the shutdown waits for them, so that a
        # stop cut off by the server's own end still stores its session (the request may be
        # cancelled after the graceful-shutdown timeout; its worker thread goes on)
        self._storing = 0
        self._stored = threading.Condition()
        # why stimulation ended for good in every session (stop_all_stimulation): no session
        # starts after it, and one whose start was in flight is halted as it registers
        self._halted: str | None = None
        # with a stop listener, each session process also serves stops on a socket here (the
        # listener's way in; sessions as threads of the server have none)
        self.stop_socket_dir: Path | None = None
        if settings.live_isolation == "process" and settings.stop_listener_port:
            self.stop_socket_dir = Path(tempfile.mkdtemp(prefix="tremorlab-stops-"))  # 0700
        # e-stops and FES disables run here, not on the shared worker threads (see stop_now)
        self._stop_threads = ThreadPoolExecutor(
            max_workers=2, thread_name_prefix="live-stop", initializer=self._stop_thread_start
        )

    # -- life cycle ----------------------------------------------------------------------------
    def recover(self) -> list[int]:
        """Mark sessions left live by a dead process as interrupted; store their recordings
        and stimulation logs. Also store what a session stored as interrupted left behind
        because its storing failed (a database failure at its stop): its live recording, if
        no recording of it was stored, and its stimulation journal, if none of its events
        were (before, they stayed on disk and never reached the database)."""
        done: list[int] = []
        self._wait_for_orphans()
        with self.store.session() as db:
            stale = db.scalars(
                select(ClinicalSession).where(ClinicalSession.status == SessionStatus.live)
            ).all()
            for s in stale:
                if s.id in self._running:
                    continue
                self._recover_files(
                    db,
                    s,
                    {"interrupted": True},
                    why="the server ended without stopping the session",
                )
                done.append(s.id)
            for s in self._left_behind(db, skip=set(done)):
                summary = {**(s.summary or {}), "recovered_at_start": True}
                self._recover_files(
                    db, s, summary, why="the session's storing failed", ended_at=s.ended_at
                )
                done.append(s.id)
        return done

    def _wait_for_orphans(self) -> None:
        """Wait, up to ``ORPHAN_WAIT_S`` in all, for the session processes a server killed
        outright left stopping by themselves: they write their recordings and journals last,
        holding their locks (:func:`~tremorlab.live.journal.hold_session_files`). Before, a
        server started again meanwhile stored them half-written and removed the journal still
        being written. One still there then is said, and its files stored as they are (as
        before: left live, its session would wait for another start). Before the database is
        opened: no transaction waits."""
        live_dir = live_recording_path(self.store.recordings_dir, 0).parent
        if not live_dir.is_dir():
            return
        deadline = time.monotonic() + ORPHAN_WAIT_S
        for lock in sorted(live_dir.glob("*.lock")):
            head = lock.name.split(".", 1)[0]
            if not head.isdigit() or int(head) in self._running:
                continue
            recording = live_recording_path(self.store.recordings_dir, int(head))
            if not wait_for_session_files(recording, max(0.0, deadline - time.monotonic())):
                log.error(
                    "session %s: a process of it still holds %s after %.0f s; its files are "
                    "stored as they are",
                    head,
                    lock.name,
                    ORPHAN_WAIT_S,
                )

    def _left_behind(self, db: Session, *, skip: set[int]) -> list[ClinicalSession]:
        """Interrupted sessions with a live recording or a stimulation journal not stored (but
        those in ``skip``, just recovered, and a recording already found unreadable)."""
        live_dir = live_recording_path(self.store.recordings_dir, 0).parent
        if not live_dir.is_dir():
            return []
        ids = set()
        for path in live_dir.iterdir():
            head = path.name.split(".", 1)[0]
            recording = live_dir / f"{head}.tlrec"
            if head.isdigit() and path.name in (recording.name, journal_path(recording).name):
                ids.add(int(head))
        out = []
        for sid in sorted(ids - set(self._running) - skip):
            s = db.get(ClinicalSession, sid)
            if s is None or s.status != SessionStatus.interrupted:
                continue
            tried = "recording_error" in (s.summary or {})  # (tried at an earlier start)
            path = live_recording_path(self.store.recordings_dir, sid)
            # a journal is removed once stored; a recording stays where it is, registered
            unstored_recording = (
                not tried
                and path.exists()
                and (
                    db.scalar(
                        select(Recording.id).where(
                            Recording.session_id == sid, Recording.source == RecordingSource.live
                        )
                    )
                    is None
                )
            )
            if journal_path(path).exists() or unstored_recording:
                out.append(s)
        return out

    def _recover_files(
        self,
        db: Session,
        s: ClinicalSession,
        summary: dict[str, Any],
        *,
        why: str,
        ended_at: datetime | None = None,
    ) -> None:
        path = live_recording_path(self.store.recordings_dir, s.id)
        stored_recording = db.scalar(
            select(Recording.id).where(
                Recording.session_id == s.id, Recording.source == RecordingSource.live
            )
        )
        if path.exists() and stored_recording is None:
            try:
                rec = store_recordings.ingest_recording(
                    db,
                    recordings_dir=self.store.recordings_dir,
                    actor=None,
                    file=path,
                    original_name=path.name,
                    source=RecordingSource.live,
                    patient_id=s.patient_id,
                    session_id=s.id,
                )
                summary["recording_id"] = rec.id
                for trial in db.scalars(select(Trial).where(Trial.session_id == s.id)):
                    if trial.recording_id is None:
                        trial.recording_id = rec.id
                db.commit()
            except TremorLabError as err:
                db.rollback()
                summary["recording_error"] = str(err)
        elif stored_recording is not None:  # stored before the storing failed
            summary["recording_id"] = stored_recording
            for trial in db.scalars(select(Trial).where(Trial.session_id == s.id)):
                if trial.recording_id is None:
                    trial.recording_id = stored_recording
        # the stimulation log, as far as its journal got (none of it stored yet: a log is
        # stored whole, in one transaction)
        journal = journal_path(path)
        header, records = read_journal(journal)
        written = [p.stat().st_mtime for p in (path, journal) if p.exists()]
        records = closed_log(
            records, header, why=why, ended_unix_s=max(written) if written else None
        )
        stored = not records
        if records and store_events.count_stimulation_events(db, s.id):
            # stored already, from the stop's whole log (its storing failed after): the journal,
            # which lags that log, holds nothing more (kept, it was found at every start)
            log.info("session %s: its stimulation log was stored; journal removed", s.id)
            records, stored = (), True
        if records:
            try:  # whatever fails here, the server must start: said, the journal kept
                store_events.add_stimulation_events(
                    db, session_id=s.id, events=_stimulation_samples(records, header)
                )
                summary["stimulation_records"] = len(records)
                stored = True
            except Exception as err:
                db.rollback()
                log.exception("the stimulation log of session %s was not stored", s.id)
                summary["stimulation_error"] = (
                    f"the stimulation log was not stored ({type(err).__name__}); its "
                    f"journal is kept at {journal.name}"
                )
        # when it died, as near as the files say: their last write (the recorder writes every
        # 0.1 s); else now
        if ended_at is None:
            ended_at = datetime.fromtimestamp(max(written), UTC) if written else utcnow()
        store_sessions.update_session(
            db,
            actor=None,
            session=s,
            changes={"status": SessionStatus.interrupted, "ended_at": ended_at, "summary": summary},
        )
        if stored:
            journal.unlink(missing_ok=True)

    def stop_all_stimulation(self, reason: str) -> None:
        """End stimulation in every running session now and for good, in all at once (a thread
        each; a session process that does not answer within its e-stop timeout is killed). A
        terminal stop: an FES enable still in flight while the server shuts down (uvicorn
        waits for open requests) cannot arm again, no new session starts, and one whose start
        is in flight is halted as it registers. The sessions go on streaming and recording
        until they are stopped. Never raises."""

        def disable(session: AnySession) -> None:
            try:
                session.halt_stimulation(reason)
            except Exception:  # a process session that did not answer was killed
                log.exception(
                    "live session %s: stopping its stimulation failed", session.session_id
                )

        with self._lock:
            if self._halted is None:
                self._halted = reason
            sessions = [r.session for r in self._running.values()]
        threads = [
            threading.Thread(target=disable, args=(s,), name=f"live-{s.session_id}-halt")
            for s in sessions
        ]
        for t in threads:
            t.start()
        for t in threads:
            t.join()

    def shutdown(self) -> None:
        """Stop every session and store it; called by the lifespan. Stimulation first, in every
        session at once (:meth:`stop_all_stimulation`), before any session is stored."""
        self.stop_all_stimulation("the server is shutting down")
        for session_id in list(self._running):
            try:
                self.stop(session_id, actor_id=None)
            except Exception:
                log.exception("stopping live session %s at shutdown failed", session_id)
        with self._stored:
            if not self._stored.wait_for(lambda: self._storing == 0, timeout=STORE_WAIT_S):
                log.error(
                    "%d live session(s) still being stored after %.0f s at the shutdown",
                    self._storing,
                    STORE_WAIT_S,
                )
        self._stop_threads.shutdown(wait=False)
        if self.stop_socket_dir is not None:
            shutil.rmtree(self.stop_socket_dir, ignore_errors=True)

    @property
    def reader_priority(self) -> int:
        """The SCHED_FIFO priority of the sessions' readers; 0 when sessions run as threads of
        the server (an e-stop reaches them on an ordinary thread: no real-time readers there,
        they would outrank it)."""
        if self.settings.live_isolation != "process":
            return 0
        return self.settings.live_realtime_priority

    def _stop_thread_start(self) -> None:
        # the server's end of a stop runs one above the readers, as the sessions' stop paths
        if self.reader_priority:
            try_realtime(self.reader_priority + 1)

    # -- access --------------------------------------------------------------------------------
    def get(self, session_id: int) -> AnySession:
        running = self._running.get(session_id)
        if running is None:
            raise NotFoundError(f"there is no running live session {session_id}")
        return running.session

    def subscribe(self, session_id: int, *, person: bool = True) -> Subscription:
        """A viewer of a running session (the WebSocket; the 3D arm, not a ``person``: not
        counted among the session's viewers)."""
        running = self._running.get(session_id)
        if running is None:
            raise NotFoundError(f"there is no running live session {session_id}")
        return running.hub.subscribe(person=person)

    def unsubscribe(self, session_id: int, sub: Subscription) -> None:
        running = self._running.get(session_id)
        if running is not None:
            running.hub.unsubscribe(sub)

    def running_ids(self) -> frozenset[int]:
        """The ids of the sessions running now (their rows must stay until they stop)."""
        with self._lock:
            return frozenset(self._running)

    def statuses(self) -> list[dict[str, Any]]:
        return [self._status(r) for r in list(self._running.values())]

    def status(self, session_id: int) -> dict[str, Any]:
        running = self._running.get(session_id)
        if running is None:
            raise NotFoundError(f"there is no running live session {session_id}")
        return self._status(running)

    def _status(self, running: _Running) -> dict[str, Any]:
        return {**running.session.status(), "patient_id": running.patient_id}

    # -- start ---------------------------------------------------------------------------------
    def start(
        self,
        db: Session,
        *,
        actor: User,
        patient_id: int,
        source: SourceSpec,
        channel: str | None,
        fes: PatientConfig | None,
        notes: str | None,
    ) -> dict[str, Any]:
        """Create the stored session and start its live runtime (ports, threads).

        Raises
        ------
        ConflictError
            Too many sessions run already, or the port is in use by another session.
        DeviceError
            The source or stimulator cannot be opened; nothing is left behind.
        """
        site = SiteLimits(
            max_current_ma=self.settings.fes_max_current_ma,
            max_charge_per_phase_uc=self.settings.fes_max_charge_per_phase_uc,
            max_frequency_hz=self.settings.fes_max_frequency_hz,
        )
        if fes is not None:  # refused here, before anything is stored or opened, in a
            try:  # sentence naming the setting (LiveConfig fits the patient under them)
                site.apply(fes)
            except SiteLimitError as err:
                raise ConfigError(f"{err} (TREMORLAB_FES_{err.ceiling.upper()})") from None
        # the ports it opens, reserved until it runs or fails: a start checked while another
        # was still opening its ports (seconds in a session process) passed the check
        reservation = object()
        with self._lock:
            if self._halted is not None:
                raise ConflictError(f"no live session can start now: {self._halted}")
            busy = len(self._running) + len(self._starting)
            if busy >= self.settings.max_live_sessions:
                raise ConflictError(
                    f"{busy} live sessions are running or starting, the most this server "
                    f"allows (TREMORLAB_MAX_LIVE_SESSIONS={self.settings.max_live_sessions})"
                )
            wanted = _devices(source)
            taken: list[tuple[int | None, SourceSpec]] = [
                (r.session.session_id, r.session.config.source) for r in self._running.values()
            ]
            taken += [(None, spec) for spec in self._starting.values()]
            for owner, spec in taken:
                for used, name in _named_devices(spec):
                    if used in wanted:
                        who = f"live session {owner}" if owner else "a live session starting"
                        raise ConflictError(f"{name} is in use by {who}")
            self._starting[reservation] = source
        try:
            return self._start_reserved(
                db, actor, patient_id, source, channel, fes, notes, site, reservation
            )
        finally:
            with self._lock:
                self._starting.pop(reservation, None)

    def _start_reserved(
        self,
        db: Session,
        actor: User | None,
        patient_id: int,
        source: SourceSpec,
        channel: str | None,
        fes: PatientConfig | None,
        notes: str | None,
        site: SiteLimits,
        reservation: object,
    ) -> dict[str, Any]:
        row = store_sessions.create_session(
            db,
            actor=actor,
            patient_id=patient_id,
            status=SessionStatus.live,
            device=source.describe()[:200],
            notes=notes,
        )
        config = LiveConfig(
            source=source,
            recording_path=live_recording_path(self.store.recordings_dir, row.id),
            channel=channel,
            fes=fes,
            realtime_priority=self.reader_priority,
            site_limits=site,
        )
        hub = Hub(self.loop)
        session: AnySession
        if self.settings.live_isolation == "process":
            sockets = self.stop_socket_dir
            session = ProcessSession(
                config,
                hub,
                session_id=row.id,
                stop_socket=None if sockets is None else sockets / f"{row.id}.sock",
            )
        else:  # (the tracker's numerics are imported here: a server only imports them for this)
            from tremorlab.tracking.registry import make_tracker

            session = LiveSession(
                config, hub, lambda fs: make_tracker("ekf", fs, engine="fast"), session_id=row.id
            )
        try:
            session.start()
        except BaseException as exc:
            hub.close()
            # a failed start leaves no session, and the audit trail says why it went
            store_sessions.discard_unstarted_session(
                db, actor=actor, session=row, reason=f"the live session did not start: {exc}"
            )
            if isinstance(exc, SiteLimitError):  # the device's own frequency, above a ceiling
                raise ConfigError(f"{exc} (TREMORLAB_FES_{exc.ceiling.upper()})") from None
            raise
        with self._lock:
            self._running[row.id] = _Running(session, hub, patient_id, {})
            self._starting.pop(reservation, None)  # (in the same step: never in neither)
            halted = self._halted  # stimulation ended for good while this one was starting
        if halted is not None:
            try:
                session.halt_stimulation(halted)
            except Exception:  # a process session that did not answer was killed
                log.exception("live session %s: stopping its stimulation failed", row.id)
        return self.status(row.id)

    # -- commands --------------------------------------------------------------------------------
    def record(self, session_id: int) -> dict[str, Any]:
        self.get(session_id).record()
        return self.status(session_id)

    def start_trial(
        self,
        db: Session,
        *,
        actor: User,
        session_id: int,
        task: Task,
        side: Side | None,
        condition: str,
    ) -> dict[str, Any]:
        running = self._require(session_id)
        # the runtime ends the open trial where this one starts (one reading of the time)
        was_open = running.open_trial
        mark = running.session.start_trial(
            task=task.value, side=side.value if side else None, condition=condition
        )
        running.open_trial = mark.index
        if was_open is not None:  # else it ended earlier, at its own end, stored then or at stop
            _store_trial_end(db, running, was_open, mark.start_s, actor)
        trial = store_sessions.create_trial(
            db,
            actor=actor,
            session_id=session_id,
            task=task,
            side=side,
            condition=condition,
            start_s=mark.start_s,
        )
        running.trial_ids[mark.index] = trial.id
        return self.status(session_id)

    def end_trial(self, db: Session, *, actor: User, session_id: int) -> dict[str, Any]:
        running = self._require(session_id)
        self._close_trial(db, running, actor)
        return self.status(session_id)

    def _close_trial(self, db: Session, running: _Running, actor: User | None) -> None:
        """End the open trial, if any, in the runtime and in the database."""
        mark = running.session.end_trial()
        running.open_trial = None
        if mark is not None and mark.end_s is not None:
            _store_trial_end(db, running, mark.index, mark.end_s, actor)

    def enable_fes(self, session_id: int) -> dict[str, Any]:
        self.get(session_id).enable_fes()
        return self.status(session_id)

    def disable_fes(self, session_id: int) -> dict[str, Any]:
        self.get(session_id).disable_fes()
        return self.status(session_id)

    def estop(self, session_id: int) -> dict[str, Any]:
        self.get(session_id).estop()
        return self.status(session_id)

    async def stop_now(
        self, session_id: int, action: Literal["estop", "disable_fes"]
    ) -> dict[str, Any]:
        """:meth:`estop` or :meth:`disable_fes` from the event loop, on the manager's own two
        stop threads: a stop never waits for the worker threads the other requests share
        (under load they queue), and the loop is not blocked while the session answers."""
        run = self.estop if action == "estop" else self.disable_fes
        return await asyncio.wrap_future(self._stop_threads.submit(run, session_id))

    def issue_stop_key(self, session_id: int, *, username: str) -> str:
        """A key that stops this session's stimulation (e-stop, FES disable) without a sign-in,
        until the session ends: a page that loses its sign-in (the 8 h browser session ending
        during a long session, a sign-out in another tab) keeps its e-stop. It can stop only,
        and only this session; the server keeps its SHA-256."""
        running = self._require(session_id)
        key = secrets.token_urlsafe(32)
        key_hash = secret_hash(key)
        mirror = self.stop_credentials
        with self._lock:
            if self._running.get(session_id) is not running:  # it ended meanwhile (stop)
                raise NotFoundError(f"there is no running live session {session_id}")
            keys = running.stop_keys
            keys[key_hash] = username
            mine = [h for h, holder in keys.items() if holder == username]
            dropped = mine[: max(len(mine) - _STOP_KEYS_PER_USER, 0)]
            for old in dropped:
                del keys[old]
            if mirror is not None:  # under the lock: in order with the session's end
                mirror.remember_stop_key(key_hash, session_id=session_id, holder=username)
                mirror.forget_stop_keys(dropped)
        return key

    def stop_key_holder(self, session_id: int, key: str) -> str | None:
        """Whom ``key`` was issued to, if it is a stop key of the running ``session_id``."""
        running = self._running.get(session_id)
        if running is None:
            return None
        return running.stop_keys.get(secret_hash(key))

    def stop_key_ended(self, session_id: int, key: str) -> bool:
        """True when ``key`` was a stop key of ``session_id``, which has ended since."""
        return self._ended_stop_keys.get(secret_hash(key)) == session_id

    def reset_estop(self, session_id: int) -> dict[str, Any]:
        self.get(session_id).reset_estop()
        return self.status(session_id)

    def virtual_plug(self, session_id: int, *, plugged: bool) -> dict[str, Any]:
        session = self.get(session_id)
        if plugged:
            session.virtual_replug()
        else:
            session.virtual_unplug()
        return self.status(session_id)

    def _require(self, session_id: int) -> _Running:
        running = self._running.get(session_id)
        if running is None:
            raise NotFoundError(f"there is no running live session {session_id}")
        return running

    # -- stop ----------------------------------------------------------------------------------
    def stop(self, session_id: int, *, actor_id: int | None) -> dict[str, Any]:
        """Stop the session and store everything it produced.

        The runtime stops first, stimulation first of all, then the recording (the open
        trial ends there too): nothing before it waits for the database, so a slow, locked or
        failing database cannot keep a stimulator running. What it leaves is stored after.
        """
        running = self._require(session_id)
        with self._stored:
            self._storing += 1
        try:
            return self._stop_and_store(session_id, running, actor_id)
        finally:
            with self._stored:
                self._storing -= 1
                self._stored.notify_all()

    def _stop_and_store(
        self, session_id: int, running: _Running, actor_id: int | None
    ) -> dict[str, Any]:
        outcome = running.session.stop()
        with self._lock:
            self._running.pop(session_id, None)
            ended = self._ended_stop_keys
            ended.update(dict.fromkeys(running.stop_keys, session_id))
            for old in list(ended)[: max(len(ended) - _ENDED_STOP_KEYS, 0)]:
                del ended[old]
            if self.stop_credentials is not None:
                self.stop_credentials.forget_stop_keys(running.stop_keys)
        running.hub.close()
        with self.store.session() as db:
            actor = db.get(User, actor_id) if actor_id is not None else None
            try:
                for mark in outcome.trials:  # the trial open at the stop ended with it
                    if mark.end_s is not None:
                        _store_trial_end(db, running, mark.index, mark.end_s, actor)
                return self._persist(db, actor, running, outcome)
            except Exception as err:
                # the runtime is stopped: whatever went wrong, the session must not stay "live"
                log.exception("storing live session %s failed", session_id)
                db.rollback()
                try:
                    session = store_sessions.get_session(db, session_id)
                    store_sessions.update_session(
                        db,
                        actor=actor,
                        session=session,
                        changes={
                            "status": SessionStatus.interrupted,
                            "ended_at": utcnow(),
                            "summary": {"error": f"storing the session failed: {err}"},
                        },
                    )
                except Exception:  # the database is down: the next start marks it (recover)
                    log.exception("marking live session %s interrupted failed", session_id)
                    db.rollback()
                # said as it is: the session did stop (before, the database's 503 said
                # "nothing was changed, try again", and a second stop answered 404)
                # the cause in the log only (a driver's text names hosts and users)
                why = (
                    "the database was unavailable"
                    if isinstance(err, DATABASE_ERRORS)
                    else "an error the server's log names"
                )
                raise NotStoredError(
                    f"the session was stopped and its stimulation is off, but storing it "
                    f"failed ({why}): its recording and stimulation log are kept on the server "
                    "and are stored when it next starts; tell the administrator"
                ) from err

    def _persist(
        self, db: Session, actor: User | None, running: _Running, outcome: LiveOutcome
    ) -> dict[str, Any]:
        session_id = running.session.session_id
        result: dict[str, Any] = {**outcome.status, "patient_id": running.patient_id}
        result.update(recording_id=None, reports=[], attenuation=[], notes=[])
        # a device that sent at another rate than the session's: every figure stored is off
        rate_warning = (outcome.status.get("source") or {}).get("rate_warning")
        if rate_warning:
            result["notes"].append(rate_warning)
        recording_id: int | None = None
        if outcome.recording_path is not None and outcome.recording_path.exists():
            try:
                rec = store_recordings.ingest_recording(
                    db,
                    recordings_dir=self.store.recordings_dir,
                    actor=actor,
                    file=outcome.recording_path,
                    original_name=outcome.recording_path.name,
                    source=RecordingSource.live,
                    patient_id=running.patient_id,
                    session_id=session_id,
                )
                recording_id = rec.id
            except RecordingError as err:
                db.rollback()
                if not (outcome.status.get("recording") or {}).get("samples"):
                    # nothing was recorded (no frame came): no file is left unregistered
                    outcome.recording_path.unlink(missing_ok=True)
                    result["notes"].append(
                        f"No samples were recorded, so nothing was stored: {err}"
                    )
                else:  # samples the store refused: the file stays where it is, and says so
                    result["notes"].append(
                        f"The recording could not be stored: {err}; its file is kept at "
                        f"{outcome.recording_path}"
                    )
        result["recording_id"] = recording_id
        # trials: attach the recording
        if recording_id is not None:
            result["notes"] += _attach_recording(db, actor, running.trial_ids, rec)
        # stimulation log
        if outcome.stimulation:
            samples = _stimulation_samples(outcome.stimulation, outcome.stimulation_header)
            store_events.add_stimulation_events(db, session_id=session_id, events=samples)
        # one report per trial
        trial_reports: dict[int, dict[str, Any]] = {}
        if recording_id is not None:
            for mark in outcome.trials:
                if mark.end_s is None:
                    continue
                try:
                    stored_trial = running.trial_ids.get(mark.index)
                    span = {} if stored_trial else {"start_s": mark.start_s, "end_s": mark.end_s}
                    request = reporting.prepare_report(
                        db, recording_id=recording_id, values=span, trial_id=stored_trial
                    )
                    report, _cached = reporting.create_report(
                        db,
                        recordings_dir=self.store.recordings_dir,
                        actor=actor,
                        request=request,
                        isolation=self.settings.report_isolation,
                    )
                except TremorLabError as err:  # a too-short trial, say: noted, not fatal
                    db.rollback()
                    result["notes"].append(f"Trial {mark.index} has no report: {err}")
                    continue
                result["reports"].append({"trial_index": mark.index, "report_id": report.id})
                trial_reports[mark.index] = report.result
        result["attenuation"] = _attenuation(outcome.trials, trial_reports)
        session = store_sessions.get_session(db, session_id)
        summary = {
            "recording_id": recording_id,
            "trials": [t.as_dict() for t in outcome.trials],
            "reports": result["reports"],
            "attenuation": result["attenuation"],
            "counters": outcome.status.get("counters"),
            "latency": outcome.status.get("latency"),
            "channel": outcome.status.get("channel"),
            "notes": result["notes"],
        }
        failed = outcome.status.get("state") == "failed"  # its worker or its process died
        if failed:
            summary["error"] = outcome.status.get("error")
        status = SessionStatus.interrupted if failed else SessionStatus.completed
        store_sessions.update_session(
            db,
            actor=actor,
            session=session,
            changes={"status": status, "ended_at": utcnow(), "summary": summary},
        )
        result["state"] = status.value
        journal_path(running.session.config.recording_path).unlink(missing_ok=True)  # stored
        wait_for_session_files(running.session.config.recording_path, 0.0)  # (its lock gone)
        return result


def _attach_recording(
    db: Session, actor: User | None, trial_ids: dict[int, int], recording: Recording
) -> list[str]:
    """Link each stored trial (runtime index -> trial id) to the session's ``recording``; a
    trial that starts where the recording ends (the session stopped within a sample period of
    its start) holds no sample: it stays without a recording, and the note returned says so
    (before, linking it failed, and the session was stored as interrupted)."""
    notes = []
    for index, trial_id in trial_ids.items():
        trial = store_sessions.get_trial(db, trial_id)
        if trial.start_s is not None and trial.start_s >= recording.duration_s:
            notes.append(
                f"Trial {index} holds no sample: it starts at {trial.start_s:.3f} s, where "
                f"the recording ends ({recording.duration_s:.3f} s)"
            )
            continue
        store_sessions.update_trial(
            db, actor=actor, trial=trial, changes={"recording_id": recording.id}
        )
    return notes


def _store_trial_end(
    db: Session, running: _Running, index: int, end_s: float, actor: User | None
) -> None:
    """``end_s`` as the end of the runtime's trial ``index`` in its stored trial, unless that
    has one already (or there is none)."""
    trial_id = running.trial_ids.get(index)
    if trial_id is None:
        return
    trial = store_sessions.get_trial(db, trial_id)
    if trial.end_s is None:
        end_s = max(end_s, (trial.start_s or 0.0) + 1e-3)
        store_sessions.update_trial(db, actor=actor, trial=trial, changes={"end_s": end_s})


_DEFAULT_STIMULATION_HZ = PatientConfig().frequency_hz


def _stimulation_samples(
    records: Sequence[SafetyRecord], header: JournalHeader
) -> list[store_events.StimulationSample]:
    """The safety layer's log as stored stimulation events: ``time_s`` from the session start
    (``header.started_monotonic_s`` on the records' clock), ``at`` the UTC instant (the same
    time on the wall clock: compare it with the recording's ``start_time`` to place an event in
    the recording), ``frequency_hz`` the frequency the device was started at (a journal written
    before the header held it: the patient configuration's default)."""
    t0 = header.started_monotonic_s
    frequency_hz = (
        header.frequency_hz if header.frequency_hz is not None else _DEFAULT_STIMULATION_HZ
    )
    out: list[store_events.StimulationSample] = []
    for rec in records:
        if rec.kind not in ("arm", "update", "stop", "estop", "fault", "reset"):
            continue  # keep-alives carry no change
        time_s = max(rec.time_s - t0, 0.0)
        at = header.started_at + timedelta(seconds=time_s) if header.started_at else None
        for ch, charge in zip(rec.channels, rec.charge_per_phase_uc, strict=False):
            out.append(
                store_events.StimulationSample(
                    time_s=time_s,
                    channel=str(ch.channel),
                    current_ma=float(ch.current_ma),
                    pulse_width_us=float(ch.pulse_width_us),
                    frequency_hz=frequency_hz,
                    kind=rec.kind,
                    reason=rec.message or None,
                    at=at,
                    charge_uc=float(charge),
                )
            )
    return out


def _attenuation(
    trials: tuple[TrialMark, ...], reports: dict[int, dict[str, Any]]
) -> list[dict[str, Any]]:
    """FES trials against the baseline trial of the same task, both ways (Table II).

    ``power_pct = 100 (1 − P_fes / P_baseline)`` with the tracker's mean P over each trial (after
    its settling time); ``spectral_pct`` the same with the trial reports' PSD of the dominant
    spectrum integrated over ±1 Hz around the baseline's peak (Elble's spectral method);
    ``notes`` what makes the figure less than it looks (:func:`_contamination`).
    """
    out: list[dict[str, Any]] = []
    for fes in trials:
        if fes.condition.lower() != "fes":
            continue
        baselines = [
            t
            for t in trials
            if t.task == fes.task and t.condition.lower() == "baseline" and t.end_s is not None
        ]
        earlier = [t for t in baselines if t.index < fes.index]
        candidates = earlier or baselines
        if not candidates:
            continue
        base = candidates[-1]
        row: dict[str, Any] = {
            "trial_index": fes.index,
            "baseline_trial_index": base.index,
            "task": fes.task,
            "power_pct": None,
            "spectral_pct": None,
            "notes": _contamination(fes, base),
        }
        p_fes, p_base = fes.mean_tremor_power, base.mean_tremor_power
        if p_fes is not None and p_base:
            row["power_pct"] = 100.0 * (1.0 - p_fes / p_base)
        rf, rb = reports.get(fes.index), reports.get(base.index)
        if rf and rb:
            f0 = (rb.get("dominant") or {}).get("peak_frequency_hz")
            bf, bb = _dominant_band_power(rf, f0), _dominant_band_power(rb, f0)
            if bf is not None and bb:
                row["spectral_pct"] = 100.0 * (1.0 - bf / bb)
        out.append(row)
    return out


def _contamination(fes: TrialMark, base: TrialMark) -> list[str]:
    """What makes an attenuation figure less than it looks: stimulation during the baseline
    trial, or off for part of the FES trial (an e-stop, a stop, the controller's suspension
    below its threshold, an unplugged sensor). Shares over the trials' samples after their
    settling time."""
    notes = []
    on_base, on_fes = base.stimulated_fraction, fes.stimulated_fraction
    if on_base:
        notes.append(f"stimulation was on for {100 * on_base:.0f} % of baseline trial {base.index}")
    if on_fes is not None and on_fes < 0.95:
        notes.append(f"stimulation was on for only {100 * on_fes:.0f} % of trial {fes.index}")
    return notes


def _dominant_band_power(report: dict[str, Any], f0: float | None) -> float | None:
    if f0 is None or not math.isfinite(f0):
        return None
    spectra = report.get("spectra") or {}
    name = (report.get("dominant") or {}).get("channel")
    psd = (spectra.get("psd") or {}).get(name)
    freqs = spectra.get("frequency_hz")
    if not psd or not freqs:
        return None
    import numpy as np

    from tremorlab.signals import band_power

    f = np.array(freqs, dtype=np.float64)
    p = np.array([v if v is not None else 0.0 for v in psd], dtype=np.float64)
    return band_power(f, p, (f0 - 1.0, f0 + 1.0))


@contextmanager
def running_manager(
    store: Store,
    settings: Settings,
    loop: asyncio.AbstractEventLoop,
    *,
    stop_credentials: StopCredentials | None = None,
) -> Iterator[LiveManager]:
    """The manager for a lifespan: recovers interrupted sessions, stops all at the end."""
    manager = LiveManager(store, settings, loop, stop_credentials=stop_credentials)
    recovered = manager.recover()
    if recovered:
        log.warning("marked interrupted live sessions: %s", recovered)
    try:
        yield manager
    finally:
        manager.shutdown()
