"""Live sessions: start, record, mark trials, FES, e-stop, stop; the WebSocket stream.

The protocol is docs/live.md. Handlers translate and delegate to
:class:`tremorlab.api.live.LiveManager` (``app.state.live``).
"""

import asyncio
import contextlib
import logging
from typing import Annotated, Any, Literal

import anyio
from fastapi import (
    APIRouter,
    Depends,
    Header,
    Query,
    Request,
    WebSocket,
    WebSocketDisconnect,
    status,
)
from fastapi.security import HTTPAuthorizationCredentials
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from tremorlab.api.cookies import STOP_KEY_HEADER
from tremorlab.api.deps import (
    SESSION_COOKIE,
    CurrentUser,
    IdPath,
    SessionDep,
    SettingsDep,
    WriterUser,
    bearer_scheme,
    cookie_scheme,
    get_stop_user,
    verify_credential,
)
from tremorlab.api.errors import (
    AUTH_ERRORS,
    DATABASE_ERRORS,
    DATABASE_UNAVAILABLE,
    error_responses,
)
from tremorlab.api.live import LiveManager
from tremorlab.api.schemas.common import MAX_ID, InputModel
from tremorlab.devices.ports import list_serial_ports
from tremorlab.devices.protocols import PROTOCOL_NAMES
from tremorlab.errors import TremorLabError
from tremorlab.fes.controller import PatientConfig
from tremorlab.fes.stimulation import MuscleChannel
from tremorlab.live.hub import Subscription
from tremorlab.live.sources import SourceSpec
from tremorlab.store.enums import Side, Task
from tremorlab.store.errors import AuthenticationError, NotFoundError

__all__ = ["STOP_KEY_HEADER", "router"]

log = logging.getLogger(__name__)

router = APIRouter(prefix="/live", tags=["live"], responses=AUTH_ERRORS)


def _manager(request: Request) -> LiveManager:
    manager: LiveManager = request.app.state.live
    return manager


# --- schemas ------------------------------------------------------------------------------------
class _Input(InputModel):
    """A live request body: as every other (unknown keys, NaN, infinity and NUL characters
    refused; strings stripped). Before, NUL reached PostgreSQL, which cannot store it (500)."""


class SourceIn(_Input):
    kind: Literal["virtual", "serial"] = "virtual"
    protocol: Literal["tlb", "csv", "witmotion"] = "tlb"
    rate_hz: float = Field(default=100.0, ge=10, le=2000)
    port: str | None = Field(default=None, max_length=300)
    baud: int = Field(default=921_600, ge=1200, le=4_000_000)
    serial_number: str | None = Field(default=None, max_length=120)
    stimulator_port: str | None = Field(default=None, max_length=300)
    seed: int = Field(default=0, ge=0, le=2**31 - 1)
    tremor_hz: float = Field(default=5.0, ge=3.0, le=12.0)
    wrist_model: Literal["stiffness", "impedance"] = "impedance"
    active_damping: float = Field(default=0.05, ge=0.0, le=0.5)

    @model_validator(mode="after")
    def _check(self) -> "SourceIn":
        if self.kind == "virtual" and not 100 <= self.rate_hz <= 1000:
            raise ValueError("the virtual patient samples at 100 to 1000 Hz")
        if self.kind == "serial" and not (self.port or self.serial_number):
            raise ValueError("a serial source needs a port or a USB serial number")
        return self


class FesIn(_Input):
    """The patient's stimulation: fixed current and comfort pulse widths per muscle."""

    current_ma: tuple[float, float] = (20.0, 20.0)
    pw_min_us: tuple[float, float] = (100.0, 100.0)
    pw_max_us: tuple[float, float] = (300.0, 300.0)
    channels: tuple[int, int] = (1, 2)
    frequency_hz: float = Field(
        default=30.0,
        ge=10,
        le=100,
        description="stimulation frequency, Hz (30 in Bó & Poignet); the device gives the "
        "nearest its timing can (a RehaStim 2: 29.85 Hz for 30), and the status and the "
        "stimulation log say which",
    )
    m_ratio: float | None = Field(
        default=None, gt=0.05, lt=20, description="M_f / M_e from the active identification"
    )
    on_threshold: float = Field(default=0.05, gt=0, description="P to start, signal unit²")
    off_threshold: float = Field(default=0.025, gt=0, description="P to suspend, signal unit²")
    power_ref: float = Field(default=1.0, gt=0, description="P normalising the PI error")
    settle_s: float = Field(default=2.0, ge=0, le=30, description="tracker settling, s")
    baseline_s: float = Field(default=3.0, gt=0, le=60, description="P baseline before, s")
    eval_s: float = Field(default=3.0, gt=0, le=60, description="P compared with it, s")
    hold_s: float = Field(default=5.0, ge=0, le=120, description="off after a back-off, s")

    @model_validator(mode="after")
    def _check(self) -> "FesIn":
        for i in range(2):
            if not 0 < self.current_ma[i] <= 130:
                raise ValueError("currents must be in (0, 130] mA")
            if not 20 <= self.pw_min_us[i] < self.pw_max_us[i] <= 500:
                raise ValueError("pulse widths must satisfy 20 <= min < max <= 500 µs")
        if self.channels[0] == self.channels[1]:
            raise ValueError("the flexor and the extensor need different channels")
        if self.off_threshold > self.on_threshold:
            raise ValueError("off_threshold must not exceed on_threshold")
        return self

    def patient(self) -> PatientConfig:
        flexor = MuscleChannel(
            self.channels[0], self.current_ma[0], self.pw_min_us[0], self.pw_max_us[0]
        )
        extensor = MuscleChannel(
            self.channels[1], self.current_ma[1], self.pw_min_us[1], self.pw_max_us[1]
        )
        base = PatientConfig()
        ratio = self.m_ratio or base.M_f / base.M_e
        return PatientConfig(
            flexor=flexor,
            extensor=extensor,
            M_f=base.M_f,
            M_e=base.M_f / ratio,
            frequency_hz=self.frequency_hz,
            on_threshold=self.on_threshold,
            off_threshold=self.off_threshold,
            power_ref=self.power_ref,
            settle_s=self.settle_s,
            baseline_s=self.baseline_s,
            eval_s=self.eval_s,
            hold_s=self.hold_s,
        )


class LiveStart(_Input):
    patient_id: int = Field(ge=1, le=MAX_ID)
    source: SourceIn = Field(default_factory=SourceIn)
    channel: str | None = Field(default=None, max_length=64)
    task: Task = Task.postural
    side: Side | None = Side.right
    fes: FesIn | None = None
    notes: str | None = Field(default=None, max_length=4000)


class TrialIn(_Input):
    task: Task = Task.postural
    side: Side | None = None
    condition: str = Field(default="baseline", min_length=1, max_length=64)

    @field_validator("condition", mode="after")
    @classmethod
    def _lower(cls, value: str) -> str:
        """Stored lower-case, as POST /trials stores it (the ?condition= filter lower-cases)."""
        return value.lower()


class LiveStatus(BaseModel):
    """A running session's status (docs/live.md); extra keys may be added."""

    model_config = ConfigDict(extra="allow")

    session_id: int
    patient_id: int
    state: str
    source: dict[str, Any]
    channel: dict[str, Any]
    recording: dict[str, Any]
    trial: dict[str, Any] | None
    trials: list[dict[str, Any]]
    fes: dict[str, Any] | None
    counters: dict[str, Any]
    started_at: str


class LiveResult(LiveStatus):
    recording_id: int | None
    reports: list[dict[str, Any]]
    attenuation: list[dict[str, Any]]
    notes: list[str]


class SourcesOut(BaseModel):
    ports: list[dict[str, Any]]
    virtual: bool
    protocols: list[str]


# --- routes -------------------------------------------------------------------------------------
@router.get("/sources", response_model=SourcesOut, summary="Serial ports and the virtual patient")
def list_sources(_user: CurrentUser) -> SourcesOut:
    return SourcesOut(
        ports=[p.to_dict() for p in list_serial_ports()],
        virtual=True,
        protocols=list(PROTOCOL_NAMES),
    )


@router.get("/sessions", response_model=list[LiveStatus], summary="Running live sessions")
def list_live(request: Request, _user: CurrentUser) -> list[LiveStatus]:
    return [LiveStatus.model_validate(s) for s in _manager(request).statuses()]


@router.post(
    "/sessions",
    response_model=LiveStatus,
    status_code=status.HTTP_201_CREATED,
    responses=error_responses(400, 404, 409, 422),
    summary="Start a live session (previewing: data flow, nothing recorded yet)",
)
def start_live(request: Request, body: LiveStart, db: SessionDep, user: WriterUser) -> LiveStatus:
    s = body.source
    spec = SourceSpec(
        kind=s.kind,
        protocol=s.protocol,
        rate_hz=s.rate_hz,
        port=s.port,
        baud=s.baud,
        serial_number=s.serial_number,
        stimulator_port=s.stimulator_port,
        seed=s.seed,
        tremor_hz=s.tremor_hz,
        wrist_model=s.wrist_model,
        active_damping=s.active_damping,
    )
    notes = body.notes or f"{body.task.value} task, {body.side.value if body.side else '-'} side"
    out = _manager(request).start(
        db,
        actor=user,
        patient_id=body.patient_id,
        source=spec,
        channel=body.channel,
        fes=body.fes.patient() if body.fes else None,
        notes=notes,
    )
    return LiveStatus.model_validate(out)


@router.get(
    "/sessions/{session_id}",
    response_model=LiveStatus,
    responses=error_responses(404),
    summary="A running session's status and counters",
)
def get_live(session_id: IdPath, request: Request, _user: CurrentUser) -> LiveStatus:
    return LiveStatus.model_validate(_manager(request).status(session_id))


@router.post(
    "/sessions/{session_id}/record",
    response_model=LiveStatus,
    responses=error_responses(404, 422),
    summary="Start recording (the .tlrec file, fsynced at least every second)",
)
def record_live(session_id: IdPath, request: Request, _user: WriterUser) -> LiveStatus:
    return LiveStatus.model_validate(_manager(request).record(session_id))


@router.post(
    "/sessions/{session_id}/trials",
    response_model=LiveStatus,
    responses=error_responses(404, 422),
    summary="Start a trial (ending the current one)",
)
def start_trial(
    session_id: IdPath, body: TrialIn, request: Request, db: SessionDep, user: WriterUser
) -> LiveStatus:
    out = _manager(request).start_trial(
        db,
        actor=user,
        session_id=session_id,
        task=body.task,
        side=body.side,
        condition=body.condition,
    )
    return LiveStatus.model_validate(out)


@router.post(
    "/sessions/{session_id}/trials/end",
    response_model=LiveStatus,
    responses=error_responses(404),
    summary="End the current trial",
)
def end_trial(session_id: IdPath, request: Request, db: SessionDep, user: WriterUser) -> LiveStatus:
    return LiveStatus.model_validate(
        _manager(request).end_trial(db, actor=user, session_id=session_id)
    )


@router.post(
    "/sessions/{session_id}/fes/enable",
    response_model=LiveStatus,
    responses=error_responses(400, 404, 409, 422),
    summary="Enable closed-loop FES (arms the safety layer)",
)
def enable_fes(session_id: IdPath, request: Request, _user: WriterUser) -> LiveStatus:
    return LiveStatus.model_validate(_manager(request).enable_fes(session_id))


async def _stop_allowed(
    session_id: IdPath,
    request: Request,
    settings: SettingsDep,
    bearer: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer_scheme)],
    cookie: Annotated[str | None, Depends(cookie_scheme)],
    stop_key: Annotated[
        str | None,
        Header(
            alias=STOP_KEY_HEADER,
            description="A stop key of this session (POST .../stop-key): stops without a sign-in",
        ),
    ] = None,
) -> str:
    """Who may stop this session's stimulation: the holder of one of its stop keys, or any
    signed-in user (:func:`tremorlab.api.deps.get_stop_user`). Returns the user's name."""
    if stop_key:
        holder = _manager(request).stop_key_holder(session_id, stop_key)
        if holder is not None:
            log.info("a stop of live session %s with the stop key of %r", session_id, holder)
            return holder
    try:
        return (await get_stop_user(request, settings, bearer, cookie)).username
    except AuthenticationError:
        if not stop_key:
            raise
        if _manager(request).stop_key_ended(session_id, stop_key):  # the page forgets it
            raise NotFoundError(f"there is no running live session {session_id}") from None
        raise AuthenticationError(
            f"this stop key is not one of live session {session_id}: sign in to stop it"
        ) from None


StopAllowed = Annotated[str, Depends(_stop_allowed)]


class StopKeyOut(BaseModel):
    session_id: int
    stop_key: str = Field(
        description=f"Send it in the {STOP_KEY_HEADER} header of this session's estop and "
        "fes/disable: they then need no sign-in. Valid until the session ends; it can only "
        "stop, and only this session (docs/live.md)"
    )


@router.post(
    "/sessions/{session_id}/stop-key",
    response_model=StopKeyOut,
    responses=error_responses(404),
    summary="A key that stops this session without a sign-in (kept by the page)",
)
def stop_key(session_id: IdPath, request: Request, user: CurrentUser) -> StopKeyOut:
    """Any signed-in user (viewers included: whoever may stop may keep the means to)."""
    key = _manager(request).issue_stop_key(session_id, username=user.username)
    return StopKeyOut(session_id=session_id, stop_key=key)


@router.post(
    "/sessions/{session_id}/fes/disable",
    response_model=LiveStatus,
    responses=error_responses(404),
    summary="Disable FES (stimulation stops)",
)
async def disable_fes(session_id: IdPath, request: Request, _user: StopAllowed) -> LiveStatus:
    """A stop path: see :func:`estop`."""
    return LiveStatus.model_validate(await _manager(request).stop_now(session_id, "disable_fes"))


class StopListenerOut(BaseModel):
    port: int | None = Field(
        description="The stop listener's TCP port on this server's host (null: none runs); "
        "POST the same stop paths there as well as here, at once (docs/live.md)"
    )


@router.get(
    "/stop-listener",
    response_model=StopListenerOut,
    summary="The stop listener's port (e-stops sent there too)",
)
def stop_listener(request: Request, _user: CurrentUser) -> StopListenerOut:
    listener = getattr(request.app.state, "stop_listener", None)
    if listener is None or not listener.running:
        return StopListenerOut(port=None)
    return StopListenerOut(port=listener.port)


@router.post(
    "/sessions/{session_id}/estop",
    response_model=LiveStatus,
    responses=error_responses(404),
    summary="Emergency stop (any signed-in user, viewers included)",
)
async def estop(session_id: IdPath, request: Request, _user: StopAllowed) -> LiveStatus:
    """Latched until reset. A stop path: the credential is checked on threads of its own, and
    while the database is down or slow (``stop_auth_wait_s``) one this server verified before
    is accepted; carried out on the live manager's own stop threads (it never waits for the
    shared worker threads). The stop listener serves the same path on its own port."""
    return LiveStatus.model_validate(await _manager(request).stop_now(session_id, "estop"))


@router.post(
    "/sessions/{session_id}/estop/reset",
    response_model=LiveStatus,
    responses=error_responses(404),
    summary="Release a latched e-stop (stimulation stays off until FES is enabled again)",
)
def reset_estop(session_id: IdPath, request: Request, _user: WriterUser) -> LiveStatus:
    return LiveStatus.model_validate(_manager(request).reset_estop(session_id))


@router.post(
    "/sessions/{session_id}/stop",
    response_model=LiveResult,
    responses=error_responses(404),
    summary="Stop: store the recording, trials, stimulation log, one report per trial",
)
def stop_live(session_id: IdPath, request: Request, user: WriterUser) -> LiveResult:
    return LiveResult.model_validate(_manager(request).stop(session_id, actor_id=user.id))


@router.post(
    "/sessions/{session_id}/virtual/unplug",
    response_model=LiveStatus,
    responses=error_responses(404, 422),
    summary="Unplug the virtual patient's IMU (to show what a lost sensor does)",
)
def virtual_unplug(session_id: IdPath, request: Request, _user: WriterUser) -> LiveStatus:
    return LiveStatus.model_validate(_manager(request).virtual_plug(session_id, plugged=False))


@router.post(
    "/sessions/{session_id}/virtual/replug",
    response_model=LiveStatus,
    responses=error_responses(404, 422),
    summary="Plug the virtual patient's IMU back in",
)
def virtual_replug(session_id: IdPath, request: Request, _user: WriterUser) -> LiveStatus:
    return LiveStatus.model_validate(_manager(request).virtual_plug(session_id, plugged=True))


# --- the stream ---------------------------------------------------------------------------------
STREAM_RECHECK_S = 10.0  # a stream's credential is checked again this often


def _close_reason(sentence: str) -> str:
    """``sentence`` cut to a WebSocket close reason's 123 bytes of UTF-8 (at a character's end:
    a reason cut inside a multi-byte character, or longer, fails the close)."""
    return sentence.encode()[:123].decode(errors="ignore")


@router.websocket("/{session_id}/stream")
async def stream(
    websocket: WebSocket,
    session_id: Annotated[int, IdPath],
    token: Annotated[str | None, Query(max_length=200)] = None,
) -> None:
    """About 30 updates a second of a running session (docs/live.md)."""
    app = websocket.app
    try:
        refusal = await asyncio.to_thread(_authenticate, app, websocket, token)
    except DATABASE_ERRORS:  # accepted first, so that the viewer gets the code and reason
        await websocket.accept()
        await websocket.close(code=status.WS_1013_TRY_AGAIN_LATER, reason=DATABASE_UNAVAILABLE)
        return
    if refusal is not None:
        # accepted first, so that the viewer gets the code and the sentence: refused at the
        # handshake, a browser sees only "1006, abnormal closure" and tries again for ever
        await websocket.accept()
        await websocket.send_json({"type": "error", "message": refusal})
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason=_close_reason(refusal))
        return
    manager: LiveManager = app.state.live
    sub: Subscription | None = None
    try:
        sub = manager.subscribe(session_id)
        hello = {
            "type": "hello",
            "session_id": session_id,
            "status": manager.status(session_id),
            "fs_hz": manager.get(session_id).config.source.rate_hz,
            "update_hz": manager.get(session_id).config.update_hz,
        }
    except BaseException as err:
        if sub is not None:  # a viewer that never gets its updates is not kept counted
            manager.unsubscribe(session_id, sub)
        if not isinstance(err, TremorLabError):
            raise
        await websocket.accept()
        await websocket.send_json({"type": "error", "message": str(err)})
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason=_close_reason(str(err)))
        return
    await websocket.accept()
    try:
        # A viewer sends nothing, but its close must be read to be answered at once and the
        # subscription dropped with it, not at the next update that fails to go out.
        async with anyio.create_task_group() as tasks:

            async def watch() -> None:
                await _until_closed(websocket)
                tasks.cancel_scope.cancel()

            async def recheck() -> None:
                # the credential is checked again while the stream runs: a token revoked (by
                # the API or `tremorlab tokens revoke`), a user deactivated, a sign-in ended or
                # expired ends the stream within STREAM_RECHECK_S (it streamed on until the
                # session ended, hours later); a database that does not answer ends nothing
                while True:
                    await anyio.sleep(STREAM_RECHECK_S)
                    try:
                        why = await asyncio.to_thread(_authenticate, app, websocket, token)
                    except DATABASE_ERRORS:
                        continue
                    if why is not None:
                        with contextlib.suppress(WebSocketDisconnect, RuntimeError):
                            await websocket.send_json({"type": "error", "message": why})
                            await websocket.close(
                                code=status.WS_1008_POLICY_VIOLATION, reason=_close_reason(why)
                            )
                        tasks.cancel_scope.cancel()
                        return

            tasks.start_soon(watch)
            tasks.start_soon(recheck)
            await _send_updates(websocket, hello, sub)
            tasks.cancel_scope.cancel()
    finally:
        manager.unsubscribe(session_id, sub)


async def _send_updates(websocket: WebSocket, hello: dict[str, Any], sub: Subscription) -> None:
    try:
        await websocket.send_json(hello)
        async for text in sub.texts():  # encoded once by the publisher, not once per viewer
            await websocket.send_text(text)
        with contextlib.suppress(RuntimeError):
            await websocket.close(code=status.WS_1000_NORMAL_CLOSURE)
    except (WebSocketDisconnect, RuntimeError):
        pass  # the viewer went away while an update was on its way


async def _until_closed(websocket: WebSocket) -> None:
    """Return when the viewer closes (or its connection drops); what it sends is ignored."""
    with contextlib.suppress(WebSocketDisconnect, RuntimeError):
        while (await websocket.receive())["type"] != "websocket.disconnect":
            pass


def _authenticate(app: Any, websocket: WebSocket, token: str | None) -> str | None:
    """An API token (``?token=``), or the session cookie from a page of this server: None, or
    why not in one sentence."""
    store = app.state.store
    with store.session() as db:
        try:
            if token:
                verify_credential(websocket, db, token, "token")
                return None
            cookie = websocket.cookies.get(SESSION_COOKIE)
            if not cookie:
                return "sign in (or give an API token as ?token=) to watch a live session"
            origin = websocket.headers.get("origin")
            host = websocket.headers.get("host")
            if origin is not None and host is not None and origin.split("://", 1)[-1] != host:
                # a cookie sent from another site's page (cross-site WebSocket)
                return "a sign-in from another site's page is not accepted here"
            verify_credential(websocket, db, cookie, "session")
            return None
        except TremorLabError as err:
            return str(err)
