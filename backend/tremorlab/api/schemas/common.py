"""Base classes of the request and response bodies."""

from datetime import UTC, datetime
from typing import Annotated, Any, Generic, Self, TypeVar

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

__all__ = [
    "MAX_ID",
    "MAX_SPAN_S",
    "DeletionPublic",
    "ErrorBody",
    "Id",
    "InputModel",
    "Instant",
    "Page",
    "PublicModel",
    "SearchText",
    "check_instant",
    "check_text",
]

T = TypeVar("T")
MAX_ID = 2**31 - 1
"""Largest record id (a 32-bit INTEGER on PostgreSQL)."""
MAX_SPAN_S = 1e7
"""Largest time offset into a recording, s (about 116 days)."""
_YEARS = (1900, 2200)


def check_instant(value: datetime) -> datetime:
    """An instant as aware UTC (naive means UTC), refused outside the years 1900-2200."""
    if not _YEARS[0] <= value.year <= _YEARS[1]:
        raise ValueError(f"expected a date in the years {_YEARS[0]}-{_YEARS[1]}")
    if value.tzinfo is None:
        return value.replace(tzinfo=UTC)
    return value.astimezone(UTC)


def check_text(value: str) -> str:
    """Text without NUL characters (PostgreSQL cannot store them)."""
    if "\x00" in value:
        raise ValueError("text may not contain NUL characters")
    return value


Id = Annotated[int, Field(ge=1, le=MAX_ID)]
Instant = Annotated[datetime, AfterValidator(check_instant)]
SearchText = Annotated[str, AfterValidator(check_text)]


class InputModel(BaseModel):
    """A request body: unknown keys, NaN and infinity are refused; strings are stripped."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, str_strip_whitespace=True)

    @model_validator(mode="after")
    def _no_nul_characters(self) -> Self:
        for name, value in self:
            values = value if isinstance(value, list | tuple) else [value]
            if any(isinstance(v, str) and "\x00" in v for v in values):
                raise ValueError(f"{name} may not contain NUL characters")
        return self


class PublicModel(BaseModel):
    """A response body, read from ORM objects."""

    model_config = ConfigDict(from_attributes=True)


class Page(PublicModel, Generic[T]):
    """One page of a list: ``items[0]`` is match number ``offset`` of ``total``."""

    items: list[T]
    total: int = Field(description="Matches in all pages.")
    limit: int
    offset: int


class ErrorBody(BaseModel):
    """Every error: one sentence in ``detail``; request validation adds the field ``errors``."""

    detail: str = Field(description="One clear sentence saying what was expected and found.")
    errors: list[dict[str, Any]] | None = Field(
        default=None, description="For 422 validation errors: pydantic's error list."
    )


class DeletionPublic(PublicModel):
    """What a delete removed (ids per entity, the record itself included)."""

    entity: str
    id: int
    deleted: dict[str, list[int]]
    counted: dict[str, int] = Field(
        default_factory=dict,
        description="Log rows deleted with them, counted rather than listed: "
        "stimulation_events (one per FES output change).",
    )
