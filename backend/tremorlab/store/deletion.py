"""Explicit, audited deletes.

Deleting a record that others depend on is refused (409) unless the caller asks for the cascade;
then the dependents go with it, in one unit of work, and the audit event lists every id. Records
that only point at the deleted one without belonging to it (a trial marking a span of a deleted
recording, a report made for a deleted trial) are detached, not deleted. Files (recordings,
rendered reports) are removed after the commit, so a failed delete leaves everything in place.

A dependent committed by another request after the delete collected them (a report computed
meanwhile, a recording uploaded into the session) fails the delete's foreign keys, and a row
another request deleted meanwhile (the same record, deleted twice at once) is not there to
delete: the delete is then rolled back and made again, so that the cascade takes that one too
(or, without cascade, is refused for it with 409), and a record already gone is 404, not a
second delete in the audit trail.
"""

import functools
import logging
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Concatenate, ParamSpec

from sqlalchemy import CursorResult, delete, func, or_, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session
from sqlalchemy.orm.exc import ObjectDeletedError

from tremorlab.store import audit
from tremorlab.store.errors import ConflictError, NotFoundError
from tremorlab.store.models import (
    ClinicalSession,
    Patient,
    Recording,
    Report,
    StimulationEvent,
    TmdRecommendation,
    Trial,
    User,
)

__all__ = [
    "Deletion",
    "delete_patient",
    "delete_recording",
    "delete_report",
    "delete_session",
    "delete_trial",
]

log = logging.getLogger(__name__)


@dataclass
class Deletion:
    """What a delete removed: ids per entity, log rows counted (``stimulation_events``: a
    closed-loop session logs tens of thousands, one per output change), and the files to remove
    once committed."""

    entity: str
    id: int
    deleted: dict[str, list[int]] = field(default_factory=dict)
    counted: dict[str, int] = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)

    def counts(self) -> dict[str, int]:
        return {k: len(v) for k, v in self.deleted.items() if v}


def _ids(db: Session, query: Any) -> list[int]:
    return [int(i) for i in db.scalars(query)]


def _refuse(what: str, dependents: dict[str, list[int] | int]) -> None:
    """Refuse the delete while any dependents exist (ids, or a count of log rows)."""
    found = {k: v if isinstance(v, int) else len(v) for k, v in dependents.items() if v}
    if found:
        listed = ", ".join(f"{k} ({n})" for k, n in found.items())
        raise ConflictError(f"{what} still has {listed}: delete those first or pass cascade=true")


def _refuse_live(what: str, session_ids: Sequence[int], live: Collection[int]) -> None:
    """A session running live cannot lose its row or trials: its stop stores the recording,
    the trials' ends and the stimulation log there (before, a delete went through, the stop
    answered 404 and the recording was left unregistered in ``recordings/live/``)."""
    running = sorted(i for i in session_ids if i in live)
    if running:
        raise ConflictError(
            f"cannot delete {what} while live session {running[0]} runs: stop it first "
            f"(POST /api/v1/live/sessions/{running[0]}/stop)"
        )


class _ChangedMeanwhileError(Exception):
    """A delete removed other rows than it had collected: another request deleted (or added)
    some of them after they were collected."""


def _delete(db: Session, statement: Any, expected: int) -> None:
    """Run a collected delete, which must remove exactly the ``expected`` rows."""
    done = db.execute(statement)
    if not isinstance(done, CursorResult) or done.rowcount != expected:
        raise _ChangedMeanwhileError


def _finish(
    db: Session,
    *,
    actor: User | None,
    result: Deletion,
    snapshot: dict[str, Any],
    recordings_dir: Path,
    reports_dir: Path,
) -> Deletion:
    """Delete the collected ids (children first), audit, commit, then remove the files."""
    ids = result.deleted
    report_ids = ids.get("reports", [])
    recording_ids = ids.get("recordings", [])
    trial_ids = ids.get("trials", [])
    session_ids = ids.get("sessions", [])
    # what goes with them is named too (the answer and the audit event list every id deleted):
    # the reports' TMD recommendations; the sessions' stimulation log is counted
    if report_ids:
        ids["tmd_recommendations"] = _ids(
            db,
            select(TmdRecommendation.id)
            .where(TmdRecommendation.report_id.in_(report_ids))
            .order_by(TmdRecommendation.id),
        )
    if session_ids:
        logged = db.scalar(
            select(func.count())
            .select_from(StimulationEvent)
            .where(StimulationEvent.session_id.in_(session_ids))
        )
        if logged:
            result.counted["stimulation_events"] = int(logged)
    files: list[Path] = []
    if report_ids:
        for html, pdf in db.execute(
            select(Report.html_path, Report.pdf_path).where(Report.id.in_(report_ids))
        ):
            files += [reports_dir / p for p in (html, pdf) if p]
        _delete(
            db,
            delete(TmdRecommendation).where(TmdRecommendation.report_id.in_(report_ids)),
            len(ids["tmd_recommendations"]),
        )
    if trial_ids:
        db.execute(update(Report).where(Report.trial_id.in_(trial_ids)).values(trial_id=None))
    if report_ids:
        _delete(db, delete(Report).where(Report.id.in_(report_ids)), len(report_ids))
    if recording_ids:
        db.execute(
            update(Trial).where(Trial.recording_id.in_(recording_ids)).values(recording_id=None)
        )
        files += [
            recordings_dir / p
            for p in db.scalars(select(Recording.path).where(Recording.id.in_(recording_ids)))
        ]
    if trial_ids:
        _delete(db, delete(Trial).where(Trial.id.in_(trial_ids)), len(trial_ids))
    if recording_ids:
        _delete(db, delete(Recording).where(Recording.id.in_(recording_ids)), len(recording_ids))
    if session_ids:
        _delete(
            db,
            delete(StimulationEvent).where(StimulationEvent.session_id.in_(session_ids)),
            result.counted.get("stimulation_events", 0),
        )
        _delete(
            db, delete(ClinicalSession).where(ClinicalSession.id.in_(session_ids)), len(session_ids)
        )
    if result.entity == "patient":
        _delete(db, delete(Patient).where(Patient.id == result.id), 1)
    cascade = {k: v for k, v in ids.items() if v and k != f"{result.entity}s"}
    audit.record(
        db,
        actor=actor,
        action="delete",
        entity=result.entity,
        entity_id=result.id,
        detail={
            "record": snapshot,
            "cascade": cascade,
            **({"counted": result.counted} if result.counted else {}),
        },
    )
    db.commit()
    for path in files:
        try:
            path.unlink(missing_ok=True)
        except OSError as err:  # the rows are gone; a leftover file is only disk space
            log.warning("could not remove %s after deleting it: %s", path, err)
    result.files = files
    result.deleted = {k: v for k, v in ids.items() if v}
    return result


P = ParamSpec("P")
_ATTEMPTS = 3


def _again_if_added_meanwhile(
    fn: Callable[Concatenate[Session, P], Deletion],
) -> Callable[Concatenate[Session, P], Deletion]:
    """Make the delete again (a few times) when its foreign keys fail: another request
    committed a dependent after this one collected them (before, an IntegrityError: a 500)."""
    entity = fn.__name__.removeprefix("delete_")

    @functools.wraps(fn)
    def again(db: Session, /, *args: P.args, **kwargs: P.kwargs) -> Deletion:
        record_id = getattr(kwargs.get(entity), "id", None)  # read before a rollback expires it
        for _attempt in range(_ATTEMPTS):
            try:
                return fn(db, *args, **kwargs)
            except (IntegrityError, _ChangedMeanwhileError):
                db.rollback()
                log.info("%s %s changed while being deleted: again", entity, record_id)
            except ObjectDeletedError:  # refreshed after that rollback: deleted by another
                db.rollback()
                raise NotFoundError(f"{entity} {record_id} was deleted meanwhile") from None
        raise ConflictError(
            f"{entity} {record_id} kept getting new records while it was being deleted: "
            "nothing was deleted, try again"
        )

    return again


def _recording_children(db: Session, recording_ids: Sequence[int]) -> list[int]:
    if not recording_ids:
        return []
    return _ids(db, select(Report.id).where(Report.recording_id.in_(recording_ids)))


@_again_if_added_meanwhile
def delete_patient(
    db: Session,
    *,
    actor: User | None,
    patient: Patient,
    cascade: bool,
    recordings_dir: Path,
    reports_dir: Path,
    live: Collection[int] = (),
) -> Deletion:
    """Delete a patient (with ``cascade``: its sessions, trials, recordings and reports);
    refused while one of its sessions runs live (ids in ``live``)."""
    sessions = _ids(db, select(ClinicalSession.id).where(ClinicalSession.patient_id == patient.id))
    _refuse_live(f"patient {patient.id}", sessions, live)
    recordings = _ids(
        db,
        select(Recording.id).where(
            or_(Recording.patient_id == patient.id, Recording.session_id.in_(sessions))
        ),
    )
    if not cascade:
        _refuse(f"patient {patient.id}", {"sessions": sessions, "recordings": recordings})
    trials = _ids(db, select(Trial.id).where(Trial.session_id.in_(sessions))) if sessions else []
    result = Deletion("patient", patient.id)
    result.deleted = {
        "patients": [patient.id],
        "sessions": sessions,
        "trials": trials,
        "recordings": recordings,
        "reports": _recording_children(db, recordings),
    }
    snap = audit.snapshot(patient)
    return _finish(
        db,
        actor=actor,
        result=result,
        snapshot=snap,
        recordings_dir=recordings_dir,
        reports_dir=reports_dir,
    )


@_again_if_added_meanwhile
def delete_session(
    db: Session,
    *,
    actor: User | None,
    session: ClinicalSession,
    cascade: bool,
    recordings_dir: Path,
    reports_dir: Path,
    live: Collection[int] = (),
) -> Deletion:
    """Delete a session (with ``cascade``: its trials, recordings, reports, stimulation events);
    refused while it runs live (its id in ``live``)."""
    _refuse_live(f"session {session.id}", [session.id], live)
    trials = _ids(db, select(Trial.id).where(Trial.session_id == session.id))
    recordings = _ids(db, select(Recording.id).where(Recording.session_id == session.id))
    # counted, not listed (as _finish counts what a cascade takes): tens of thousands of rows
    events = int(
        db.scalar(
            select(func.count())
            .select_from(StimulationEvent)
            .where(StimulationEvent.session_id == session.id)
        )
        or 0
    )
    if not cascade:
        _refuse(
            f"session {session.id}",
            {"trials": trials, "recordings": recordings, "stimulation events": events},
        )
    result = Deletion("session", session.id)
    result.deleted = {
        "sessions": [session.id],
        "trials": trials,
        "recordings": recordings,
        "reports": _recording_children(db, recordings),
    }
    return _finish(
        db,
        actor=actor,
        result=result,
        snapshot=audit.snapshot(session),
        recordings_dir=recordings_dir,
        reports_dir=reports_dir,
    )


@_again_if_added_meanwhile
def delete_trial(
    db: Session,
    *,
    actor: User | None,
    trial: Trial,
    recordings_dir: Path,
    reports_dir: Path,
    live: Collection[int] = (),
) -> Deletion:
    """Delete a trial (reports made for it stay, detached: they are reports of the recording);
    refused while its session runs live (ids in ``live``)."""
    _refuse_live(f"trial {trial.id}", [trial.session_id], live)
    result = Deletion("trial", trial.id)
    result.deleted = {"trials": [trial.id]}
    return _finish(
        db,
        actor=actor,
        result=result,
        snapshot=audit.snapshot(trial),
        recordings_dir=recordings_dir,
        reports_dir=reports_dir,
    )


@_again_if_added_meanwhile
def delete_recording(
    db: Session,
    *,
    actor: User | None,
    recording: Recording,
    cascade: bool,
    recordings_dir: Path,
    reports_dir: Path,
) -> Deletion:
    """Delete a recording and its file (with ``cascade``: its reports)."""
    reports = _recording_children(db, [recording.id])
    if not cascade:
        _refuse(f"recording {recording.id}", {"reports": reports})
    result = Deletion("recording", recording.id)
    result.deleted = {"recordings": [recording.id], "reports": reports}
    return _finish(
        db,
        actor=actor,
        result=result,
        snapshot=audit.snapshot(recording, exclude=("channels",)),
        recordings_dir=recordings_dir,
        reports_dir=reports_dir,
    )


@_again_if_added_meanwhile
def delete_report(
    db: Session,
    *,
    actor: User | None,
    report: Report,
    cascade: bool,
    recordings_dir: Path,
    reports_dir: Path,
) -> Deletion:
    """Delete a report and its renderings (with ``cascade``: its TMD recommendations)."""
    tmds = _ids(db, select(TmdRecommendation.id).where(TmdRecommendation.report_id == report.id))
    if not cascade:
        _refuse(f"report {report.id}", {"TMD recommendations": tmds})
    result = Deletion("report", report.id)
    result.deleted = {"reports": [report.id], "tmd_recommendations": tmds}
    return _finish(
        db,
        actor=actor,
        result=result,
        snapshot=audit.snapshot(report, exclude=("result", "params")),
        recordings_dir=recordings_dir,
        reports_dir=reports_dir,
    )
