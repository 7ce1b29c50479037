"""The longitudinal view of a patient: tremor frequency, power and amplitude over time.

One point per stored report of the patient's recordings, dated by its session's start (else the
recording's own start, else when it was stored), with the task, side and condition of its trial.
A report made for a trial whose span or recording has changed since
(:attr:`~tremorlab.store.models.Report.superseded`) is left out and counted: it no longer
describes the trial whose task and condition it would be plotted under. So is one made by an
older version of the analysis (:mod:`tremorlab.analysis`) where one of a newer version
describes the same recording, trial and parameters.
"""

import json
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from tremorlab.store.enums import Side, Task
from tremorlab.store.models import ClinicalSession, Patient, Recording, Report, Trial
from tremorlab.store.records import fetch
from tremorlab.store.reports import canonical_params
from tremorlab.store.types import as_utc

__all__ = ["Longitudinal", "LongitudinalPoint", "longitudinal"]


@dataclass(frozen=True, slots=True)
class LongitudinalPoint:
    """One report's dominant tremor, in time.

    ``band_power`` is in ``band_power_unit`` (SI unit², the variance in the tremor band);
    ``amplitude`` in ``amplitude_unit`` (cm, deg or the channel's unit).
    """

    at: datetime
    report_id: int
    recording_id: int
    session_id: int | None
    trial_id: int | None
    task: Task | None
    side: Side | None
    condition: str | None
    params_hash: str
    channel: str | None
    peak_frequency_hz: float | None
    band_power: float | None
    band_power_unit: str | None
    amplitude: float | None
    amplitude_unit: str | None
    tremor_detected: bool | None


@dataclass(frozen=True, slots=True)
class Longitudinal:
    """A patient's points, and how many superseded reports were left out."""

    patient_id: int
    points: list[LongitudinalPoint]
    superseded_reports: int


def longitudinal(db: Session, *, patient_id: int, task: Task | None = None) -> Longitudinal:
    """Every report of a patient in time order (optionally of one task), but the superseded.

    Raises
    ------
    NotFoundError
        No such patient.
    """
    fetch(db, Patient, patient_id, "patient")
    when = func.coalesce(ClinicalSession.started_at, Recording.start_time, Recording.created_at)
    query = (
        select(Report, Recording, ClinicalSession.started_at, Trial)
        .join(Recording, Recording.id == Report.recording_id)
        .outerjoin(ClinicalSession, ClinicalSession.id == Recording.session_id)
        .outerjoin(Trial, Trial.id == Report.trial_id)
        .where(Recording.patient_id == patient_id)
        .order_by(when, Report.id)
    )
    if task is not None:
        query = query.where(Trial.task == task)
    rows = db.execute(query).all()
    # one report per recording, trial and parameters: the newest analysis's (an older one's
    # figures beside it would show one measurement twice, and differently)
    keys = [_same_request(report, recording) for report, recording, *_ in rows]
    newest: dict[tuple[int, int | None, str], int] = {}
    for key, (report, *_) in zip(keys, rows, strict=True):
        newest[key] = max(newest.get(key, 0), report.analysis_version)
    points = []
    superseded = 0
    for key, (report, recording, started_at, trial) in zip(keys, rows, strict=True):
        if report.superseded:  # its trial, loaded by the join, from the identity map
            superseded += 1
            continue
        if report.analysis_version < newest[key]:
            superseded += 1
            continue
        at = started_at or recording.start_time or recording.created_at
        points.append(
            LongitudinalPoint(
                at=as_utc(at),
                report_id=report.id,
                recording_id=recording.id,
                session_id=recording.session_id,
                trial_id=report.trial_id,
                task=trial.task if trial is not None else None,
                side=trial.side if trial is not None else None,
                condition=trial.condition if trial is not None else None,
                params_hash=report.params_hash,
                channel=report.dominant_channel,
                peak_frequency_hz=report.peak_frequency_hz,
                band_power=report.band_power,
                band_power_unit=report.band_power_unit,
                amplitude=report.amplitude,
                amplitude_unit=report.amplitude_unit,
                tremor_detected=report.tremor_detected,
            )
        )
    return Longitudinal(patient_id, points, superseded)


def _same_request(report: Report, recording: Recording) -> tuple[int, int | None, str]:
    """What a report describes: its recording, trial and parameters, said as a request is
    today (a report stored before parameters were made canonical says ``start_s: 0``) and
    without the analysis's version, which its cache key holds too."""
    params = (
        report.params if report.trial_id is not None else canonical_params(report.params, recording)
    )
    return (
        report.recording_id,
        report.trial_id,
        json.dumps(params, sort_keys=True, separators=(",", ":"), default=str),
    )
