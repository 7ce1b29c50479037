"""Reports of stored recordings: closed-form results, caching by content and parameters, spans."""

from collections.abc import Callable
from pathlib import Path

import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from tests.store.samples import G, sine_csv
from tremorlab.api import reporting
from tremorlab.errors import AnalysisError
from tremorlab.store import (
    InvalidInputError,
    NotFoundError,
    Store,
    deletion,
    patients,
    recordings,
    reports,
    sessions,
)
from tremorlab.store.enums import Task
from tremorlab.store.models import Recording, Report

A_G, F_HZ = 0.1, 5.0


def _recording(
    db: Session, store: Store, name: str = "wrist.csv", session_id: int | None = None
) -> Recording:
    path = recordings.staging_path(store.recordings_dir, name)
    path.write_bytes(sine_csv(freq_hz=F_HZ, amplitude_g=A_G))
    return recordings.ingest_recording(
        db,
        recordings_dir=store.recordings_dir,
        actor=None,
        file=path,
        original_name=name,
        session_id=session_id,
    )


def _report(
    db: Session, store: Store, rec: Recording, trial_id: int | None = None, **values: object
):
    request = reporting.prepare_report(db, recording_id=rec.id, values=values, trial_id=trial_id)
    return reporting.create_report(
        db, recordings_dir=store.recordings_dir, actor=None, request=request
    )


def test_a_sine_reports_its_frequency_and_power(db: Session, store: Store) -> None:
    rec = _recording(db, store)
    report, cached = _report(db, store, rec)
    assert not cached
    acc_x = next(c for c in report.result["channels"] if c["name"] == "acc_x")
    # Welch band power of a sine of amplitude A is A²/2 (A = 0.1 g in m/s²)
    assert acc_x["band_power"] == pytest.approx((A_G * G) ** 2 / 2, rel=0.02)
    assert acc_x["peak_frequency_hz"] == pytest.approx(F_HZ, abs=0.05)
    assert report.peak_frequency_hz == pytest.approx(F_HZ, abs=0.05)
    assert report.band_power == pytest.approx((A_G * G) ** 2 / 2, rel=0.02)
    assert report.tremor_detected is True
    assert report.result["recording"]["source"] == {"name": "wrist.csv", "sha256": rec.sha256}
    assert report.params["nperseg"] == 256 and report.schema_version == 1


def test_the_same_request_is_served_from_the_store(db: Session, store: Store) -> None:
    rec = _recording(db, store)
    first, _ = _report(db, store, rec)
    again, cached = _report(db, store, rec, nperseg=256, highpass_hz=1.5)  # the defaults, spelled
    assert cached and again.id == first.id
    other, cached = _report(db, store, rec, nperseg=128)
    assert not cached and other.id != first.id and other.params_hash != first.params_hash


def test_the_same_file_content_is_not_analysed_twice(
    db: Session, store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    first_rec = _recording(db, store, "monday.csv")
    first, _ = _report(db, store, first_rec)

    def no_second_analysis(*_args: object, **_kwargs: object) -> dict[str, object]:
        raise AssertionError("the report was computed again")

    monkeypatch.setattr(reporting.compute, "run", no_second_analysis)
    twin_rec = _recording(db, store, "copy.csv")
    twin, cached = _report(db, store, twin_rec)
    assert not cached and twin.recording_id == twin_rec.id
    assert twin.result["recording"]["source"]["name"] == "copy.csv"
    assert twin.result["channels"] == first.result["channels"]


def test_a_trial_reports_its_span(db: Session, store: Store) -> None:
    patient = patients.create_patient(db, actor=None, code="PD-1")
    session = sessions.create_session(db, actor=None, patient_id=patient.id)
    rec = _recording(db, store, session_id=session.id)
    trial = sessions.create_trial(
        db,
        actor=None,
        session_id=session.id,
        task=Task.postural,
        recording_id=rec.id,
        start_s=5.0,
        end_s=15.0,
    )
    report, _ = _report(db, store, rec, trial_id=trial.id)
    assert report.trial_id == trial.id
    assert report.params["start_s"] == 5.0 and report.params["end_s"] == 15.0
    assert report.result["recording"]["duration_s"] == pytest.approx(10.0)
    with pytest.raises(InvalidInputError, match="either a trial or a time span"):
        _report(db, store, rec, trial_id=trial.id, start_s=1.0)
    other = _recording(db, store, "other.csv")
    with pytest.raises(InvalidInputError, match=f"a span of recording {rec.id}"):
        _report(db, store, other, trial_id=trial.id)


def test_bad_parameters_are_refused_before_any_work(db: Session, store: Store) -> None:
    rec = _recording(db, store)
    with pytest.raises(AnalysisError, match="unknown report parameter"):
        _report(db, store, rec, bandwidth=3)
    with pytest.raises(AnalysisError, match="time span must end after it starts"):
        _report(db, store, rec, start_s=10.0, end_s=2.0)


def test_renderings_are_made_once_and_kept(db: Session, store: Store) -> None:
    report, _ = _report(db, store, _recording(db, store))
    html = reporting.rendered_report(db, reports_dir=store.reports_dir, report=report, kind="html")
    pdf = reporting.rendered_report(db, reports_dir=store.reports_dir, report=report, kind="pdf")
    assert html.read_text(encoding="utf-8").lstrip().lower().startswith("<!doctype html")
    assert pdf.read_bytes().startswith(b"%PDF")
    stamp = html.stat().st_mtime_ns
    assert (
        reporting.rendered_report(db, reports_dir=store.reports_dir, report=report, kind="html")
        == html
    )
    assert html.stat().st_mtime_ns == stamp and report.html_path == html.name
    assert isinstance(html, Path)


def _deleted_while_computing(
    store: Store, monkeypatch: pytest.MonkeyPatch, delete: Callable[[Session], object]
) -> None:
    """The report's computation runs ``delete`` in another unit of work (another request),
    then returns a result: its insert comes after the delete's commit."""

    def compute_while_deleted(*_args: object, **_kwargs: object) -> dict[str, object]:
        with store.session() as other:
            delete(other)
        return {"schema_version": 1, "dominant": {"channel": "acc_x"}}

    monkeypatch.setattr(reporting.compute, "run", compute_while_deleted)


def test_a_recording_deleted_while_its_report_is_computed_is_not_found(
    db: Session, store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    rec = _recording(db, store)
    request = reporting.prepare_report(db, recording_id=rec.id, values={})
    _deleted_while_computing(
        store,
        monkeypatch,
        lambda other: deletion.delete_recording(
            other,
            actor=None,
            recording=recordings.get_recording(other, rec.id),
            cascade=True,
            recordings_dir=store.recordings_dir,
            reports_dir=store.reports_dir,
        ),
    )
    # before: the insert's foreign key failed, and reading the (deleted) recording again to
    # look for a concurrent twin raised ObjectDeletedError: a 500
    with pytest.raises(NotFoundError, match=f"recording {rec.id} was deleted while its report"):
        reporting.create_report(
            db, recordings_dir=store.recordings_dir, actor=None, request=request
        )
    assert db.scalar(select(func.count()).select_from(Report)) == 0


def test_a_trial_deleted_while_its_report_is_computed_is_not_found(
    db: Session, store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    patient = patients.create_patient(db, actor=None, code="PD-1")
    session = sessions.create_session(db, actor=None, patient_id=patient.id)
    rec = _recording(db, store, session_id=session.id)
    trial = sessions.create_trial(
        db, actor=None, session_id=session.id, task=Task.rest, recording_id=rec.id
    )
    request = reporting.prepare_report(db, recording_id=rec.id, values={}, trial_id=trial.id)
    _deleted_while_computing(
        store,
        monkeypatch,
        lambda other: deletion.delete_trial(
            other,
            actor=None,
            trial=sessions.get_trial(other, trial.id),
            recordings_dir=store.recordings_dir,
            reports_dir=store.reports_dir,
        ),
    )
    # before: the trial's foreign key failed and the IntegrityError was raised as it was (500)
    with pytest.raises(NotFoundError, match=f"trial {trial.id} was deleted while its report"):
        reporting.create_report(
            db, recordings_dir=store.recordings_dir, actor=None, request=request
        )
    assert db.scalar(select(func.count()).select_from(Report)) == 0
    assert recordings.get_recording(db, rec.id).id == rec.id  # the recording stays


def test_the_same_report_saved_meanwhile_is_returned_cached(
    db: Session, store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two requests for one report at once: the second to insert gets the first's report."""
    rec = _recording(db, store)
    request = reporting.prepare_report(db, recording_id=rec.id, values={})
    result = {"schema_version": 1, "dominant": {"channel": "acc_x"}}
    first: list[int] = []

    def the_other_request_saves_first(*_args: object, **_kwargs: object) -> dict[str, object]:
        with store.session() as other:
            twin = reporting.prepare_report(other, recording_id=rec.id, values={})
            saved, cached = reports.save_report(other, actor=None, request=twin, result=result)
            assert not cached
            first.append(saved.id)
        return result

    monkeypatch.setattr(reporting.compute, "run", the_other_request_saves_first)
    report, cached = reporting.create_report(
        db, recordings_dir=store.recordings_dir, actor=None, request=request
    )
    assert cached and [report.id] == first
    assert db.scalar(select(func.count()).select_from(Report)) == 1


def test_a_report_deleted_while_it_is_rendered_is_not_found_and_leaves_no_file(
    db: Session, store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    from tremorlab.reports import html

    report, _ = _report(db, store, _recording(db, store))

    def render_while_deleted(*_args: object, **_kwargs: object) -> str:
        with store.session() as other:
            deletion.delete_report(
                other,
                actor=None,
                report=reports.get_report(other, report.id),
                cascade=False,
                recordings_dir=store.recordings_dir,
                reports_dir=store.reports_dir,
            )
        return "<!doctype html><p>report</p>"

    monkeypatch.setattr(html, "render_html", render_while_deleted)
    # before: recording the rendering updated no row (StaleDataError: a 500), and the file
    # written for the deleted report stayed in the reports directory
    with pytest.raises(NotFoundError, match=f"report {report.id} was deleted while it was being"):
        reporting.rendered_report(db, reports_dir=store.reports_dir, report=report, kind="html")
    assert list(store.reports_dir.iterdir()) == []


def test_a_recording_deleted_while_the_worker_reads_it_is_not_found(
    db: Session, store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    rec = _recording(db, store)
    request = reporting.prepare_report(db, recording_id=rec.id, values={})

    def deleted_then_read(fn: Callable[..., object], _isolation: str, *args: object) -> object:
        with store.session() as other:  # after read_arguments found the file
            deletion.delete_recording(
                other,
                actor=None,
                recording=recordings.get_recording(other, rec.id),
                cascade=True,
                recordings_dir=store.recordings_dir,
                reports_dir=store.reports_dir,
            )
        return fn(*args)

    monkeypatch.setattr(reporting.compute, "run", deleted_then_read)
    # before: the reader's RecordingError, a 422 naming the server's path ("... does not exist")
    with pytest.raises(NotFoundError, match=f"recording {rec.id} was deleted while its report"):
        reporting.create_report(
            db, recordings_dir=store.recordings_dir, actor=None, request=request
        )
