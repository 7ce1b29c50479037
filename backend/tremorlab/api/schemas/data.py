"""Recordings, reports, the longitudinal view, stimulation events, TMD recommendations, audit."""

from datetime import datetime
from typing import Annotated, Any, Self

from pydantic import Field, computed_field, model_validator

from tremorlab.analysis import ANALYSIS_VERSION
from tremorlab.api.schemas.common import MAX_ID, MAX_SPAN_S, InputModel, PublicModel
from tremorlab.recordings.model import MAX_FS_HZ, MIN_FS_HZ
from tremorlab.store.enums import RecordingSource, Side, Task

__all__ = [
    "UPLOAD_FORM_SCHEMA",
    "AuditEventPublic",
    "ChannelPublic",
    "LongitudinalPointPublic",
    "LongitudinalPublic",
    "RecordingPublic",
    "RecordingUpdate",
    "RecordingUploadFields",
    "ReportCreate",
    "ReportPublic",
    "ReportSummary",
    "StimulationEventPublic",
    "TmdRecommendationPublic",
]

Hz = Annotated[float, Field(ge=0, le=1e5)]
Band = tuple[Hz, Hz]


# --- recordings ---------------------------------------------------------------------------------
class RecordingUploadFields(InputModel):
    """The form fields that travel with an uploaded file."""

    patient_id: int | None = Field(default=None, ge=1, le=MAX_ID)
    session_id: int | None = Field(default=None, ge=1, le=MAX_ID)
    fs_hz: float | None = Field(
        default=None,
        ge=MIN_FS_HZ,
        le=MAX_FS_HZ,
        description="Sampling rate, Hz, for CSV without time_s.",
    )
    notes: str | None = Field(default=None, max_length=5000)


UPLOAD_FORM_SCHEMA: dict[str, Any] = {
    "type": "object",
    "required": ["file"],
    "properties": {
        "file": {
            "type": "string",
            "format": "binary",
            "description": "CSV, EDF+/BDF, or a TSDF recording as a .zip of its files.",
        },
        "patient_id": {"type": "integer", "minimum": 1, "maximum": MAX_ID},
        "session_id": {"type": "integer", "minimum": 1, "maximum": MAX_ID},
        "fs_hz": {"type": "number", "minimum": MIN_FS_HZ, "maximum": MAX_FS_HZ},
        "notes": {"type": "string", "maxLength": 5000},
    },
}
"""The multipart body of ``POST /recordings`` (parsed by hand, streamed to disk)."""


class ChannelPublic(PublicModel):
    name: str
    unit: str
    si_unit: str
    kind: str


class RecordingUpdate(InputModel):
    patient_id: int | None = Field(default=None, ge=1, le=MAX_ID)
    session_id: int | None = Field(default=None, ge=1, le=MAX_ID)
    notes: str | None = Field(default=None, max_length=5000)


class RecordingPublic(PublicModel):
    id: int
    patient_id: int | None
    session_id: int | None
    source: RecordingSource
    format: str
    original_name: str
    size_bytes: int
    sha256: str
    fs_hz: float
    n_samples: int
    duration_s: float
    channels: list[ChannelPublic]
    start_time: datetime | None
    read_options: dict[str, Any]
    file_metadata: dict[str, Any]
    notes: str | None
    created_at: datetime
    created_by_id: int | None


# --- reports ------------------------------------------------------------------------------------
class ReportCreate(InputModel):
    """Report parameters (all optional; defaults: Gebai et al.'s processing) and a trial.

    The names and meanings are those of :class:`tremorlab.reports.ReportParams`.
    """

    trial_id: int | None = Field(
        default=None,
        ge=1,
        le=MAX_ID,
        description="Analyse this trial's time span (not with start_s/end_s).",
    )
    target_fs_hz: float | None = Field(default=None, gt=0, le=1e5)
    highpass_hz: float | None = Field(default=None, ge=0, le=1e3)
    highpass_order: int | None = Field(default=None, ge=1, le=10)
    window: str | None = Field(default=None, max_length=32, examples=["hamming"])
    nperseg: int | None = Field(default=None, ge=16, le=1 << 20)
    overlap: float | None = Field(default=None, ge=0, lt=1)
    analysis_band_hz: Band | None = None
    tremor_band_hz: Band | None = None
    n_harmonics: int | None = Field(default=None, ge=0, le=20)
    harmonic_snr_db: float | None = Field(default=None, ge=0, le=100)
    emg_envelope: bool | None = None
    emg_band_hz: Band | None = None
    tf_overlap: float | None = Field(default=None, ge=0, lt=1)
    tremor_snr_db: float | None = Field(default=None, ge=-100, le=100)
    tremor_prominence_db: float | None = Field(default=None, ge=-100, le=100)
    start_s: float | None = Field(
        default=None, ge=0, le=MAX_SPAN_S, description="Analyse from this time, s."
    )
    end_s: float | None = Field(
        default=None, gt=0, le=MAX_SPAN_S, description="Analyse up to this time, s."
    )
    channels: list[str] | None = Field(default=None, max_length=64)

    @model_validator(mode="after")
    def _bands_low_below_high(self) -> Self:
        for name in ("analysis_band_hz", "tremor_band_hz", "emg_band_hz"):
            band = getattr(self, name)
            if band is not None and not band[0] < band[1]:
                raise ValueError(f"{name} must be [low, high] with low < high, not {list(band)}")
        return self


class ReportSummary(PublicModel):
    """A report without its result (for lists)."""

    id: int
    recording_id: int
    trial_id: int | None
    params: dict[str, Any] = Field(description="Every parameter used, defaults filled in.")
    params_hash: str = Field(description="SHA-256 of the parameters' sorted JSON.")
    recording_sha256: str
    schema_version: int
    dominant_channel: str | None
    peak_frequency_hz: float | None
    band_power: float | None
    band_power_unit: str | None
    amplitude: float | None
    amplitude_unit: str | None
    tremor_detected: bool | None
    created_at: datetime
    created_by_id: int | None
    superseded: bool = Field(
        default=False,
        description="Made for its trial before the trial's span or recording was changed: it "
        "describes the span in its parameters, no longer the trial (make the trial's report "
        "again).",
    )
    analysis_version: int = Field(
        default=1, description="The version of the analysis that made it (tremorlab.analysis)."
    )

    @computed_field(  # type: ignore[prop-decorator]
        description="Made by an older version of the analysis than this server's: its figures "
        "may differ from the same report made now (make it again: POST the same parameters)."
    )
    @property
    def outdated(self) -> bool:
        return self.analysis_version < ANALYSIS_VERSION


class ReportPublic(ReportSummary):
    result: dict[str, Any] = Field(description="The report JSON (docs/api.md, schema_version 1).")
    cached: bool = Field(default=False, description="True when this report was already stored.")


class LongitudinalPointPublic(PublicModel):
    at: datetime
    report_id: int
    recording_id: int
    session_id: int | None
    trial_id: int | None
    task: Task | None
    side: Side | None
    condition: str | None
    params_hash: str
    channel: str | None
    peak_frequency_hz: float | None
    band_power: float | None
    band_power_unit: str | None
    amplitude: float | None
    amplitude_unit: str | None
    tremor_detected: bool | None


class LongitudinalPublic(PublicModel):
    patient_id: int
    points: list[LongitudinalPointPublic]
    superseded_reports: int = Field(
        description="Reports left out: made for a trial before its span or recording changed, "
        "or by an older analysis where a newer one describes the same recording, trial and "
        "parameters."
    )


# --- live and therapy records -------------------------------------------------------------------
class StimulationEventPublic(PublicModel):
    id: int
    session_id: int
    time_s: float
    at: datetime | None
    channel: str
    current_ma: float
    pulse_width_us: float
    frequency_hz: float
    charge_uc: float | None
    kind: str
    reason: str | None


class TmdRecommendationPublic(PublicModel):
    id: int
    report_id: int
    parameters: dict[str, Any]
    result: dict[str, Any]
    created_at: datetime
    created_by_id: int | None


class AuditEventPublic(PublicModel):
    id: int
    at: datetime
    user_id: int | None
    username: str
    action: str
    entity: str
    entity_id: int | None
    detail: dict[str, Any]
