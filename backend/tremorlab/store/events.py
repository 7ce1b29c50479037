"""Stimulation events of a session and TMD recommendations of a report.

The live FES loop and the TMD optimiser fill these; the store keeps them with their session or
report and lists them.
"""

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from tremorlab.store import audit
from tremorlab.store.errors import InvalidInputError
from tremorlab.store.models import (
    ClinicalSession,
    Report,
    StimulationEvent,
    TmdRecommendation,
    User,
)
from tremorlab.store.pagination import Page, paginate
from tremorlab.store.records import fetch

__all__ = [
    "StimulationSample",
    "add_stimulation_events",
    "add_tmd_recommendation",
    "fit_text",
    "list_stimulation_events",
    "list_tmd_recommendations",
    "pulse_charge_uc",
]


def pulse_charge_uc(current_ma: float, pulse_width_us: float) -> float:
    """Charge of one rectangular pulse, µC: ``Q = I · PW`` (mA · µs = 1e-3 µC)."""
    return current_ma * pulse_width_us * 1e-3


@dataclass(frozen=True, slots=True)
class StimulationSample:
    """One output change of a stimulator channel.

    ``time_s`` from the start of the session; ``kind`` says what happened (``train``, ``ramp``,
    ``stop``, ``estop``...) and ``reason`` why (the safety layer's sentence for a stop).
    """

    time_s: float
    channel: str
    current_ma: float
    pulse_width_us: float
    frequency_hz: float
    kind: str
    reason: str | None = None
    at: datetime | None = None
    charge_uc: float | None = None


REASON_MAX = 300
"""Characters of a stored event's reason (the column's length: PostgreSQL refuses more)."""


def fit_text(text: str | None, limit: int) -> str | None:
    """``text`` cut to ``limit`` characters, an ellipsis marking the cut."""
    if text is None or len(text) <= limit:
        return text
    return text[: limit - 1] + "…"


def add_stimulation_events(
    db: Session, *, session_id: int, events: Iterable[StimulationSample]
) -> int:
    """Store stimulation events of a session (a batch from the live loop); returns how many."""
    fetch(db, ClinicalSession, session_id, "session")
    rows = []
    for e in events:
        if e.current_ma < 0 or e.pulse_width_us < 0 or e.frequency_hz < 0 or e.time_s < 0:
            raise InvalidInputError(
                "stimulation events need time_s, current_ma, pulse_width_us and frequency_hz "
                f">= 0 (found {e})"
            )
        charge = (
            e.charge_uc
            if e.charge_uc is not None
            else pulse_charge_uc(e.current_ma, e.pulse_width_us)
        )
        rows.append(
            StimulationEvent(
                session_id=session_id,
                time_s=e.time_s,
                at=e.at,
                channel=e.channel,
                current_ma=e.current_ma,
                pulse_width_us=e.pulse_width_us,
                frequency_hz=e.frequency_hz,
                charge_uc=charge,
                kind=e.kind,
                reason=fit_text(e.reason, REASON_MAX),
            )
        )
    db.add_all(rows)
    db.commit()
    return len(rows)


def count_stimulation_events(db: Session, session_id: int) -> int:
    """How many stimulation events of the session are stored."""
    query = select(func.count()).where(StimulationEvent.session_id == session_id)
    return int(db.scalar(query) or 0)


def list_stimulation_events(
    db: Session, *, session_id: int, limit: int, offset: int
) -> Page[StimulationEvent]:
    fetch(db, ClinicalSession, session_id, "session")
    query = (
        select(StimulationEvent)
        .where(StimulationEvent.session_id == session_id)
        .order_by(StimulationEvent.time_s, StimulationEvent.id)
    )
    return paginate(db, query, limit=limit, offset=offset)


def add_tmd_recommendation(
    db: Session,
    *,
    actor: User | None,
    report_id: int,
    parameters: Mapping[str, Any],
    result: Mapping[str, Any],
) -> TmdRecommendation:
    """Store a TMD recommendation computed from a report (audited)."""
    fetch(db, Report, report_id, "report")
    rec = TmdRecommendation(
        report_id=report_id,
        parameters=dict(parameters),
        result=dict(result),
        created_by_id=actor.id if actor is not None else None,
    )
    db.add(rec)
    db.flush()
    audit.record(
        db,
        actor=actor,
        action="create",
        entity="tmd_recommendation",
        entity_id=rec.id,
        detail={"report_id": report_id},
    )
    db.commit()
    return rec


def list_tmd_recommendations(
    db: Session, *, report_id: int, limit: int, offset: int
) -> Page[TmdRecommendation]:
    fetch(db, Report, report_id, "report")
    query = (
        select(TmdRecommendation)
        .where(TmdRecommendation.report_id == report_id)
        .order_by(TmdRecommendation.id)
    )
    return paginate(db, query, limit=limit, offset=offset)
