"""The 3D arm: where the viewer is (``GET /viz``) and what it shows (``PUT /viz``)."""

from typing import Any, Literal, Self

from fastapi import APIRouter, Request
from pydantic import BaseModel, Field, model_validator

from tremorlab.api.deps import CurrentUser, SessionDep, WriterUser
from tremorlab.api.errors import AUTH_ERRORS, error_responses
from tremorlab.api.schemas.common import Id, InputModel
from tremorlab.biomech.anthropometry import winter_2009
from tremorlab.errors import AnalysisError, ConfigError
from tremorlab.store import sessions
from tremorlab.store.errors import NotFoundError
from tremorlab.store.models import Patient, TmdRecommendation
from tremorlab.store.records import fetch
from tremorlab.viz import ArmGeometry, VizServer

__all__ = ["VizPublic", "VizSceneRequest", "router"]

router = APIRouter(prefix="/viz", tags=["viz"], responses=AUTH_ERRORS)


class VizPublic(BaseModel):
    """Where the 3D arm is served and what it shows."""

    available: bool = Field(description="False when the server runs without the 3D arm.")
    url: str | None = Field(description="The viewer's address, for an iframe.")
    mode: Literal["idle", "live", "tmd"]
    session_id: int | None = Field(description="The live session followed (mode live).")
    recommendation_id: int | None = Field(description="The TMD recommendation shown (mode tmd).")
    exaggeration: float = Field(description="Drawn wrist angle / tracked tremor angle.")
    updates_shown: int = Field(description="Live updates drawn since the session was followed.")
    status: str = Field(description="The line the scene shows.")
    detail: str | None = Field(default=None, description="Why the 3D arm is not available.")


class VizSceneRequest(InputModel):
    """What the 3D arm should show: the arm at rest, a live session, or a TMD recommendation."""

    show: Literal["idle", "live", "tmd"]
    session_id: Id | None = Field(default=None, description="The live session (show=live).")
    recommendation_id: Id | None = Field(
        default=None, description="The TMD recommendation (show=tmd)."
    )
    exaggeration: float | None = Field(
        default=None, ge=1, le=50, description="Drawn wrist angle / tracked tremor angle."
    )

    @model_validator(mode="after")
    def _target_given(self) -> Self:
        if self.show == "live" and self.session_id is None:
            raise ValueError("show=live needs the session_id of a running live session")
        if self.show == "tmd" and self.recommendation_id is None:
            raise ValueError("show=tmd needs a recommendation_id")
        return self


_DISABLED = "the 3D arm is switched off on this server (TREMORLAB_VISER_ENABLED=false)"


def _viz(request: Request) -> VizServer | None:
    viz: VizServer | None = getattr(request.app.state, "viz", None)
    return viz


def _public(request: Request) -> VizPublic:
    viz = _viz(request)
    if viz is None:
        return VizPublic(
            available=False,
            url=None,
            mode="idle",
            session_id=None,
            recommendation_id=None,
            exaggeration=1.0,
            updates_shown=0,
            status="not running",
            detail=_DISABLED,
        )
    state = viz.state()
    return VizPublic(
        available=True,
        url=viz.url(request.url.hostname),
        mode=state.mode,
        session_id=state.session_id,
        recommendation_id=state.recommendation_id,
        exaggeration=state.exaggeration,
        updates_shown=state.updates_shown,
        status=state.status,
    )


def _patient_geometry(db: SessionDep, session_id: int) -> ArmGeometry | None:
    """The patient's segment lengths (Winter 2009) when their mass and height are recorded."""
    patient = db.get(Patient, sessions.get_session(db, session_id).patient_id)
    if patient is None or patient.body_mass_kg is None or patient.height_m is None:
        return None
    try:
        return ArmGeometry.from_segments(winter_2009(patient.body_mass_kg, patient.height_m))
    except AnalysisError:  # outside the table's range: the default arm
        return None


def _follow_live(request: Request, viz: VizServer, session_id: int, db: SessionDep) -> None:
    live: Any = getattr(request.app.state, "live", None)
    if live is None:
        raise NotFoundError(f"there is no live session {session_id}")
    geometry = _patient_geometry(db, session_id)  # before subscribing: nothing to undo
    subscription = live.subscribe(session_id, person=False)  # not a viewer
    viz.follow(
        session_id,
        subscription,
        geometry=geometry,
        on_end=lambda: live.unsubscribe(session_id, subscription),
    )


@router.get("", response_model=VizPublic, summary="Where the 3D arm is served, what it shows")
def get_viz(request: Request, _user: CurrentUser) -> VizPublic:
    return _public(request)


@router.put(
    "",
    response_model=VizPublic,
    responses=error_responses(404, 422),
    summary="Show the arm at rest, follow a live session, or show a TMD recommendation",
)
async def put_viz(
    body: VizSceneRequest, request: Request, db: SessionDep, _user: WriterUser
) -> VizPublic:
    # Clinicians and admins: the scene is shared by every viewer, so a viewer may watch it
    # but not change what the others see.
    viz = _viz(request)
    if viz is None:
        raise ConfigError(_DISABLED)
    if body.exaggeration is not None:
        viz.set_exaggeration(body.exaggeration)
    if body.show == "idle":
        viz.show_idle()
    elif body.show == "tmd" and body.recommendation_id is not None:
        rec = fetch(db, TmdRecommendation, body.recommendation_id, "TMD recommendation")
        viz.show_recommendation(rec.id, rec.result)
    elif body.show == "live" and body.session_id is not None:
        _follow_live(request, viz, body.session_id, db)
    return _public(request)
