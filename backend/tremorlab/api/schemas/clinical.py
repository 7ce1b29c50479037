"""Patients, sessions and trials: Base -> Create / Update -> Public."""

from datetime import datetime
from typing import Any

from pydantic import Field, field_validator

from tremorlab.api.schemas.common import MAX_ID, MAX_SPAN_S, InputModel, Instant, PublicModel
from tremorlab.store.enums import Hand, SessionStatus, Sex, Side, Task
from tremorlab.store.patients import PATIENT_CODE_PATTERN

__all__ = [
    "PatientBase",
    "PatientCreate",
    "PatientPublic",
    "PatientUpdate",
    "SessionBase",
    "SessionCreate",
    "SessionPublic",
    "SessionUpdate",
    "TrialBase",
    "TrialCreate",
    "TrialPublic",
    "TrialUpdate",
]

Notes = Field(default=None, max_length=5000)


# --- patients -----------------------------------------------------------------------------------
class PatientBase(InputModel):
    year_of_birth: int | None = Field(default=None, ge=1900, le=2100)
    sex: Sex | None = None
    body_mass_kg: float | None = Field(default=None, ge=1.0, le=500.0)
    height_m: float | None = Field(default=None, ge=0.3, le=2.8)
    dominant_hand: Hand | None = None
    diagnosis: str | None = Field(default=None, max_length=200)
    notes: str | None = Notes


class PatientCreate(PatientBase):
    code: str = Field(
        pattern=PATIENT_CODE_PATTERN,
        description="A pseudonymous code (never a name).",
        examples=["PD-0042"],
    )


class PatientUpdate(PatientBase):
    code: str | None = Field(default=None, pattern=PATIENT_CODE_PATTERN)


class PatientPublic(PublicModel):
    id: int
    code: str
    year_of_birth: int | None
    sex: Sex
    body_mass_kg: float | None
    height_m: float | None
    dominant_hand: Hand
    diagnosis: str | None
    notes: str | None
    created_at: datetime
    updated_at: datetime


# --- sessions -----------------------------------------------------------------------------------
class SessionBase(InputModel):
    clinician_id: int | None = Field(default=None, ge=1, le=MAX_ID)
    started_at: Instant | None = None
    ended_at: Instant | None = None
    device: str | None = Field(default=None, max_length=200)
    notes: str | None = Notes


class _NotLive(InputModel):
    @field_validator("status", mode="after", check_fields=False)
    @classmethod
    def _not_live(cls, value: SessionStatus | None) -> SessionStatus | None:
        # "live" is the server's word for a session it runs; set by hand, the next start of the
        # server took it for one a crash left behind and marked it interrupted
        if value == SessionStatus.live:
            raise ValueError(
                "a session is live only while the server runs it: start one with "
                "POST /api/v1/live/sessions"
            )
        return value


class SessionCreate(SessionBase, _NotLive):
    patient_id: int = Field(ge=1, le=MAX_ID)
    status: SessionStatus = SessionStatus.completed


class SessionUpdate(SessionBase, _NotLive):
    status: SessionStatus | None = None


class SessionPublic(PublicModel):
    id: int
    patient_id: int
    clinician_id: int | None
    started_at: datetime
    ended_at: datetime | None
    status: SessionStatus
    device: str | None
    notes: str | None
    summary: dict[str, Any] | None = None
    created_at: datetime
    updated_at: datetime


# --- trials -------------------------------------------------------------------------------------
class TrialBase(InputModel):
    recording_id: int | None = Field(default=None, ge=1, le=MAX_ID)
    task_label: str | None = Field(default=None, max_length=200)
    side: Side | None = None
    start_s: float | None = Field(default=None, ge=0, le=MAX_SPAN_S, description="Span start, s.")
    end_s: float | None = Field(default=None, gt=0, le=MAX_SPAN_S, description="Span end, s.")
    notes: str | None = Notes


class _Condition(InputModel):
    @field_validator("condition", mode="after", check_fields=False)
    @classmethod
    def _lower(cls, value: str | None) -> str | None:
        return value.lower() if value is not None else None


class TrialCreate(TrialBase, _Condition):
    session_id: int = Field(ge=1, le=MAX_ID)
    task: Task
    condition: str = Field(
        default="baseline",
        min_length=1,
        max_length=64,
        description="baseline, fes, tmd, medication, ... (stored lower-case).",
    )


class TrialUpdate(TrialBase, _Condition):
    task: Task | None = None
    condition: str | None = Field(default=None, min_length=1, max_length=64)


class TrialPublic(PublicModel):
    id: int
    session_id: int
    recording_id: int | None
    task: Task
    task_label: str | None
    side: Side | None
    condition: str
    start_s: float | None
    end_s: float | None
    notes: str | None
    created_at: datetime
    updated_at: datetime
