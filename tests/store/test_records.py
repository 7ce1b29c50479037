"""Patients, sessions and trials: validation, filters, pagination, audited updates."""

from datetime import UTC, datetime, timedelta

import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session

from tremorlab.store import (
    ConflictError,
    InvalidInputError,
    NotFoundError,
    Role,
    SessionStatus,
    Side,
    Store,
    Task,
    events,
    patients,
    sessions,
    users,
)
from tremorlab.store.events import StimulationSample
from tremorlab.store.models import AuditEvent, Patient, User

T0 = datetime(2025, 3, 1, 9, 0, tzinfo=UTC)


@pytest.fixture
def clinician(db: Session) -> User:
    return users.create_user(
        db, actor=None, username="dr.lee", password="long enough", role=Role.clinician
    )


def test_patient_fields_are_checked_and_codes_unique(db: Session, clinician: User) -> None:
    p = patients.create_patient(
        db, actor=clinician, code="PD-001", year_of_birth=1950, body_mass_kg=72.5, height_m=1.74
    )
    assert (p.body_mass_kg, p.height_m, p.sex.value, p.dominant_hand.value) == (
        72.5,
        1.74,
        "unknown",
        "unknown",
    )
    with pytest.raises(ConflictError, match="'PD-001' is taken"):
        patients.create_patient(db, actor=clinician, code="PD-001")
    with pytest.raises(InvalidInputError, match="not a valid patient code"):
        patients.create_patient(db, actor=clinician, code="Jane Doe")
    with pytest.raises(InvalidInputError, match="body mass must be 1-500 kg, not 0.2 kg"):
        patients.create_patient(db, actor=clinician, code="PD-002", body_mass_kg=0.2)
    with pytest.raises(InvalidInputError, match="height must be 0.3-2.8 m, not 174 m"):
        patients.create_patient(db, actor=clinician, code="PD-002", height_m=174)
    with pytest.raises(InvalidInputError, match="year of birth"):
        patients.create_patient(db, actor=clinician, code="PD-002", year_of_birth=1800)


def test_updates_are_audited_field_by_field(db: Session, clinician: User) -> None:
    p = patients.create_patient(db, actor=clinician, code="PD-001", diagnosis="ET")
    patients.update_patient(
        db, actor=clinician, patient=p, changes={"diagnosis": "PD", "notes": None}
    )
    event = db.scalar(select(AuditEvent).where(AuditEvent.action == "update"))
    assert event is not None
    assert (event.entity, event.entity_id, event.username) == ("patient", p.id, "dr.lee")
    assert event.detail == {"changes": {"diagnosis": ["ET", "PD"]}}
    with pytest.raises(InvalidInputError, match="cannot change id of a patient"):
        patients.update_patient(db, actor=clinician, patient=p, changes={"id": 7})


def test_the_code_prefix_search_ignores_case_on_every_backend(db: Session, clinician: User) -> None:
    """``q`` matched "PD-7" for "pd" on SQLite (LIKE ignores ASCII case there) but not on
    PostgreSQL (LIKE is case-sensitive): the same request found other patients."""
    for code in ("PD-7", "pd-8", "Pd_9", "ET-1"):
        patients.create_patient(db, actor=clinician, code=code)
    codes = [p.code for p in patients.list_patients(db, limit=50, offset=0, q="pd").items]
    assert sorted(codes) == ["PD-7", "Pd_9", "pd-8"]
    codes = [p.code for p in patients.list_patients(db, limit=50, offset=0, q="PD-").items]
    assert sorted(codes) == ["PD-7", "pd-8"]  # '-' and '_' are literal, not wildcards
    assert patients.list_patients(db, limit=50, offset=0, q="et-1").total == 1


def test_searches_ignore_the_case_of_any_letter_on_every_backend(
    db: Session, clinician: User
) -> None:
    """SQLite's lower() folds ASCII only: "état" found "État parkinsonien" on PostgreSQL and
    not on SQLite."""
    patients.create_patient(db, actor=clinician, code="ET-1", diagnosis="État parkinsonien")
    patients.create_patient(db, actor=clinician, code="PD-1", diagnosis="Parkinson")
    found = patients.list_patients(db, limit=50, offset=0, diagnosis="état").items
    assert [p.code for p in found] == ["ET-1"]
    assert patients.list_patients(db, limit=50, offset=0, diagnosis="ÉTAT").total == 1
    assert patients.list_patients(db, limit=50, offset=0, diagnosis="PARKIN").total == 2


def test_session_needs_an_existing_patient_and_a_sane_span(db: Session, clinician: User) -> None:
    with pytest.raises(NotFoundError, match="there is no patient 99"):
        sessions.create_session(db, actor=clinician, patient_id=99)
    p = patients.create_patient(db, actor=clinician, code="PD-001")
    with pytest.raises(InvalidInputError, match="cannot end"):
        sessions.create_session(
            db, actor=clinician, patient_id=p.id, started_at=T0, ended_at=T0 - timedelta(1)
        )
    s = sessions.create_session(db, actor=clinician, patient_id=p.id, started_at=T0)
    assert s.clinician_id == clinician.id and s.status == SessionStatus.completed
    assert s.started_at == T0


def test_sessions_filter_and_paginate(db: Session, clinician: User) -> None:
    a = patients.create_patient(db, actor=clinician, code="A")
    b = patients.create_patient(db, actor=clinician, code="B")
    made = []
    for day in range(10):
        made.append(
            sessions.create_session(
                db,
                actor=clinician,
                patient_id=(a if day % 2 else b).id,
                started_at=T0 + timedelta(days=day),
                status=SessionStatus.live if day == 9 else SessionStatus.completed,
            )
        )
    sessions.create_trial(db, actor=clinician, session_id=made[3].id, task=Task.postural)
    page = sessions.list_sessions(db, limit=4, offset=0)
    assert page.total == 10 and [s.id for s in page.items] == [s.id for s in made[::-1][:4]]
    page2 = sessions.list_sessions(db, limit=4, offset=8)
    assert [s.id for s in page2.items] == [made[1].id, made[0].id]
    only_a = sessions.list_sessions(db, limit=50, offset=0, patient_id=a.id)
    assert only_a.total == 5 and all(s.patient_id == a.id for s in only_a.items)
    assert sessions.list_sessions(db, limit=50, offset=0, status=SessionStatus.live).total == 1
    window = sessions.list_sessions(
        db, limit=50, offset=0, since=T0 + timedelta(days=2), until=T0 + timedelta(days=5)
    )
    assert [s.id for s in window.items] == [made[4].id, made[3].id, made[2].id]
    by_task = sessions.list_sessions(db, limit=50, offset=0, task=Task.postural)
    assert [s.id for s in by_task.items] == [made[3].id]
    with pytest.raises(InvalidInputError, match="limit must be between 1 and 500, not 0"):
        sessions.list_sessions(db, limit=0, offset=0)


def test_trials_have_a_task_and_a_sane_span(db: Session, clinician: User) -> None:
    p = patients.create_patient(db, actor=clinician, code="PD-001")
    s = sessions.create_session(db, actor=clinician, patient_id=p.id)
    t = sessions.create_trial(
        db,
        actor=clinician,
        session_id=s.id,
        task=Task.rest,
        side=Side.left,
        condition="fes",
        start_s=10,
        end_s=40,
    )
    assert (t.task, t.side, t.condition, t.start_s, t.end_s) == (
        Task.rest,
        Side.left,
        "fes",
        10,
        40,
    )
    with pytest.raises(InvalidInputError, match="must end after it starts"):
        sessions.create_trial(
            db, actor=clinician, session_id=s.id, task=Task.rest, start_s=5, end_s=5
        )
    with pytest.raises(NotFoundError, match="there is no recording 42"):
        sessions.create_trial(db, actor=clinician, session_id=s.id, task=Task.rest, recording_id=42)
    sessions.update_trial(db, actor=clinician, trial=t, changes={"end_s": 60})
    assert t.end_s == 60
    with pytest.raises(InvalidInputError, match="must end after it starts"):
        sessions.update_trial(db, actor=clinician, trial=t, changes={"end_s": 1})
    found = sessions.list_trials(db, limit=10, offset=0, patient_id=p.id, condition="fes")
    assert [x.id for x in found.items] == [t.id]


def test_a_long_stop_reason_is_stored_cut_to_its_column(db: Session, clinician: User) -> None:
    # a stop the device confirmed on neither attempt joins both errors: 338 characters on a
    # noisy line, which PostgreSQL refused (the column holds 300), losing the whole log
    p = patients.create_patient(db, actor=clinician, code="PD-LONG")
    s = sessions.create_session(db, actor=clinician, patient_id=p.id, started_at=T0)
    reason = "the device did not confirm the stop (" + "no acknowledgement; " * 20 + ")"
    assert len(reason) > 300
    sample = StimulationSample(
        time_s=1.0,
        channel="1",
        current_ma=0.0,
        pulse_width_us=0.0,
        frequency_hz=30.0,
        kind="fault",
        reason=reason,
    )
    assert events.add_stimulation_events(db, session_id=s.id, events=[sample]) == 1
    [stored] = events.list_stimulation_events(db, session_id=s.id, limit=10, offset=0).items
    assert stored.reason is not None and len(stored.reason) == 300
    assert stored.reason == reason[:299] + "…"


def _code_taken_meanwhile(
    monkeypatch: pytest.MonkeyPatch, store: Store, patient_id: int | None = None
) -> None:
    """Another request takes the code right after this one checked it was free (once)."""
    original = patients._code_taken
    pending = [True]

    def checked_then_taken(db: Session, code: str, *, other_than: int | None = None) -> bool:
        taken = original(db, code, other_than=other_than)
        if pending:
            pending.clear()
            with store.session() as other:
                patients.create_patient(other, actor=None, code=code)
        return taken

    monkeypatch.setattr(patients, "_code_taken", checked_then_taken)


def test_a_code_taken_by_a_concurrent_request_is_a_conflict(
    db: Session, store: Store, clinician: User, monkeypatch: pytest.MonkeyPatch
) -> None:
    existing = patients.create_patient(db, actor=clinician, code="PD-001")
    _code_taken_meanwhile(monkeypatch, store)
    # before: the insert failed the unique code and the IntegrityError was a 500
    with pytest.raises(ConflictError, match="'PD-777' is taken"):
        patients.create_patient(db, actor=clinician, code="PD-777")
    _code_taken_meanwhile(monkeypatch, store)
    with pytest.raises(ConflictError, match="'PD-778' is taken"):
        patients.update_patient(db, actor=clinician, patient=existing, changes={"code": "PD-778"})
    codes = set(db.scalars(select(Patient.code)))
    assert codes == {"PD-001", "PD-777", "PD-778"}
    assert db.get(Patient, existing.id).code == "PD-001"  # type: ignore[union-attr]


def test_codes_and_usernames_that_differ_only_in_case_are_one(db: Session, clinician: User) -> None:
    """CMP-a and cmp-A could both exist (and users admin and Admin): two pseudonyms nobody
    reading them tells apart, an ambiguous audit trail."""
    from tremorlab.store import ConflictError, Role, users

    first = patients.create_patient(db, actor=clinician, code="CMP-a")
    with pytest.raises(ConflictError, match="the patient code 'cmp-A' is taken"):
        patients.create_patient(db, actor=clinician, code="cmp-A")
    other = patients.create_patient(db, actor=clinician, code="CMP-b")
    with pytest.raises(ConflictError, match="is taken"):
        patients.update_patient(db, actor=clinician, patient=other, changes={"code": "cmp-A"})
    patients.update_patient(db, actor=clinician, patient=first, changes={"code": "CMP-A"})
    users.create_user(db, actor=None, username="admin", password="long enough 1", role=Role.admin)
    with pytest.raises(ConflictError, match="the username 'Admin' is taken"):
        users.create_user(
            db, actor=None, username="Admin", password="long enough 1", role=Role.viewer
        )
