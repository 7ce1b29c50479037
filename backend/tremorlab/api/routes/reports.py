"""Reports: the JSON, the HTML page, the PDF; lists, deletes, TMD recommendations."""

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, Response, status
from fastapi.responses import FileResponse, HTMLResponse
from pydantic import Field

from tremorlab.api import compute, reporting
from tremorlab.api.deps import (
    CurrentUser,
    IdPath,
    PageDep,
    SessionDep,
    SettingsDep,
    StoreDep,
    WriterUser,
)
from tremorlab.api.errors import AUTH_ERRORS, error_responses
from tremorlab.api.routes.patients import Cascade
from tremorlab.api.schemas import (
    DeletionPublic,
    Page,
    ReportPublic,
    ReportSummary,
    TmdRecommendationPublic,
)
from tremorlab.api.schemas.common import MAX_ID, InputModel
from tremorlab.biomech.anthropometry import BODY_MASS_RANGE_KG, HEIGHT_RANGE_M
from tremorlab.biomech.recommend import MAX_MASS_RATIO, MAX_TMDS, recommend_from_report
from tremorlab.errors import AnalysisError
from tremorlab.store import deletion, events, reports
from tremorlab.store.models import Patient, Recording

__all__ = ["router"]

router = APIRouter(prefix="/reports", tags=["reports"], responses=AUTH_ERRORS)


class PDFResponse(Response):
    media_type = "application/pdf"


@router.get("", response_model=Page[ReportSummary], summary="List reports, newest first")
def list_reports(
    db: SessionDep,
    _user: CurrentUser,
    page: PageDep,
    recording_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    trial_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    session_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    patient_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
) -> Page[ReportSummary]:
    found = reports.list_reports(
        db,
        limit=page.limit,
        offset=page.offset,
        recording_id=recording_id,
        trial_id=trial_id,
        session_id=session_id,
        patient_id=patient_id,
    )
    return Page[ReportSummary].model_validate(found)


@router.get(
    "/{report_id}.html",
    response_class=HTMLResponse,
    responses=error_responses(404),
    summary="The report as one self-contained HTML page",
)
def get_report_html(report_id: IdPath, db: SessionDep, store: StoreDep, _user: CurrentUser) -> Any:
    report = reports.get_report(db, report_id)
    path = reporting.rendered_report(db, reports_dir=store.reports_dir, report=report, kind="html")
    return FileResponse(path, media_type="text/html; charset=utf-8")


@router.get(
    "/{report_id}.pdf",
    response_class=PDFResponse,
    responses=error_responses(404),
    summary="The report as a PDF",
)
def get_report_pdf(report_id: IdPath, db: SessionDep, store: StoreDep, _user: CurrentUser) -> Any:
    report = reports.get_report(db, report_id)
    path = reporting.rendered_report(db, reports_dir=store.reports_dir, report=report, kind="pdf")
    return FileResponse(
        path,
        media_type="application/pdf",
        filename=f"tremor-report-{report_id}.pdf",
        content_disposition_type="inline",
    )


@router.get(
    "/{report_id}",
    response_model=ReportPublic,
    responses=error_responses(404),
    summary="A report with its result (the report JSON)",
)
def get_report(report_id: IdPath, db: SessionDep, _user: CurrentUser) -> ReportPublic:
    return ReportPublic.model_validate(reports.get_report(db, report_id))


@router.delete(
    "/{report_id}",
    response_model=DeletionPublic,
    responses=error_responses(404, 409),
    summary="Delete a report and its renderings (audited)",
)
def delete_report(
    report_id: IdPath,
    db: SessionDep,
    store: StoreDep,
    user: WriterUser,
    cascade: Cascade = False,
) -> DeletionPublic:
    report = reports.get_report(db, report_id)
    done = deletion.delete_report(
        db,
        actor=user,
        report=report,
        cascade=cascade,
        recordings_dir=store.recordings_dir,
        reports_dir=store.reports_dir,
    )
    return DeletionPublic.model_validate(done)


@router.get(
    "/{report_id}/tmd-recommendations",
    response_model=Page[TmdRecommendationPublic],
    responses=error_responses(404),
    summary="TMD recommendations made from this report",
)
def list_tmd_recommendations(
    report_id: IdPath, db: SessionDep, _user: CurrentUser, page: PageDep
) -> Page[TmdRecommendationPublic]:
    found = events.list_tmd_recommendations(
        db, report_id=report_id, limit=page.limit, offset=page.offset
    )
    return Page[TmdRecommendationPublic].model_validate(found)


class TmdRequest(InputModel):
    """What to optimise; the patient's body mass and height are taken from the patient record
    when not given. Unknown keys are refused, as in every request body."""

    # the model's own ranges (tremorlab.biomech), as the CLI's: one place says them
    body_mass_kg: float | None = Field(
        default=None, ge=BODY_MASS_RANGE_KG[0], le=BODY_MASS_RANGE_KG[1]
    )
    height_m: float | None = Field(default=None, ge=HEIGHT_RANGE_M[0], le=HEIGHT_RANGE_M[1])
    n: int = Field(default=3, ge=1, le=MAX_TMDS, description="number of TMDs")
    mass_ratio: float = Field(
        default=0.02, gt=0, le=MAX_MASS_RATIO, description="total TMD mass / arm mass"
    )
    segment: Literal["forearm", "palm"] = "palm"
    position: float = Field(default=0.45, gt=0, le=1.0, description="fraction of the segment")


@router.post(
    "/{report_id}/tmd-recommendations",
    response_model=TmdRecommendationPublic,
    status_code=status.HTTP_201_CREATED,
    responses=error_responses(404, 422),
    summary="Recommend passive tuned-mass dampers from this report (stored, audited)",
)
def create_tmd_recommendation(
    report_id: IdPath,
    body: TmdRequest,
    db: SessionDep,
    settings: SettingsDep,
    user: WriterUser,
) -> TmdRecommendationPublic:
    report = reports.get_report(db, report_id)
    recording = db.get(Recording, report.recording_id)
    patient = db.get(Patient, recording.patient_id) if recording and recording.patient_id else None
    mass = body.body_mass_kg or (patient.body_mass_kg if patient else None)
    height = body.height_m or (patient.height_m if patient else None)
    if mass is None or height is None:
        raise AnalysisError(
            "a TMD recommendation needs the patient's body mass and height: give body_mass_kg "
            "and height_m, or record them on the patient"
        )
    parameters = {**body.model_dump(), "body_mass_kg": mass, "height_m": height}
    db.commit()  # end the read transaction before the computation
    result = compute.run(
        recommend_from_report,
        settings.report_isolation,
        report.result,
        body_mass_kg=mass,
        height_m=height,
        n=body.n,
        mass_ratio=body.mass_ratio,
        segment=body.segment,
        position=body.position,
    )
    rec = events.add_tmd_recommendation(
        db, actor=user, report_id=report_id, parameters=parameters, result=result
    )
    return TmdRecommendationPublic.model_validate(rec)
