"""Stored spectral reports: the cache key, lookups, saving, and kept renderings.

A report is identified by the recording, the trial (if any) and the SHA-256 of its canonical
parameters (every report parameter, defaults filled in, as sorted JSON). Asking again returns
the stored report; asking for a recording whose file content (SHA-256) was already reported
with the same parameters can reuse that result (:func:`same_content_result`). HTML and PDF
renderings are kept under ``<data_dir>/reports``.

This module only stores: computing a report (``tremorlab.reports``) sits a layer above and is
composed with it in :mod:`tremorlab.api.reporting`.
"""

import copy
import hashlib
import json
import os
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from sqlalchemy import Select, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, selectinload
from sqlalchemy.orm.exc import StaleDataError

from tremorlab.store import audit
from tremorlab.store.errors import InvalidInputError, NotFoundError
from tremorlab.store.events import fit_text
from tremorlab.store.models import ClinicalSession, Recording, Report, Trial, User
from tremorlab.store.pagination import Page, paginate
from tremorlab.store.records import fetch

__all__ = [
    "RenderKind",
    "ReportRequest",
    "canonical_params",
    "get_report",
    "keep_rendering",
    "kept_rendering",
    "list_reports",
    "params_hash",
    "report_title",
    "resolve_target",
    "same_content_result",
    "save_report",
    "stored_report",
]

RenderKind = Literal["html", "pdf"]


def canonical_params(params_json: Mapping[str, Any], recording: Recording) -> dict[str, Any]:
    """``params_json`` with what asks for the whole ``recording`` said as the defaults say it:
    a span from 0 s or to its end or beyond, and every channel in its own order (or none
    listed), are no span and no channel list. Before, each of these had its own hash: the same
    report was computed and stored again, and a patient's trend showed it once per way of
    asking. (Used for new requests, and to tell which stored reports describe one request.)"""
    out = dict(params_json)
    start_s, end_s, channels = out.get("start_s"), out.get("end_s"), out.get("channels")
    if isinstance(start_s, int | float) and start_s <= 0:
        out["start_s"] = None
    if isinstance(end_s, int | float) and end_s >= recording.duration_s:
        out["end_s"] = None
    names = [c.get("name") for c in recording.channels or []]
    if channels is not None and (not channels or list(channels) == names):
        out["channels"] = None
    return out


def params_hash(params_json: Mapping[str, Any]) -> str:
    """SHA-256 of the sorted JSON of every report parameter (the cache key's core)."""
    text = json.dumps(params_json, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class ReportRequest:
    """A checked request for a report: what to analyse and with which parameters."""

    recording: Recording
    trial: Trial | None
    params_json: dict[str, Any]
    params_hash: str

    @property
    def cache_key(self) -> str:
        trial = self.trial.id if self.trial is not None else "-"
        return f"{self.recording.id}:{trial}:{self.params_hash}"


def resolve_target(
    db: Session, *, recording_id: int, values: Mapping[str, Any], trial_id: int | None = None
) -> tuple[Recording, Trial | None, dict[str, Any]]:
    """The recording and trial of a request, and its parameters with the trial's span put in.

    Raises
    ------
    NotFoundError
        No such recording or trial.
    InvalidInputError
        A trial of another recording or session, or a trial and a time span together.
    """
    recording = fetch(db, Recording, recording_id, "recording")
    if trial_id is None:
        return recording, None, dict(values)
    trial = fetch(db, Trial, trial_id, "trial")
    if trial.recording_id is not None and trial.recording_id != recording.id:
        raise InvalidInputError(
            f"trial {trial.id} is a span of recording {trial.recording_id}, "
            f"not of recording {recording.id}"
        )
    if trial.recording_id is None and recording.session_id != trial.session_id:
        raise InvalidInputError(
            f"trial {trial.id} belongs to session {trial.session_id}, but recording "
            f"{recording.id} does not"
        )
    if values.get("start_s") is not None or values.get("end_s") is not None:
        raise InvalidInputError("give either a trial or a time span (start_s, end_s), not both")
    return recording, trial, {**values, "start_s": trial.start_s, "end_s": trial.end_s}


def stored_report(db: Session, request: ReportRequest) -> Report | None:
    """The report already stored for exactly this request."""
    return db.scalar(select(Report).where(Report.cache_key == request.cache_key))


def same_content_result(db: Session, request: ReportRequest) -> dict[str, Any] | None:
    """A copy of the result of another recording with the same bytes, read the same way (a CSV
    without a time column at the same ``fs_hz``), and the same parameters, if any (its
    ``recording.source`` renamed to this recording)."""
    twins = db.execute(  # ids only: the results are read for the one taken
        select(Report.id, Recording.read_options)
        .join(Recording, Recording.id == Report.recording_id)
        .where(
            Report.recording_sha256 == request.recording.sha256,
            Report.params_hash == request.params_hash,
        )
    ).all()
    twin_id = next((i for i, options in twins if options == request.recording.read_options), None)
    twin = db.get(Report, twin_id) if twin_id is not None else None
    if twin is None:
        return None
    result = copy.deepcopy(twin.result)
    result.setdefault("recording", {})["source"] = {
        "name": request.recording.original_name,
        "sha256": request.recording.sha256,
    }
    return result


DOMINANT_CHANNEL_MAX = 64  # reports.dominant_channel


def _summary(result: Mapping[str, Any]) -> dict[str, Any]:
    dominant = result.get("dominant") or {}
    return {
        # (the column's 64 characters: a file's channel name, or a sensor's principal axis
        # named after it, can be longer; PostgreSQL refused the report, a 500)
        "dominant_channel": fit_text(dominant.get("channel"), DOMINANT_CHANNEL_MAX),
        "peak_frequency_hz": dominant.get("peak_frequency_hz"),
        "band_power": dominant.get("band_power"),
        "band_power_unit": dominant.get("band_power_unit"),
        "amplitude": dominant.get("amplitude"),
        "amplitude_unit": dominant.get("amplitude_unit"),
        "tremor_detected": dominant.get("tremor_detected"),
    }


def save_report(
    db: Session, *, actor: User | None, request: ReportRequest, result: dict[str, Any]
) -> tuple[Report, bool]:
    """Store the report JSON ``result`` of ``request``; returns ``(report, cached)``.

    When the same request was stored meanwhile (by a concurrent request), that one is returned
    with ``cached`` true and ``result`` is dropped.

    Raises
    ------
    NotFoundError
        The recording or the trial was deleted while the report was being computed (nothing is
        stored).
    """
    # read before a failed insert's rollback expires them: a deleted recording cannot be
    # refreshed (before, that raised ObjectDeletedError, a 500, instead of saying what happened)
    key = request.cache_key
    recording_id = request.recording.id
    trial_id = request.trial.id if request.trial is not None else None
    report = Report(
        recording_id=recording_id,
        trial_id=trial_id,
        cache_key=key,
        recording_sha256=request.recording.sha256,
        params_hash=request.params_hash,
        params=request.params_json,
        schema_version=int(result.get("schema_version", 0)),
        result=result,
        created_by_id=actor.id if actor is not None else None,
        **_summary(result),
    )
    db.add(report)
    try:
        db.flush()
    except IntegrityError:
        db.rollback()
        stored = db.scalar(select(Report).where(Report.cache_key == key))
        if stored is not None:
            return stored, True
        for model, label, record_id in (
            (Recording, "recording", recording_id),
            (Trial, "trial", trial_id),
        ):
            if record_id is not None and db.get(model, record_id) is None:
                raise NotFoundError(
                    f"{label} {record_id} was deleted while its report was being computed: "
                    "nothing was stored"
                ) from None
        raise
    audit.record(
        db,
        actor=actor,
        action="create",
        entity="report",
        entity_id=report.id,
        detail={
            "recording_id": report.recording_id,
            "trial_id": report.trial_id,
            "params_hash": report.params_hash,
        },
    )
    db.commit()
    return report, False


def get_report(db: Session, report_id: int) -> Report:
    return fetch(db, Report, report_id, "report")


def list_reports(
    db: Session,
    *,
    limit: int,
    offset: int,
    recording_id: int | None = None,
    trial_id: int | None = None,
    session_id: int | None = None,
    patient_id: int | None = None,
) -> Page[Report]:
    """Reports, newest first, filtered."""
    query: Select[Report] = select(Report).options(selectinload(Report.trial))  # .superseded
    if session_id is not None or patient_id is not None:
        query = query.join(Recording, Recording.id == Report.recording_id)
    if session_id is not None:
        query = query.where(Recording.session_id == session_id)
    if patient_id is not None:
        query = query.where(Recording.patient_id == patient_id)
    if recording_id is not None:
        query = query.where(Report.recording_id == recording_id)
    if trial_id is not None:
        query = query.where(Report.trial_id == trial_id)
    query = query.order_by(Report.created_at.desc(), Report.id.desc())
    return paginate(db, query, limit=limit, offset=offset)


def report_title(db: Session, report: Report) -> str:
    """``Tremor report 12: wrist.csv - session 3, 2025-05-01`` (for the renderings)."""
    recording = db.get(Recording, report.recording_id)
    name = recording.original_name if recording is not None else f"recording {report.recording_id}"
    parts = [f"Tremor report {report.id}: {name}"]
    if recording is not None and recording.session_id is not None:
        session = db.get(ClinicalSession, recording.session_id)
        if session is not None:
            parts.append(f"session {session.id}, {session.started_at:%Y-%m-%d}")
    return " - ".join(parts)


def _column(kind: RenderKind) -> str:
    return "html_path" if kind == "html" else "pdf_path"


def _rendering_name(report: Report, kind: RenderKind, title: str) -> str:
    """``<id>-<digest of the title>.<kind>``: a rendering whose title (the session, its date)
    changed since it was kept is not the one to serve."""
    digest = hashlib.sha256(title.encode("utf-8")).hexdigest()[:12]
    return f"{report.id}-{digest}.{kind}"


def kept_rendering(reports_dir: Path, report: Report, kind: RenderKind, title: str) -> Path | None:
    """The kept HTML or PDF of ``report`` under ``title``, if it was rendered so before and is
    still on disk."""
    stored: str | None = getattr(report, _column(kind))
    if stored == _rendering_name(report, kind, title) and (reports_dir / stored).is_file():
        return reports_dir / stored
    return None


def keep_rendering(
    db: Session, *, reports_dir: Path, report: Report, kind: RenderKind, title: str, data: bytes
) -> Path:
    """Write a rendering atomically to ``<reports_dir>/<id>-<title digest>.<kind>``, record it,
    and remove the one it replaces.

    Raises
    ------
    NotFoundError
        The report was deleted while it was being rendered (the file is removed again).
    """
    report_id = report.id  # read before a failed commit's rollback expires it
    name = _rendering_name(report, kind, title)
    reports_dir.mkdir(parents=True, exist_ok=True)
    tmp = reports_dir / f".{name}.{os.getpid()}.{threading.get_ident()}.part"
    tmp.write_bytes(data)
    os.replace(tmp, reports_dir / name)
    previous: str | None = getattr(report, _column(kind))
    setattr(report, _column(kind), name)
    try:
        db.commit()
    except StaleDataError:  # its row is gone: deleted by another request meanwhile
        db.rollback()
        (reports_dir / name).unlink(missing_ok=True)  # its delete has removed the others
        raise NotFoundError(f"report {report_id} was deleted while it was being rendered") from None
    if previous is not None and previous != name:
        (reports_dir / previous).unlink(missing_ok=True)
    return reports_dir / name
