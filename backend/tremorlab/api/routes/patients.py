"""Patients: CRUD, explicit deletes, and the longitudinal view."""

from typing import Annotated

from fastapi import APIRouter, Query, status

from tremorlab.api.deps import (
    CurrentUser,
    IdPath,
    LiveSessionIds,
    PageDep,
    SessionDep,
    StoreDep,
    WriterUser,
)
from tremorlab.api.errors import AUTH_ERRORS, error_responses
from tremorlab.api.schemas import (
    DeletionPublic,
    LongitudinalPublic,
    Page,
    PatientCreate,
    PatientPublic,
    PatientUpdate,
)
from tremorlab.api.schemas.common import SearchText
from tremorlab.store import Task, deletion, longitudinal, patients

__all__ = ["router"]

router = APIRouter(prefix="/patients", tags=["patients"], responses=AUTH_ERRORS)
Cascade = Annotated[
    bool, Query(description="Also delete what depends on it (else 409 when anything does).")
]


@router.get("", response_model=Page[PatientPublic], summary="List patients")
def list_patients(
    db: SessionDep,
    _user: CurrentUser,
    page: PageDep,
    q: Annotated[SearchText | None, Query(max_length=64, description="Start of the code.")] = None,
    diagnosis: Annotated[
        SearchText | None, Query(max_length=200, description="Part of it.")
    ] = None,
) -> Page[PatientPublic]:
    found = patients.list_patients(
        db, limit=page.limit, offset=page.offset, q=q, diagnosis=diagnosis
    )
    return Page[PatientPublic].model_validate(found)


@router.post(
    "",
    response_model=PatientPublic,
    status_code=status.HTTP_201_CREATED,
    responses=error_responses(409),
    summary="Create a patient",
)
def create_patient(body: PatientCreate, db: SessionDep, user: WriterUser) -> PatientPublic:
    patient = patients.create_patient(db, actor=user, **body.model_dump(exclude_none=True))
    return PatientPublic.model_validate(patient)


@router.get(
    "/{patient_id}",
    response_model=PatientPublic,
    responses=error_responses(404),
    summary="A patient",
)
def get_patient(patient_id: IdPath, db: SessionDep, _user: CurrentUser) -> PatientPublic:
    return PatientPublic.model_validate(patients.get_patient(db, patient_id))


@router.patch(
    "/{patient_id}",
    response_model=PatientPublic,
    responses=error_responses(404, 409),
    summary="Change a patient",
)
def update_patient(
    patient_id: IdPath, body: PatientUpdate, db: SessionDep, user: WriterUser
) -> PatientPublic:
    patient = patients.get_patient(db, patient_id)
    changed = patients.update_patient(
        db, actor=user, patient=patient, changes=body.model_dump(exclude_unset=True)
    )
    return PatientPublic.model_validate(changed)


@router.delete(
    "/{patient_id}",
    response_model=DeletionPublic,
    responses=error_responses(404, 409),
    summary="Delete a patient (audited; cascade=true takes its sessions and recordings too)",
)
def delete_patient(
    patient_id: IdPath,
    db: SessionDep,
    store: StoreDep,
    user: WriterUser,
    live: LiveSessionIds,
    cascade: Cascade = False,
) -> DeletionPublic:
    patient = patients.get_patient(db, patient_id)
    done = deletion.delete_patient(
        db,
        actor=user,
        patient=patient,
        cascade=cascade,
        recordings_dir=store.recordings_dir,
        reports_dir=store.reports_dir,
        live=live,
    )
    return DeletionPublic.model_validate(done)


@router.get(
    "/{patient_id}/longitudinal",
    response_model=LongitudinalPublic,
    responses=error_responses(404),
    summary="Peak frequency, tremor power and amplitude per session and task over time",
)
def get_longitudinal(
    patient_id: IdPath,
    db: SessionDep,
    _user: CurrentUser,
    task: Annotated[Task | None, Query()] = None,
) -> LongitudinalPublic:
    return LongitudinalPublic.model_validate(
        longitudinal.longitudinal(db, patient_id=patient_id, task=task)
    )
