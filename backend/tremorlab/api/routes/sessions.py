"""Clinical sessions: CRUD, filters, explicit deletes, stimulation events."""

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
from tremorlab.api.routes.patients import Cascade
from tremorlab.api.schemas import (
    DeletionPublic,
    Page,
    SessionCreate,
    SessionPublic,
    SessionUpdate,
    StimulationEventPublic,
)
from tremorlab.api.schemas.common import MAX_ID, Instant
from tremorlab.store import SessionStatus, Task, deletion, events, sessions

__all__ = ["router"]

router = APIRouter(prefix="/sessions", tags=["sessions"], responses=AUTH_ERRORS)


@router.get("", response_model=Page[SessionPublic], summary="List sessions, newest first")
def list_sessions(
    db: SessionDep,
    _user: CurrentUser,
    page: PageDep,
    patient_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    clinician_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    status: Annotated[SessionStatus | None, Query()] = None,
    task: Annotated[Task | None, Query(description="Sessions with a trial of this task.")] = None,
    since: Annotated[Instant | None, Query(description="Started at or after.")] = None,
    until: Annotated[Instant | None, Query(description="Started before.")] = None,
) -> Page[SessionPublic]:
    found = sessions.list_sessions(
        db,
        limit=page.limit,
        offset=page.offset,
        patient_id=patient_id,
        clinician_id=clinician_id,
        status=status,
        task=task,
        since=since,
        until=until,
    )
    return Page[SessionPublic].model_validate(found)


@router.post(
    "",
    response_model=SessionPublic,
    status_code=status.HTTP_201_CREATED,
    responses=error_responses(404),
    summary="Create a session",
)
def create_session(body: SessionCreate, db: SessionDep, user: WriterUser) -> SessionPublic:
    session = sessions.create_session(db, actor=user, **body.model_dump(exclude_none=True))
    return SessionPublic.model_validate(session)


@router.get(
    "/{session_id}",
    response_model=SessionPublic,
    responses=error_responses(404),
    summary="A session",
)
def get_session(session_id: IdPath, db: SessionDep, _user: CurrentUser) -> SessionPublic:
    return SessionPublic.model_validate(sessions.get_session(db, session_id))


@router.patch(
    "/{session_id}",
    response_model=SessionPublic,
    responses=error_responses(404),
    summary="Change a session",
)
def update_session(
    session_id: IdPath, body: SessionUpdate, db: SessionDep, user: WriterUser
) -> SessionPublic:
    session = sessions.get_session(db, session_id)
    changed = sessions.update_session(
        db, actor=user, session=session, changes=body.model_dump(exclude_unset=True)
    )
    return SessionPublic.model_validate(changed)


@router.delete(
    "/{session_id}",
    response_model=DeletionPublic,
    responses=error_responses(404, 409),
    summary="Delete a session (audited; cascade=true takes its trials and recordings too)",
)
def delete_session(
    session_id: IdPath,
    db: SessionDep,
    store: StoreDep,
    user: WriterUser,
    live: LiveSessionIds,
    cascade: Cascade = False,
) -> DeletionPublic:
    session = sessions.get_session(db, session_id)
    done = deletion.delete_session(
        db,
        actor=user,
        session=session,
        cascade=cascade,
        recordings_dir=store.recordings_dir,
        reports_dir=store.reports_dir,
        live=live,
    )
    return DeletionPublic.model_validate(done)


@router.get(
    "/{session_id}/stimulation-events",
    response_model=Page[StimulationEventPublic],
    responses=error_responses(404),
    summary="The FES output changes of a session, in time order",
)
def list_stimulation_events(
    session_id: IdPath, db: SessionDep, _user: CurrentUser, page: PageDep
) -> Page[StimulationEventPublic]:
    found = events.list_stimulation_events(
        db, session_id=session_id, limit=page.limit, offset=page.offset
    )
    return Page[StimulationEventPublic].model_validate(found)
