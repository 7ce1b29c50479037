"""Clinical sessions (one visit of a patient) and the trials inside them."""

from collections.abc import Mapping
from datetime import datetime
from typing import Any

from sqlalchemy import Select, exists, select
from sqlalchemy.orm import Session

from tremorlab.store import audit
from tremorlab.store.enums import SessionStatus, Side, Task
from tremorlab.store.errors import InvalidInputError
from tremorlab.store.models import ClinicalSession, Patient, Recording, Trial, User
from tremorlab.store.pagination import Page, paginate
from tremorlab.store.records import apply_changes, fetch
from tremorlab.store.types import as_utc, utcnow

__all__ = [
    "SESSION_FIELDS",
    "TRIAL_FIELDS",
    "create_session",
    "create_trial",
    "discard_unstarted_session",
    "get_session",
    "get_trial",
    "list_sessions",
    "list_trials",
    "update_session",
    "update_trial",
]

SESSION_FIELDS = (
    "clinician_id",
    "started_at",
    "ended_at",
    "status",
    "device",
    "notes",
    "summary",
)
TRIAL_FIELDS = (
    "recording_id",
    "task",
    "task_label",
    "side",
    "condition",
    "start_s",
    "end_s",
    "notes",
)


def _check_times(started_at: datetime, ended_at: datetime | None) -> None:
    if ended_at is not None and as_utc(ended_at) < as_utc(started_at):
        raise InvalidInputError(
            f"a session cannot end ({as_utc(ended_at).isoformat()}) before it starts "
            f"({as_utc(started_at).isoformat()})"
        )


def _check_clinician(db: Session, clinician_id: int | None) -> None:
    if clinician_id is not None:
        fetch(db, User, clinician_id, "user")


def create_session(
    db: Session,
    *,
    actor: User | None,
    patient_id: int,
    status: SessionStatus = SessionStatus.completed,
    clinician_id: int | None = None,
    started_at: datetime | None = None,
    ended_at: datetime | None = None,
    device: str | None = None,
    notes: str | None = None,
) -> ClinicalSession:
    """Create a session of an existing patient (the clinician defaults to ``actor``).

    Raises
    ------
    NotFoundError
        No such patient or clinician.
    InvalidInputError
        An end before the start.
    """
    fetch(db, Patient, patient_id, "patient")
    if clinician_id is None and actor is not None:
        clinician_id = actor.id
    _check_clinician(db, clinician_id)
    start = as_utc(started_at) if started_at is not None else utcnow()
    _check_times(start, ended_at)
    session = ClinicalSession(
        patient_id=patient_id,
        clinician_id=clinician_id,
        started_at=start,
        ended_at=as_utc(ended_at) if ended_at is not None else None,
        status=SessionStatus(status),
        device=device,
        notes=notes,
    )
    db.add(session)
    db.flush()
    audit.record(
        db,
        actor=actor,
        action="create",
        entity="session",
        entity_id=session.id,
        detail={"patient_id": patient_id, "status": session.status},
    )
    db.commit()
    return session


def discard_unstarted_session(
    db: Session, *, actor: User | None, session: ClinicalSession, reason: str
) -> None:
    """Remove a live session's row whose start failed (it holds nothing yet), audited with why:
    the trail then reads "create, delete" for that id, not a session that never ended."""
    audit.record(
        db,
        actor=actor,
        action="delete",
        entity="session",
        entity_id=session.id,
        detail={"patient_id": session.patient_id, "reason": reason[:300]},
    )
    db.delete(session)
    db.commit()


def get_session(db: Session, session_id: int) -> ClinicalSession:
    return fetch(db, ClinicalSession, session_id, "session")


def list_sessions(
    db: Session,
    *,
    limit: int,
    offset: int,
    patient_id: int | None = None,
    clinician_id: int | None = None,
    status: SessionStatus | None = None,
    task: Task | None = None,
    since: datetime | None = None,
    until: datetime | None = None,
) -> Page[ClinicalSession]:
    """Sessions, newest first; ``task``: sessions with at least one trial of that task."""
    query: Select[ClinicalSession] = select(ClinicalSession)
    if patient_id is not None:
        query = query.where(ClinicalSession.patient_id == patient_id)
    if clinician_id is not None:
        query = query.where(ClinicalSession.clinician_id == clinician_id)
    if status is not None:
        query = query.where(ClinicalSession.status == status)
    if since is not None:
        query = query.where(ClinicalSession.started_at >= as_utc(since))
    if until is not None:
        query = query.where(ClinicalSession.started_at < as_utc(until))
    if task is not None:
        query = query.where(
            exists().where(Trial.session_id == ClinicalSession.id, Trial.task == task)
        )
    query = query.order_by(ClinicalSession.started_at.desc(), ClinicalSession.id.desc())
    return paginate(db, query, limit=limit, offset=offset)


def update_session(
    db: Session, *, actor: User | None, session: ClinicalSession, changes: Mapping[str, Any]
) -> ClinicalSession:
    """Change some fields of a session (audited)."""
    if "started_at" in changes and changes["started_at"] is None:
        raise InvalidInputError("a session's start cannot be removed")
    if "status" in changes and changes["status"] is None:
        raise InvalidInputError("a session's status cannot be removed")
    _check_clinician(db, changes.get("clinician_id"))
    _check_times(
        changes.get("started_at", session.started_at), changes.get("ended_at", session.ended_at)
    )
    apply_changes(db, session, changes, allowed=SESSION_FIELDS, actor=actor, entity="session")
    db.commit()
    return session


# --- trials ---------------------------------------------------------------------------------------
def _check_trial(
    db: Session,
    *,
    session_id: int,
    recording_id: int | None,
    start_s: float | None,
    end_s: float | None,
) -> None:
    if start_s is not None and start_s < 0:
        raise InvalidInputError(f"a trial cannot start before 0 s, not at {start_s} s")
    if start_s is not None and end_s is not None and end_s <= start_s:
        raise InvalidInputError(
            f"a trial must end after it starts: {start_s} s to {end_s} s is empty"
        )
    if recording_id is not None:
        recording = fetch(db, Recording, recording_id, "recording")
        if recording.session_id not in (None, session_id):
            raise InvalidInputError(
                f"recording {recording_id} belongs to session {recording.session_id}, "
                f"not to session {session_id}"
            )
        if start_s is not None and start_s >= recording.duration_s:
            raise InvalidInputError(
                f"the trial starts at {start_s} s but recording {recording_id} lasts "
                f"{recording.duration_s:.3f} s"
            )


def create_trial(
    db: Session,
    *,
    actor: User | None,
    session_id: int,
    task: Task,
    recording_id: int | None = None,
    task_label: str | None = None,
    side: Side | None = None,
    condition: str = "baseline",
    start_s: float | None = None,
    end_s: float | None = None,
    notes: str | None = None,
) -> Trial:
    """Create a trial in an existing session.

    Raises
    ------
    NotFoundError
        No such session or recording.
    InvalidInputError
        An empty time span, or a recording of another session.
    """
    fetch(db, ClinicalSession, session_id, "session")
    _check_trial(db, session_id=session_id, recording_id=recording_id, start_s=start_s, end_s=end_s)
    trial = Trial(
        session_id=session_id,
        recording_id=recording_id,
        task=Task(task),
        task_label=task_label,
        side=Side(side) if side is not None else None,
        condition=condition,
        start_s=start_s,
        end_s=end_s,
        notes=notes,
    )
    db.add(trial)
    db.flush()
    audit.record(
        db,
        actor=actor,
        action="create",
        entity="trial",
        entity_id=trial.id,
        detail={"session_id": session_id, "task": trial.task, "condition": condition},
    )
    db.commit()
    return trial


def get_trial(db: Session, trial_id: int) -> Trial:
    return fetch(db, Trial, trial_id, "trial")


def list_trials(
    db: Session,
    *,
    limit: int,
    offset: int,
    session_id: int | None = None,
    patient_id: int | None = None,
    recording_id: int | None = None,
    task: Task | None = None,
    condition: str | None = None,
    side: Side | None = None,
) -> Page[Trial]:
    """Trials in session order, filtered."""
    query: Select[Trial] = select(Trial)
    if patient_id is not None:
        query = query.join(ClinicalSession, ClinicalSession.id == Trial.session_id).where(
            ClinicalSession.patient_id == patient_id
        )
    if session_id is not None:
        query = query.where(Trial.session_id == session_id)
    if recording_id is not None:
        query = query.where(Trial.recording_id == recording_id)
    if task is not None:
        query = query.where(Trial.task == task)
    if condition is not None:
        query = query.where(Trial.condition == condition)
    if side is not None:
        query = query.where(Trial.side == side)
    query = query.order_by(Trial.session_id, Trial.id)
    return paginate(db, query, limit=limit, offset=offset)


def update_trial(
    db: Session, *, actor: User | None, trial: Trial, changes: Mapping[str, Any]
) -> Trial:
    """Change some fields of a trial (audited)."""
    for key in ("task", "condition"):
        if key in changes and changes[key] is None:
            raise InvalidInputError(f"a trial's {key} cannot be removed")
    _check_trial(
        db,
        session_id=trial.session_id,
        recording_id=changes.get("recording_id", trial.recording_id),
        start_s=changes.get("start_s", trial.start_s),
        end_s=changes.get("end_s", trial.end_s),
    )
    apply_changes(db, trial, changes, allowed=TRIAL_FIELDS, actor=actor, entity="trial")
    db.commit()
    return trial
