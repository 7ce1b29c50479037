"""Stored reports, composed: the store's persistence with the report pipeline's computing.

The store sits below ``tremorlab.reports`` in the layers, so the steps that need both live here:
checking the parameters (:class:`~tremorlab.reports.ReportParams`), computing a report that is
not stored yet (:func:`~tremorlab.reports.build_report`, seconds of numerical work, done in a
worker process by :mod:`tremorlab.api.compute`: call these from a worker thread, never from the
event loop), and rendering HTML and PDF once.

The report pipeline (numpy, scipy.signal, matplotlib) is imported on the first request that needs
it, not when the server starts: a server imports this module, its report workers compute.
"""

import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from tremorlab.analysis import ANALYSIS_VERSION
from tremorlab.api import compute
from tremorlab.errors import RecordingError
from tremorlab.store import reports
from tremorlab.store.errors import NotFoundError
from tremorlab.store.models import Recording, Report, User
from tremorlab.store.recordings import read_arguments
from tremorlab.store.reports import RenderKind, ReportRequest

__all__ = ["create_report", "prepare_report", "rendered_report"]

_RENDER_LOCK = threading.Lock()  # matplotlib's pyplot keeps global state


def prepare_report(
    db: Session, *, recording_id: int, values: Mapping[str, Any], trial_id: int | None = None
) -> ReportRequest:
    """Check a report request: the recording, the trial and the parameters.

    Raises
    ------
    NotFoundError
        No such recording or trial.
    InvalidInputError
        A trial of another recording, or a trial and a time span together.
    AnalysisError
        Parameters the report pipeline refuses (unknown names, empty bands, unknown window).
    """
    from tremorlab.reports.params import ReportParams

    recording, trial, values = reports.resolve_target(
        db, recording_id=recording_id, values=values, trial_id=trial_id
    )
    params_json = ReportParams.from_mapping(values).to_dict()
    if trial is None:  # (a trial's report keeps its span as the trial gives it: see superseded)
        params_json = reports.canonical_params(params_json, recording)
    # the analysis's version in the key: a report of an older one is made again (tremorlab.analysis)
    keyed = {**params_json, "analysis_version": ANALYSIS_VERSION}
    return ReportRequest(recording, trial, params_json, reports.params_hash(keyed))


def create_report(
    db: Session,
    *,
    recordings_dir: Path,
    actor: User | None,
    request: ReportRequest,
    isolation: compute.Isolation = "process",
) -> tuple[Report, bool]:
    """The report of ``request``: the stored one, or a new one; returns ``(report, cached)``.

    ``isolation``: where a new report is computed (``Settings.report_isolation``).

    Raises
    ------
    RecordingError, AnalysisError
        The recording cannot be analysed with these parameters.
    NotFoundError
        The recording (or the trial) was deleted while the report was being computed.
    """
    existing = reports.stored_report(db, request)
    if existing is not None:
        return existing, True
    result = reports.same_content_result(db, request)
    db.commit()  # end the read transaction before the long computation
    if result is None:
        from tremorlab.reports.build import build_report_from_file

        path, fs_hz = read_arguments(recordings_dir, request.recording)
        try:
            result = compute.run(
                build_report_from_file,
                isolation,
                str(path),
                fs_hz,
                request.params_json,
                {"name": request.recording.original_name, "sha256": request.recording.sha256},
            )
        except RecordingError:
            # the file removed under the worker: the recording deleted meanwhile (before, a
            # 422 "<the server's path> does not exist")
            recording_id = request.recording.id
            if (
                not path.is_file()
                and db.scalar(select(Recording.id).where(Recording.id == recording_id)) is None
            ):
                raise NotFoundError(
                    f"recording {recording_id} was deleted while its report was being "
                    "computed: nothing was stored"
                ) from None
            raise
    return reports.save_report(db, actor=actor, request=request, result=result)


def rendered_report(db: Session, *, reports_dir: Path, report: Report, kind: RenderKind) -> Path:
    """The HTML page or PDF of ``report``, rendered on first request and kept (rendered again
    when its title, the session and its date, changed)."""
    title = reports.report_title(db, report)
    kept = reports.kept_rendering(reports_dir, report, kind, title)
    if kept is not None:
        return kept
    db.commit()
    with _RENDER_LOCK:
        if kind == "html":
            from tremorlab.reports.html import render_html

            data = render_html(report.result, title=title).encode("utf-8")
        else:
            from tremorlab.reports.pdf import render_pdf

            data = render_pdf(report.result, title=title)
    return reports.keep_rendering(
        db, reports_dir=reports_dir, report=report, kind=kind, title=title, data=data
    )
