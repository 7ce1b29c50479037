"""Recordings: streamed multipart upload, metadata, downloads, and reports made from them."""

import shutil
import tempfile
from functools import partial
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Body, Query, Request, Response, status
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse
from pydantic import BeforeValidator, ValidationError
from starlette.background import BackgroundTask

from tremorlab.api import reporting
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
    UPLOAD_FORM_SCHEMA,
    DeletionPublic,
    Page,
    RecordingPublic,
    RecordingUpdate,
    RecordingUploadFields,
    ReportCreate,
    ReportPublic,
)
from tremorlab.api.schemas.common import MAX_ID, Instant, SearchText
from tremorlab.api.uploads import receive_upload
from tremorlab.recordings.io import RecordingFormat
from tremorlab.store import InvalidInputError, RecordingSource, deletion, recordings
from tremorlab.store.errors import NotFoundError
from tremorlab.store.models import Recording

__all__ = ["router"]

router = APIRouter(prefix="/recordings", tags=["recordings"], responses=AUTH_ERRORS)


class CSVResponse(Response):
    media_type = "text/csv"


class BinaryResponse(Response):
    media_type = "application/octet-stream"


def _form_fields(raw: dict[str, str]) -> RecordingUploadFields:
    values = {k: v for k, v in raw.items() if v.strip() != ""}
    try:
        return RecordingUploadFields.model_validate(values)
    except ValidationError as err:
        first = err.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "form"
        msg = str(first["msg"]).removeprefix("Value error, ")
        raise InvalidInputError(f"{where} in the form: {msg[:1].lower()}{msg[1:]}") from None


@router.post(
    "",
    response_model=RecordingPublic,
    status_code=status.HTTP_201_CREATED,
    responses=error_responses(404, 413),
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {"multipart/form-data": {"schema": UPLOAD_FORM_SCHEMA}},
        }
    },
    summary="Upload a recording (CSV, EDF+/BDF, TSDF as a .zip)",
)
async def upload_recording(
    request: Request, db: SessionDep, store: StoreDep, user: WriterUser
) -> RecordingPublic:
    """Multipart form: ``file`` and optionally ``patient_id``, ``session_id``, ``fs_hz`` (for
    CSV without a time column) and ``notes``. The file is streamed to disk, refused over the size
    limit (413), read with TremorLab's readers and refused with one sentence if it cannot be read
    or holds NaN/inf (422); only then is it stored. A refused upload leaves nothing behind."""
    received = await receive_upload(
        request,
        staging=partial(recordings.staging_path, store.recordings_dir),
        max_file_bytes=store.max_recording_bytes,
    )
    try:
        fields = _form_fields(received.fields)
        if received.file is None:
            raise InvalidInputError("the upload has no 'file' part: send the recording as 'file'")
        recording = await run_in_threadpool(
            partial(
                recordings.ingest_recording,
                db,
                recordings_dir=store.recordings_dir,
                actor=user,
                file=received.file,
                original_name=received.filename or received.file.name,
                source=RecordingSource.upload,
                patient_id=fields.patient_id,
                session_id=fields.session_id,
                fs_hz=fields.fs_hz,
                max_bytes=store.max_recording_bytes,
                sha256=received.sha256,
                notes=fields.notes,
            )
        )
    finally:
        received.discard()
    return RecordingPublic.model_validate(recording)


@router.get("", response_model=Page[RecordingPublic], summary="List recordings, newest first")
def list_recordings(
    db: SessionDep,
    _user: CurrentUser,
    page: PageDep,
    patient_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    session_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    source: Annotated[RecordingSource | None, Query()] = None,
    format: Annotated[
        RecordingFormat | None,
        BeforeValidator(lambda v: v.lower() if isinstance(v, str) else v),
        Query(description="csv, edf, bdf, tsdf or native (any case)."),
    ] = None,
    sha256: Annotated[SearchText | None, Query(pattern=r"^[0-9a-fA-F]{64}$")] = None,
    since: Annotated[Instant | None, Query(description="Stored at or after.")] = None,
    until: Annotated[Instant | None, Query(description="Stored before.")] = None,
) -> Page[RecordingPublic]:
    found = recordings.list_recordings(
        db,
        limit=page.limit,
        offset=page.offset,
        patient_id=patient_id,
        session_id=session_id,
        source=source,
        fmt=format,
        sha256=sha256,
        since=since,
        until=until,
    )
    return Page[RecordingPublic].model_validate(found)


def _cleanup(directory: Path) -> BackgroundTask:
    return BackgroundTask(shutil.rmtree, directory, ignore_errors=True)


def _export(store_dir: Path, recording: Recording, fmt: recordings.ExportFormat) -> FileResponse:
    directory = Path(tempfile.mkdtemp(prefix="tremorlab-export-"))
    stem = Path(recording.original_name).stem or f"recording-{recording.id}"
    try:
        path = recordings.export_recording(store_dir, recording, fmt, directory / f"{stem}.{fmt}")
    except BaseException:
        shutil.rmtree(directory, ignore_errors=True)
        raise
    media = "text/csv" if fmt == "csv" else "application/octet-stream"
    return FileResponse(path, media_type=media, filename=path.name, background=_cleanup(directory))


@router.get(
    "/{recording_id}.csv",
    response_class=CSVResponse,
    responses=error_responses(404),
    summary="Download as CSV (TremorLab's CSV convention, file units)",
)
def download_csv(recording_id: IdPath, db: SessionDep, store: StoreDep, _user: CurrentUser) -> Any:
    recording = recordings.get_recording(db, recording_id)
    return _export(store.recordings_dir, recording, "csv")


@router.get(
    "/{recording_id}.edf",
    response_class=BinaryResponse,
    responses=error_responses(404),
    summary="Download as EDF+",
)
def download_edf(recording_id: IdPath, db: SessionDep, store: StoreDep, _user: CurrentUser) -> Any:
    recording = recordings.get_recording(db, recording_id)
    return _export(store.recordings_dir, recording, "edf")


@router.get(
    "/{recording_id}.bdf",
    response_class=BinaryResponse,
    responses=error_responses(404),
    summary="Download as BDF+ (24-bit: 256 times EDF's resolution)",
)
def download_bdf(recording_id: IdPath, db: SessionDep, store: StoreDep, _user: CurrentUser) -> Any:
    recording = recordings.get_recording(db, recording_id)
    return _export(store.recordings_dir, recording, "bdf")


@router.get("/{recording_id}.{suffix}", include_in_schema=False)
def download_other(recording_id: str, suffix: str, _user: CurrentUser) -> Any:
    """Any other suffix: what is offered, in one sentence (before: "recording_id ... should be
    a valid integer", the next route's)."""
    raise NotFoundError(
        f"recordings are downloaded as .csv, .edf or .bdf, or as the original file "
        f"(/recordings/{{id}}/file), not as .{suffix[:20]}"
    )


@router.get(
    "/{recording_id}/file",
    response_class=BinaryResponse,
    responses=error_responses(404),
    summary="Download the original file as uploaded",
)
def download_original(
    recording_id: IdPath, db: SessionDep, store: StoreDep, _user: CurrentUser
) -> Any:
    recording = recordings.get_recording(db, recording_id)
    path = recordings.recording_path(store.recordings_dir, recording)
    return FileResponse(
        path, media_type="application/octet-stream", filename=recording.original_name
    )


@router.get(
    "/{recording_id}",
    response_model=RecordingPublic,
    responses=error_responses(404),
    summary="A recording's metadata",
)
def get_recording(recording_id: IdPath, db: SessionDep, _user: CurrentUser) -> RecordingPublic:
    return RecordingPublic.model_validate(recordings.get_recording(db, recording_id))


@router.patch(
    "/{recording_id}",
    response_model=RecordingPublic,
    responses=error_responses(404, 409),
    summary="Assign a recording to a patient or session, or change its notes",
)
def update_recording(
    recording_id: IdPath, body: RecordingUpdate, db: SessionDep, user: WriterUser
) -> RecordingPublic:
    recording = recordings.get_recording(db, recording_id)
    changed = recordings.update_recording(
        db, actor=user, recording=recording, changes=body.model_dump(exclude_unset=True)
    )
    return RecordingPublic.model_validate(changed)


@router.delete(
    "/{recording_id}",
    response_model=DeletionPublic,
    responses=error_responses(404, 409),
    summary="Delete a recording and its file (audited; cascade=true takes its reports too)",
)
def delete_recording(
    recording_id: IdPath,
    db: SessionDep,
    store: StoreDep,
    user: WriterUser,
    cascade: Cascade = False,
) -> DeletionPublic:
    recording = recordings.get_recording(db, recording_id)
    done = deletion.delete_recording(
        db,
        actor=user,
        recording=recording,
        cascade=cascade,
        recordings_dir=store.recordings_dir,
        reports_dir=store.reports_dir,
    )
    return DeletionPublic.model_validate(done)


@router.post(
    "/{recording_id}/reports",
    response_model=ReportPublic,
    status_code=status.HTTP_201_CREATED,
    responses={
        200: {"model": ReportPublic, "description": "The same report was already stored."},
        **error_responses(404),
    },
    summary="Make the spectral report of a recording (or of a trial or time span of it)",
)
def create_report(
    recording_id: IdPath,
    db: SessionDep,
    store: StoreDep,
    settings: SettingsDep,
    user: WriterUser,
    response: Response,
    body: Annotated[ReportCreate | None, Body()] = None,
) -> ReportPublic:
    """Parameters are those of the report (all optional). The answer's ``result`` is the report
    JSON (docs/api.md). A report of the same recording, trial and parameters is returned from
    the store (200, ``cached: true``) instead of being computed again (201).

    A plain ``def``: FastAPI runs it in its worker threadpool, which waits for the report's
    worker process (:mod:`tremorlab.api.compute`); the event loop is never blocked."""
    body = body or ReportCreate()
    values = body.model_dump(exclude_none=True, exclude={"trial_id"})
    request = reporting.prepare_report(
        db, recording_id=recording_id, values=values, trial_id=body.trial_id
    )
    report, cached = reporting.create_report(
        db,
        recordings_dir=store.recordings_dir,
        actor=user,
        request=request,
        isolation=settings.report_isolation,
    )
    if cached:
        response.status_code = status.HTTP_200_OK
    public = ReportPublic.model_validate(report)
    return public.model_copy(update={"cached": cached})
