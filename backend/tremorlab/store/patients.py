"""Patients: pseudonymous codes with the anthropometry and history a report or a TMD needs."""

import re
from collections.abc import Mapping
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from tremorlab.store import audit
from tremorlab.store.enums import Hand, Sex
from tremorlab.store.errors import ConflictError, InvalidInputError
from tremorlab.store.models import Patient, User
from tremorlab.store.pagination import Page, paginate
from tremorlab.store.records import apply_changes, fetch
from tremorlab.store.types import utcnow

__all__ = [
    "PATIENT_CODE_PATTERN",
    "PATIENT_FIELDS",
    "create_patient",
    "get_patient",
    "list_patients",
    "update_patient",
]

PATIENT_CODE_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"
_CODE = re.compile(PATIENT_CODE_PATTERN)
PATIENT_FIELDS = (
    "code",
    "year_of_birth",
    "sex",
    "body_mass_kg",
    "height_m",
    "dominant_hand",
    "diagnosis",
    "notes",
)


def _check(values: Mapping[str, Any]) -> None:
    code = values.get("code")
    if code is not None and not _CODE.match(str(code)):
        raise InvalidInputError(
            f"'{str(code)[:80]}' is not a valid patient code: use 1-64 letters, digits, '_', '.' "
            "or '-' (a pseudonym, never a name)"
        )
    year = values.get("year_of_birth")
    if year is not None and not 1900 <= int(year) <= utcnow().year:
        raise InvalidInputError(
            f"the year of birth must be between 1900 and {utcnow().year}, not {year}"
        )
    mass = values.get("body_mass_kg")
    if mass is not None and not 1.0 <= float(mass) <= 500.0:
        raise InvalidInputError(f"the body mass must be 1-500 kg, not {mass} kg")
    height = values.get("height_m")
    if height is not None and not 0.3 <= float(height) <= 2.8:
        raise InvalidInputError(f"the height must be 0.3-2.8 m, not {height} m")


def _code_taken(db: Session, code: str, *, other_than: int | None = None) -> bool:
    """Whether another patient has ``code``, in any case: two pseudonyms that differ only in
    case (PD-a, pd-A) would be told apart by nobody reading them."""
    query = select(Patient.id).where(func.lower(Patient.code) == code.lower())
    if other_than is not None:
        query = query.where(Patient.id != other_than)
    return db.scalar(query) is not None


def create_patient(
    db: Session,
    *,
    actor: User | None,
    code: str,
    year_of_birth: int | None = None,
    sex: Sex = Sex.unknown,
    body_mass_kg: float | None = None,
    height_m: float | None = None,
    dominant_hand: Hand = Hand.unknown,
    diagnosis: str | None = None,
    notes: str | None = None,
) -> Patient:
    """Create a patient.

    Raises
    ------
    InvalidInputError
        A malformed code or an implausible year, mass or height.
    ConflictError
        The code is taken.
    """
    values: dict[str, Any] = {
        "code": code,
        "year_of_birth": year_of_birth,
        "sex": Sex(sex),
        "body_mass_kg": body_mass_kg,
        "height_m": height_m,
        "dominant_hand": Hand(dominant_hand),
        "diagnosis": diagnosis,
        "notes": notes,
    }
    _check(values)
    if _code_taken(db, code):
        raise ConflictError(f"the patient code '{code}' is taken")
    patient = Patient(**values)
    db.add(patient)
    try:
        db.flush()
    except IntegrityError:  # the same code, created by another request since the check above
        db.rollback()
        raise ConflictError(f"the patient code '{code}' is taken") from None
    audit.record(
        db,
        actor=actor,
        action="create",
        entity="patient",
        entity_id=patient.id,
        detail={"code": code},
    )
    db.commit()
    return patient


def get_patient(db: Session, patient_id: int) -> Patient:
    return fetch(db, Patient, patient_id, "patient")


def list_patients(
    db: Session,
    *,
    limit: int,
    offset: int,
    q: str | None = None,
    diagnosis: str | None = None,
) -> Page[Patient]:
    """Patients by code; ``q`` matches the start of the code, ``diagnosis`` a part of it (both
    ignoring case, on every backend)."""
    query = select(Patient).order_by(Patient.code)
    if q:
        query = query.where(Patient.code.istartswith(q, autoescape=True))
    if diagnosis:
        query = query.where(Patient.diagnosis.icontains(diagnosis, autoescape=True))
    return paginate(db, query, limit=limit, offset=offset)


def update_patient(
    db: Session, *, actor: User | None, patient: Patient, changes: Mapping[str, Any]
) -> Patient:
    """Change some fields of a patient (audited field by field)."""
    if "code" in changes and changes["code"] is None:
        raise InvalidInputError("a patient's code cannot be removed")
    if "sex" in changes and changes["sex"] is None:
        changes = {**changes, "sex": Sex.unknown}
    if "dominant_hand" in changes and changes["dominant_hand"] is None:
        changes = {**changes, "dominant_hand": Hand.unknown}
    _check(changes)
    if "code" in changes and _code_taken(db, changes["code"], other_than=patient.id):
        raise ConflictError(f"the patient code '{changes['code']}' is taken")
    try:
        apply_changes(db, patient, changes, allowed=PATIENT_FIELDS, actor=actor, entity="patient")
        db.commit()
    except IntegrityError:  # the code, given to another patient by another request meanwhile
        db.rollback()
        raise ConflictError(f"the patient code '{changes['code']}' is taken") from None
    return patient
