"""Trials inside sessions: CRUD, filters, deletes."""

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
from tremorlab.api.schemas import DeletionPublic, Page, TrialCreate, TrialPublic, TrialUpdate
from tremorlab.api.schemas.common import MAX_ID, SearchText
from tremorlab.store import Side, Task, deletion, sessions

__all__ = ["router"]

router = APIRouter(prefix="/trials", tags=["trials"], responses=AUTH_ERRORS)


@router.get("", response_model=Page[TrialPublic], summary="List trials")
def list_trials(
    db: SessionDep,
    _user: CurrentUser,
    page: PageDep,
    session_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    patient_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    recording_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    task: Annotated[Task | None, Query()] = None,
    condition: Annotated[SearchText | None, Query(max_length=64)] = None,
    side: Annotated[Side | None, Query()] = None,
) -> Page[TrialPublic]:
    found = sessions.list_trials(
        db,
        limit=page.limit,
        offset=page.offset,
        session_id=session_id,
        patient_id=patient_id,
        recording_id=recording_id,
        task=task,
        condition=condition.lower() if condition else None,
        side=side,
    )
    return Page[TrialPublic].model_validate(found)


@router.post(
    "",
    response_model=TrialPublic,
    status_code=status.HTTP_201_CREATED,
    responses=error_responses(404),
    summary="Create a trial in a session",
)
def create_trial(body: TrialCreate, db: SessionDep, user: WriterUser) -> TrialPublic:
    trial = sessions.create_trial(db, actor=user, **body.model_dump(exclude_none=True))
    return TrialPublic.model_validate(trial)


@router.get(
    "/{trial_id}", response_model=TrialPublic, responses=error_responses(404), summary="A trial"
)
def get_trial(trial_id: IdPath, db: SessionDep, _user: CurrentUser) -> TrialPublic:
    return TrialPublic.model_validate(sessions.get_trial(db, trial_id))


@router.patch(
    "/{trial_id}",
    response_model=TrialPublic,
    responses=error_responses(404),
    summary="Change a trial",
)
def update_trial(
    trial_id: IdPath, body: TrialUpdate, db: SessionDep, user: WriterUser
) -> TrialPublic:
    trial = sessions.get_trial(db, trial_id)
    changed = sessions.update_trial(
        db, actor=user, trial=trial, changes=body.model_dump(exclude_unset=True)
    )
    return TrialPublic.model_validate(changed)


@router.delete(
    "/{trial_id}",
    response_model=DeletionPublic,
    responses=error_responses(404, 409),
    summary="Delete a trial (audited; its reports stay as reports of the recording)",
)
def delete_trial(
    trial_id: IdPath, db: SessionDep, store: StoreDep, user: WriterUser, live: LiveSessionIds
) -> DeletionPublic:
    trial = sessions.get_trial(db, trial_id)
    done = deletion.delete_trial(
        db,
        actor=user,
        trial=trial,
        recordings_dir=store.recordings_dir,
        reports_dir=store.reports_dir,
        live=live,
    )
    return DeletionPublic.model_validate(done)
