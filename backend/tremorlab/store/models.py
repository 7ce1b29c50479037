"""The ORM models (SQLAlchemy 2, typed): one class per table.

Times are aware UTC (:class:`~tremorlab.store.types.UTCDateTime`); physical quantities carry
their SI unit in the column name (``body_mass_kg``, ``height_m``, ``fs_hz``, ``current_ma``).
Foreign keys of clinical data do not cascade: deleting is explicit and done by the services,
which count and audit what goes. The schema itself is created by the Alembic migrations in
``tremorlab/store/migrations`` (a test checks that they match these classes).
"""

from datetime import datetime
from enum import StrEnum
from typing import Any, ClassVar

from sqlalchemy import (
    BigInteger,
    Boolean,
    Enum,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Text,
    func,
    text,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

from tremorlab.store.enums import Hand, RecordingSource, Role, SessionStatus, Sex, Side, Task
from tremorlab.store.types import JSONType, UTCDateTime, utcnow

__all__ = [
    "ApiToken",
    "AuditEvent",
    "Base",
    "ClinicalSession",
    "LoginSession",
    "Patient",
    "Recording",
    "Report",
    "StimulationEvent",
    "TmdRecommendation",
    "Trial",
    "User",
]

NAMING = {
    "ix": "ix_%(table_name)s_%(column_0_N_name)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


def _enum(cls: type[StrEnum]) -> Enum:
    """A string column limited to the values of ``cls`` by a CHECK constraint."""
    return Enum(
        cls,
        name=cls.__name__.lower(),
        native_enum=False,
        create_constraint=True,
        length=16,
        values_callable=lambda members: [m.value for m in members],
        validate_strings=True,
    )


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)
    type_annotation_map: ClassVar[dict[Any, Any]] = {
        datetime: UTCDateTime(),
        dict[str, Any]: JSONType,
    }


class _Timestamps:
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)


# --- people and credentials ---------------------------------------------------------------------
class User(Base):
    __tablename__ = "users"
    # one name in any case (admin, Admin): the check before an insert could not stop two
    # requests at once (migration 0004)
    __table_args__ = (Index("uq_users_lower_username", func.lower(text("username")), unique=True),)

    id: Mapped[int] = mapped_column(primary_key=True)
    username: Mapped[str] = mapped_column(String(64), unique=True)
    full_name: Mapped[str | None] = mapped_column(String(200))
    role: Mapped[Role] = mapped_column(_enum(Role))
    password_hash: Mapped[str] = mapped_column(String(255))
    is_active: Mapped[bool] = mapped_column(Boolean, default=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    last_login_at: Mapped[datetime | None]


class ApiToken(Base):
    """A bearer token for other tools: only the SHA-256 of its secret is stored."""

    __tablename__ = "api_tokens"

    id: Mapped[int] = mapped_column(primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), index=True)
    label: Mapped[str | None] = mapped_column(String(200))
    prefix: Mapped[str] = mapped_column(String(16))
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    last_used_at: Mapped[datetime | None]
    expires_at: Mapped[datetime | None]
    revoked_at: Mapped[datetime | None]

    user: Mapped[User] = relationship(lazy="joined")


class LoginSession(Base):
    """A browser session (the HttpOnly cookie holds its secret; the SHA-256 is stored)."""

    __tablename__ = "login_sessions"

    id: Mapped[int] = mapped_column(primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), index=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    expires_at: Mapped[datetime]
    last_seen_at: Mapped[datetime | None]
    revoked_at: Mapped[datetime | None]
    user_agent: Mapped[str | None] = mapped_column(String(300))

    user: Mapped[User] = relationship(lazy="joined")


# --- clinical records ---------------------------------------------------------------------------
class Patient(_Timestamps, Base):
    """A patient under a pseudonymous code (no names are stored)."""

    __tablename__ = "patients"
    # one code in any case (PD-a, pd-A), as users' names (migration 0004)
    __table_args__ = (Index("uq_patients_lower_code", func.lower(text("code")), unique=True),)

    id: Mapped[int] = mapped_column(primary_key=True)
    code: Mapped[str] = mapped_column(String(64), unique=True)
    year_of_birth: Mapped[int | None] = mapped_column(Integer)
    sex: Mapped[Sex] = mapped_column(_enum(Sex), default=Sex.unknown)
    body_mass_kg: Mapped[float | None] = mapped_column(Float)
    height_m: Mapped[float | None] = mapped_column(Float)
    dominant_hand: Mapped[Hand] = mapped_column(_enum(Hand), default=Hand.unknown)
    diagnosis: Mapped[str | None] = mapped_column(String(200))
    notes: Mapped[str | None] = mapped_column(Text)


class ClinicalSession(_Timestamps, Base):
    """One visit: a patient, a clinician, a device, from start to end."""

    __tablename__ = "sessions"
    __table_args__ = (
        Index("ix_sessions_patient_id_started_at", "patient_id", "started_at"),
        Index("ix_sessions_started_at_id", "started_at", "id"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id"))
    clinician_id: Mapped[int | None] = mapped_column(ForeignKey("users.id"), index=True)
    started_at: Mapped[datetime] = mapped_column(default=utcnow)
    ended_at: Mapped[datetime | None]
    status: Mapped[SessionStatus] = mapped_column(_enum(SessionStatus), index=True)
    device: Mapped[str | None] = mapped_column(String(200))
    notes: Mapped[str | None] = mapped_column(Text)
    summary: Mapped[dict[str, Any] | None] = mapped_column(JSONType)
    """What a live session left: counters, trials' mean tremor power, FES attenuation."""


class Trial(_Timestamps, Base):
    """A task inside a session, optionally a time span of one of its recordings."""

    __tablename__ = "trials"

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("sessions.id"), index=True)
    recording_id: Mapped[int | None] = mapped_column(ForeignKey("recordings.id"), index=True)
    task: Mapped[Task] = mapped_column(_enum(Task), index=True)
    task_label: Mapped[str | None] = mapped_column(String(200))
    side: Mapped[Side | None] = mapped_column(_enum(Side))
    condition: Mapped[str] = mapped_column(String(64), default="baseline")
    start_s: Mapped[float | None] = mapped_column(Float)
    end_s: Mapped[float | None] = mapped_column(Float)
    notes: Mapped[str | None] = mapped_column(Text)


class Recording(Base):
    """A recording file under ``<data_dir>/recordings`` and what its reader found in it."""

    __tablename__ = "recordings"

    id: Mapped[int] = mapped_column(primary_key=True)
    patient_id: Mapped[int | None] = mapped_column(ForeignKey("patients.id"), index=True)
    session_id: Mapped[int | None] = mapped_column(ForeignKey("sessions.id"), index=True)
    source: Mapped[RecordingSource] = mapped_column(_enum(RecordingSource))
    format: Mapped[str] = mapped_column(String(16))
    original_name: Mapped[str] = mapped_column(String(255))
    path: Mapped[str] = mapped_column(String(255), unique=True)
    size_bytes: Mapped[int] = mapped_column(BigInteger)
    sha256: Mapped[str] = mapped_column(String(64), index=True)
    fs_hz: Mapped[float] = mapped_column(Float)
    n_samples: Mapped[int] = mapped_column(BigInteger)
    duration_s: Mapped[float] = mapped_column(Float)
    channels: Mapped[list[dict[str, str]]] = mapped_column(JSONType)
    start_time: Mapped[datetime | None]
    read_options: Mapped[dict[str, Any]] = mapped_column(default=dict)
    file_metadata: Mapped[dict[str, Any]] = mapped_column(default=dict)
    notes: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(default=utcnow, index=True)
    created_by_id: Mapped[int | None] = mapped_column(ForeignKey("users.id"))


class Report(Base):
    """A spectral report of a recording: its parameters, its JSON and its rendered files."""

    __tablename__ = "reports"
    __table_args__ = (
        Index("ix_reports_recording_sha256_params_hash", "recording_sha256", "params_hash"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    recording_id: Mapped[int] = mapped_column(ForeignKey("recordings.id"), index=True)
    trial_id: Mapped[int | None] = mapped_column(ForeignKey("trials.id"), index=True)
    cache_key: Mapped[str] = mapped_column(String(160), unique=True)
    recording_sha256: Mapped[str] = mapped_column(String(64))
    params_hash: Mapped[str] = mapped_column(String(64))
    params: Mapped[dict[str, Any]]
    schema_version: Mapped[int] = mapped_column(Integer)
    result: Mapped[dict[str, Any]]
    dominant_channel: Mapped[str | None] = mapped_column(String(64))
    peak_frequency_hz: Mapped[float | None] = mapped_column(Float)
    band_power: Mapped[float | None] = mapped_column(Float)
    band_power_unit: Mapped[str | None] = mapped_column(String(32))
    amplitude: Mapped[float | None] = mapped_column(Float)
    amplitude_unit: Mapped[str | None] = mapped_column(String(32))
    tremor_detected: Mapped[bool | None] = mapped_column(Boolean)
    html_path: Mapped[str | None] = mapped_column(String(255))
    pdf_path: Mapped[str | None] = mapped_column(String(255))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    created_by_id: Mapped[int | None] = mapped_column(ForeignKey("users.id"))
    trial: Mapped[Trial | None] = relationship(lazy="select")

    @property
    def analysis_version(self) -> int:
        """The version of the analysis that made it (``tremorlab.analysis``; 1 before it was
        kept)."""
        value = self.result.get("analysis_version", 1) if isinstance(self.result, dict) else 1
        return value if isinstance(value, int) else 1

    @property
    def superseded(self) -> bool:
        """Made for its trial as the trial was then: the trial's span or recording has changed
        since, so this report no longer describes it (it still describes the span it names in
        its parameters). False for a report without a trial."""
        trial = self.trial
        if trial is None:
            return False
        if trial.recording_id is not None and trial.recording_id != self.recording_id:
            return True
        return (self.params.get("start_s"), self.params.get("end_s")) != (
            trial.start_s,
            trial.end_s,
        )


class TmdRecommendation(Base):
    """A passive tuned-mass-damper recommendation computed from a report."""

    __tablename__ = "tmd_recommendations"

    id: Mapped[int] = mapped_column(primary_key=True)
    report_id: Mapped[int] = mapped_column(ForeignKey("reports.id"), index=True)
    parameters: Mapped[dict[str, Any]]
    result: Mapped[dict[str, Any]]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    created_by_id: Mapped[int | None] = mapped_column(ForeignKey("users.id"))


class StimulationEvent(Base):
    """One FES output change in a session (a train, a ramp, a stop), as the safety layer saw it."""

    __tablename__ = "stimulation_events"
    __table_args__ = (Index("ix_stimulation_events_session_id_time_s", "session_id", "time_s"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("sessions.id"))
    time_s: Mapped[float] = mapped_column(Float)
    at: Mapped[datetime | None]
    channel: Mapped[str] = mapped_column(String(32))
    current_ma: Mapped[float] = mapped_column(Float)
    pulse_width_us: Mapped[float] = mapped_column(Float)
    frequency_hz: Mapped[float] = mapped_column(Float)
    charge_uc: Mapped[float | None] = mapped_column(Float)
    kind: Mapped[str] = mapped_column(String(32))
    reason: Mapped[str | None] = mapped_column(String(300))


# --- the audit trail ----------------------------------------------------------------------------
class AuditEvent(Base):
    """Who did what to which record, when (kept when the record itself is deleted)."""

    __tablename__ = "audit_events"
    __table_args__ = (Index("ix_audit_events_entity_entity_id", "entity", "entity_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    at: Mapped[datetime] = mapped_column(default=utcnow, index=True)
    user_id: Mapped[int | None] = mapped_column(
        ForeignKey("users.id", ondelete="SET NULL"), index=True
    )
    username: Mapped[str] = mapped_column(String(64))
    action: Mapped[str] = mapped_column(String(32))
    entity: Mapped[str] = mapped_column(String(32))
    entity_id: Mapped[int | None] = mapped_column(BigInteger)
    detail: Mapped[dict[str, Any]] = mapped_column(default=dict)


# SQLite gives every table's id AUTOINCREMENT (migration 0003): an id, once deleted, never comes
# round again, as with PostgreSQL's sequences (the audit trail names records by id)
for _table in Base.metadata.tables.values():
    _table.dialect_options["sqlite"]["autoincrement"] = True
