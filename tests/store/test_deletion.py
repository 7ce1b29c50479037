"""Deletes are explicit (409 while dependents exist), cascade on request, and are audited."""

from collections.abc import Callable, Sequence
from datetime import UTC, datetime, timedelta

import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from tests.store.samples import sine_csv
from tremorlab.api import reporting
from tremorlab.store import (
    ConflictError,
    NotFoundError,
    Store,
    Task,
    deletion,
    events,
    patients,
    recordings,
    reports,
    sessions,
)
from tremorlab.store.deletion import Deletion
from tremorlab.store.events import StimulationSample
from tremorlab.store.models import (
    AuditEvent,
    Base,
    ClinicalSession,
    Patient,
    Recording,
    Report,
    StimulationEvent,
    TmdRecommendation,
    Trial,
)


def _count(db: Session, model: type[Base]) -> int:
    return int(db.scalar(select(func.count()).select_from(model)) or 0)


def _world(db: Session, store: Store) -> dict[str, int]:
    """A patient with a session, a trial, a recording, a report (rendered), a TMD, FES events."""
    patient = patients.create_patient(db, actor=None, code="PD-1")
    session = sessions.create_session(db, actor=None, patient_id=patient.id)
    path = recordings.staging_path(store.recordings_dir, "w.csv")
    path.write_bytes(sine_csv())
    rec = recordings.ingest_recording(
        db,
        recordings_dir=store.recordings_dir,
        actor=None,
        file=path,
        original_name="w.csv",
        session_id=session.id,
    )
    trial = sessions.create_trial(
        db,
        actor=None,
        session_id=session.id,
        task=Task.rest,
        recording_id=rec.id,
        start_s=1.0,
        end_s=15.0,
    )
    request = reporting.prepare_report(db, recording_id=rec.id, values={}, trial_id=trial.id)
    report, _ = reporting.create_report(
        db, recordings_dir=store.recordings_dir, actor=None, request=request
    )
    reporting.rendered_report(db, reports_dir=store.reports_dir, report=report, kind="html")
    events.add_tmd_recommendation(
        db, actor=None, report_id=report.id, parameters={"n": 1}, result={"mass_kg": 0.1}
    )
    events.add_stimulation_events(
        db,
        session_id=session.id,
        events=[
            StimulationSample(
                time_s=1.0,
                channel="ECR",
                current_ma=12.0,
                pulse_width_us=250.0,
                frequency_hz=40.0,
                kind="train",
            )
        ],
    )
    return {
        "patient": patient.id,
        "session": session.id,
        "recording": rec.id,
        "trial": trial.id,
        "report": report.id,
    }


def test_stimulation_charge_is_current_times_pulse_width(db: Session, store: Store) -> None:
    ids = _world(db, store)
    event = db.scalar(select(StimulationEvent).where(StimulationEvent.session_id == ids["session"]))
    assert event is not None and event.charge_uc == pytest.approx(12.0 * 250.0 * 1e-3)  # 3 µC


def test_dependents_block_a_delete_and_nothing_changes(db: Session, store: Store) -> None:
    ids = _world(db, store)
    with pytest.raises(
        ConflictError, match=r"patient \d+ still has sessions \(1\), recordings \(1\)"
    ):
        deletion.delete_patient(
            db,
            actor=None,
            patient=db.get(Patient, ids["patient"]),
            cascade=False,
            recordings_dir=store.recordings_dir,
            reports_dir=store.reports_dir,
        )
    with pytest.raises(ConflictError, match="reports"):
        deletion.delete_recording(
            db,
            actor=None,
            recording=db.get(Recording, ids["recording"]),
            cascade=False,
            recordings_dir=store.recordings_dir,
            reports_dir=store.reports_dir,
        )
    assert _count(db, Patient) == 1 and _count(db, Report) == 1
    assert len(list(store.recordings_dir.glob("*.csv"))) == 1


def test_a_cascade_removes_rows_and_files_and_is_audited(db: Session, store: Store) -> None:
    ids = _world(db, store)
    tmds = list(db.scalars(select(TmdRecommendation.id)))
    stimulation = list(db.scalars(select(StimulationEvent.id)))
    assert len(tmds) == 1 and len(stimulation) == 1
    done = deletion.delete_patient(
        db,
        actor=None,
        patient=db.get(Patient, ids["patient"]),
        cascade=True,
        recordings_dir=store.recordings_dir,
        reports_dir=store.reports_dir,
    )
    assert done.deleted == {
        "patients": [ids["patient"]],
        "sessions": [ids["session"]],
        "trials": [ids["trial"]],
        "recordings": [ids["recording"]],
        "reports": [ids["report"]],
        "tmd_recommendations": tmds,
    }
    assert done.counted == {"stimulation_events": len(stimulation)}
    for model in (
        Patient,
        ClinicalSession,
        Trial,
        Recording,
        Report,
        TmdRecommendation,
        StimulationEvent,
    ):
        assert _count(db, model) == 0, model
    assert (
        list(store.recordings_dir.glob("*.csv")) == [] and list(store.reports_dir.iterdir()) == []
    )
    event = db.scalar(select(AuditEvent).where(AuditEvent.action == "delete"))
    assert (
        event is not None and event.entity == "patient" and event.detail["record"]["code"] == "PD-1"
    )
    assert event.detail["cascade"]["recordings"] == [ids["recording"]]
    # everything that went with the patient is named, down to the report's TMD recommendation
    assert event.detail["cascade"]["tmd_recommendations"] == tmds
    assert event.detail["counted"] == {"stimulation_events": 1}


def test_a_recording_cascade_names_its_reports_tmd_recommendations(
    db: Session, store: Store
) -> None:
    ids = _world(db, store)
    tmds = list(db.scalars(select(TmdRecommendation.id)))
    done = deletion.delete_recording(
        db,
        actor=None,
        recording=db.get(Recording, ids["recording"]),
        cascade=True,
        recordings_dir=store.recordings_dir,
        reports_dir=store.reports_dir,
    )
    assert done.deleted == {
        "recordings": [ids["recording"]],
        "reports": [ids["report"]],
        "tmd_recommendations": tmds,
    }
    assert _count(db, TmdRecommendation) == 0


def test_a_session_cascade_counts_its_stimulation_log_and_does_not_list_it(
    db: Session, store: Store
) -> None:
    # a session's own delete takes its stimulation log as a patient's does: counted in
    # "counted", not listed id by id in "deleted" and the audit event's cascade (a closed-loop
    # session logs one row per output change: tens of thousands)
    ids = _world(db, store)
    session = db.get(ClinicalSession, ids["session"])
    with pytest.raises(ConflictError, match=r"stimulation events \(1\)"):
        deletion.delete_session(
            db,
            actor=None,
            session=session,
            cascade=False,
            recordings_dir=store.recordings_dir,
            reports_dir=store.reports_dir,
        )
    done = deletion.delete_session(
        db,
        actor=None,
        session=session,
        cascade=True,
        recordings_dir=store.recordings_dir,
        reports_dir=store.reports_dir,
    )
    assert "stimulation_events" not in done.deleted
    assert done.counted == {"stimulation_events": 1}
    assert _count(db, StimulationEvent) == 0
    event = db.scalar(select(AuditEvent).where(AuditEvent.action == "delete"))
    assert event is not None and "stimulation_events" not in event.detail["cascade"]
    assert event.detail["counted"] == {"stimulation_events": 1}


def test_deleting_a_trial_keeps_its_report(db: Session, store: Store) -> None:
    ids = _world(db, store)
    deletion.delete_trial(
        db,
        actor=None,
        trial=db.get(Trial, ids["trial"]),
        recordings_dir=store.recordings_dir,
        reports_dir=store.reports_dir,
    )
    report = db.get(Report, ids["report"])
    assert report is not None and report.trial_id is None


def test_longitudinal_view_orders_reports_by_session_date(db: Session, store: Store) -> None:
    from tremorlab.store import longitudinal

    patient = patients.create_patient(db, actor=None, code="PD-9")
    t0 = datetime(2024, 1, 10, tzinfo=UTC)
    freqs = {}
    for i, (days, f_hz) in enumerate([(30, 5.0), (0, 6.0), (60, 4.5)]):
        session = sessions.create_session(
            db, actor=None, patient_id=patient.id, started_at=t0 + timedelta(days=days)
        )
        path = recordings.staging_path(store.recordings_dir, f"s{i}.csv")
        path.write_bytes(sine_csv(freq_hz=f_hz, seed=i))
        rec = recordings.ingest_recording(
            db,
            recordings_dir=store.recordings_dir,
            actor=None,
            file=path,
            original_name=path.name,
            session_id=session.id,
        )
        trial = sessions.create_trial(
            db,
            actor=None,
            session_id=session.id,
            task=Task.postural,
            recording_id=rec.id,
            start_s=0.0,
            end_s=19.0,
        )
        request = reporting.prepare_report(db, recording_id=rec.id, values={}, trial_id=trial.id)
        reporting.create_report(
            db, recordings_dir=store.recordings_dir, actor=None, request=request
        )
        freqs[days] = f_hz
    points = longitudinal.longitudinal(db, patient_id=patient.id).points
    assert [p.at for p in points] == sorted(p.at for p in points)
    assert [p.peak_frequency_hz for p in points] == pytest.approx([6.0, 5.0, 4.5], abs=0.05)
    assert {p.task for p in points} == {Task.postural}
    assert longitudinal.longitudinal(db, patient_id=patient.id, task=Task.rest).points == []


def _meanwhile(monkeypatch: pytest.MonkeyPatch, action: Callable[[], object]) -> None:
    """Run ``action`` (another request's unit of work, committed) once, right after the delete
    has collected what depends on the record: a dependent it has not seen."""
    original = deletion._recording_children
    pending = [action]

    def children_then_another_request(db: Session, recording_ids: Sequence[int]) -> list[int]:
        found = original(db, recording_ids)
        while pending:
            pending.pop()()
        return found

    monkeypatch.setattr(deletion, "_recording_children", children_then_another_request)


def _report_saved_by_another_request(store: Store, recording_id: int) -> Callable[[], int]:
    def save() -> int:
        with store.session() as other:
            request = reporting.prepare_report(
                other, recording_id=recording_id, values={"nperseg": 128}
            )
            report, _ = reports.save_report(
                other, actor=None, request=request, result={"schema_version": 1}
            )
            made.append(report.id)
            return report.id

    made: list[int] = []
    save.made = made  # type: ignore[attr-defined]
    return save


def test_a_report_saved_while_its_recording_is_deleted_goes_with_the_cascade(
    db: Session, store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    ids = _world(db, store)
    save = _report_saved_by_another_request(store, ids["recording"])
    _meanwhile(monkeypatch, save)
    # before: the delete's own list of reports missed the new one, and deleting the recording
    # failed its foreign key (an IntegrityError: a 500)
    done = deletion.delete_recording(
        db,
        actor=None,
        recording=db.get(Recording, ids["recording"]),
        cascade=True,
        recordings_dir=store.recordings_dir,
        reports_dir=store.reports_dir,
    )
    assert sorted(done.deleted["reports"]) == sorted([ids["report"], *save.made])  # type: ignore[attr-defined]
    assert _count(db, Recording) == 0 and _count(db, Report) == 0


def test_a_report_saved_while_its_recording_is_deleted_without_cascade_refuses_it(
    db: Session, store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    patient = patients.create_patient(db, actor=None, code="PD-2")
    path = recordings.staging_path(store.recordings_dir, "w.csv")
    path.write_bytes(sine_csv())
    rec = recordings.ingest_recording(
        db,
        recordings_dir=store.recordings_dir,
        actor=None,
        file=path,
        original_name="w.csv",
        patient_id=patient.id,
    )
    _meanwhile(monkeypatch, _report_saved_by_another_request(store, rec.id))
    with pytest.raises(ConflictError, match=rf"recording {rec.id} still has reports \(1\)"):
        deletion.delete_recording(
            db,
            actor=None,
            recording=rec,
            cascade=False,
            recordings_dir=store.recordings_dir,
            reports_dir=store.reports_dir,
        )
    assert _count(db, Recording) == 1 and _count(db, Report) == 1


def test_a_recording_uploaded_into_a_session_being_deleted_goes_with_the_cascade(
    db: Session, store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    ids = _world(db, store)
    uploaded: list[int] = []

    def upload() -> None:
        path = recordings.staging_path(store.recordings_dir, "late.csv")
        path.write_bytes(sine_csv(seed=3))
        with store.session() as other:
            late = recordings.ingest_recording(
                other,
                recordings_dir=store.recordings_dir,
                actor=None,
                file=path,
                original_name="late.csv",
                session_id=ids["session"],
            )
            uploaded.append(late.id)

    _meanwhile(monkeypatch, upload)
    done = deletion.delete_session(
        db,
        actor=None,
        session=db.get(ClinicalSession, ids["session"]),
        cascade=True,
        recordings_dir=store.recordings_dir,
        reports_dir=store.reports_dir,
    )
    assert sorted(done.deleted["recordings"]) == sorted([ids["recording"], *uploaded])
    assert _count(db, ClinicalSession) == 0 and _count(db, Recording) == 0
    assert list(store.recordings_dir.glob("*.csv")) == []  # the late file too


def test_a_record_deleted_by_another_request_before_the_delete_is_made_again_is_not_found(
    db: Session, store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    ids = _world(db, store)
    _meanwhile(monkeypatch, _report_saved_by_another_request(store, ids["recording"]))
    rolled_back = db.rollback
    pending = [True]

    def rollback_then_another_request_deletes_it() -> None:
        rolled_back()
        if pending:
            pending.clear()
            with store.session() as other:
                deletion.delete_recording(
                    other,
                    actor=None,
                    recording=recordings.get_recording(other, ids["recording"]),
                    cascade=True,
                    recordings_dir=store.recordings_dir,
                    reports_dir=store.reports_dir,
                )

    monkeypatch.setattr(db, "rollback", rollback_then_another_request_deletes_it)
    with pytest.raises(NotFoundError, match=rf"recording {ids['recording']} was deleted meanwhile"):
        deletion.delete_recording(
            db,
            actor=None,
            recording=db.get(Recording, ids["recording"]),
            cascade=True,
            recordings_dir=store.recordings_dir,
            reports_dir=store.reports_dir,
        )
    assert _count(db, Recording) == 0 and _count(db, Report) == 0


def test_a_record_deleted_twice_at_once_is_deleted_and_audited_once(
    db: Session, store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    ids = _world(db, store)
    first: list[Deletion] = []

    def the_other_request_deletes_it() -> None:
        with store.session() as other:
            first.append(
                deletion.delete_recording(
                    other,
                    actor=None,
                    recording=recordings.get_recording(other, ids["recording"]),
                    cascade=True,
                    recordings_dir=store.recordings_dir,
                    reports_dir=store.reports_dir,
                )
            )

    _meanwhile(monkeypatch, the_other_request_deletes_it)
    # before: this one deleted no row, answered as if it had, and audited a second delete
    with pytest.raises(NotFoundError, match=rf"recording {ids['recording']} was deleted meanwhile"):
        deletion.delete_recording(
            db,
            actor=None,
            recording=db.get(Recording, ids["recording"]),
            cascade=True,
            recordings_dir=store.recordings_dir,
            reports_dir=store.reports_dir,
        )
    assert first[0].deleted["recordings"] == [ids["recording"]]
    audited = list(db.scalars(select(AuditEvent.entity_id).where(AuditEvent.action == "delete")))
    assert audited == [ids["recording"]]
