"""Errors to HTTP, in one place.

Every :class:`~tremorlab.errors.TremorLabError` becomes a 4xx JSON body ``{"detail": sentence}``
with the status of its class in :data:`ERROR_STATUS` (the first match in order; 400 otherwise).
Request validation errors become 422 with one sentence for the first problem plus pydantic's
list in ``errors`` (without the input values, which may be passwords). Other HTTP errors keep
their status with the same body shape. A database that cannot be reached (stopped, restarting,
locked) is 503 with a ``Retry-After``: the request is refused, nothing is changed, and the next
request reconnects by itself (the pool checks its connections before use). A foreign key or
unique constraint the database refuses is 409: a change made by another request at the same
time (the session a recording is uploaded into, or the report a TMD is recommended from,
deleted meanwhile), found by the database after the service's own checks. A piece that adds an
error class adds one line here.
"""

import errno
import logging
from typing import Any, cast

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy import exc as sa_exc
from starlette.exceptions import HTTPException as StarletteHTTPException

from tremorlab.api.schemas.common import ErrorBody
from tremorlab.errors import AnalysisError, ConfigError, RecordingError, TremorLabError
from tremorlab.fes.safety import InterlockError
from tremorlab.store.db import DATABASE_ERRORS
from tremorlab.store.errors import (
    AuthenticationError,
    ConflictError,
    InvalidInputError,
    NotFoundError,
    NotStoredError,
    PayloadTooLargeError,
    PermissionDeniedError,
    TooManyAttemptsError,
)

__all__ = [
    "AUTH_ERRORS",
    "DATABASE_ERRORS",
    "DATABASE_RETRY_AFTER_S",
    "DATABASE_UNAVAILABLE",
    "ERROR_STATUS",
    "error_responses",
    "install_error_handlers",
    "status_for",
]

log = logging.getLogger(__name__)

DATABASE_RETRY_AFTER_S = 5
DATABASE_UNAVAILABLE = (
    "the database is unavailable at the moment: nothing was changed, try again in a few seconds"
)

ERROR_STATUS: tuple[tuple[type[TremorLabError], int], ...] = (
    (TooManyAttemptsError, 429),
    (AuthenticationError, 401),
    (PermissionDeniedError, 403),
    (NotFoundError, 404),
    (ConflictError, 409),
    # FES enable the safety layer refuses (a latched e-stop, a terminal stop, a reported
    # fault): the session's state refuses it, not a device (before, 400, a port's status)
    (InterlockError, 409),
    (PayloadTooLargeError, 413),
    (InvalidInputError, 422),
    (RecordingError, 422),
    (AnalysisError, 422),
    (ConfigError, 422),
    # a live session stopped whose storing failed: not retried (the stop is done; a second
    # answers 404), so without Retry-After
    (NotStoredError, 503),
)


CONCURRENT_CHANGE = (
    "the change conflicts with another made at the same time (a record it refers to was "
    "deleted, or the same one was made): look again and retry"
)
# the constraints a concurrent change breaks: PostgreSQL's SQLSTATEs, SQLite's extended codes
_CONCURRENT_SQLSTATES = frozenset({"23503", "23505"})  # foreign_key_violation, unique_violation
_CONCURRENT_SQLITE = frozenset(
    {"SQLITE_CONSTRAINT_FOREIGNKEY", "SQLITE_CONSTRAINT_UNIQUE", "SQLITE_CONSTRAINT_PRIMARYKEY"}
)


def status_for(err: TremorLabError) -> int:
    for cls, status in ERROR_STATUS:
        if isinstance(err, cls):
            return status
    return 400


def _error_response(
    status: int,
    detail: str,
    *,
    errors: list[dict[str, Any]] | None = None,
    headers: dict[str, str] | None = None,
) -> JSONResponse:
    body: dict[str, Any] = {"detail": detail}
    if errors is not None:
        body["errors"] = errors
    return JSONResponse(status_code=status, content=body, headers=headers)


async def _tremorlab_error(_request: Request, exc: Exception) -> JSONResponse:
    exc = cast(TremorLabError, exc)
    status = status_for(exc)
    headers = {"WWW-Authenticate": "Bearer"} if status == 401 else None
    if isinstance(exc, TooManyAttemptsError):
        headers = {"Retry-After": str(exc.retry_after_s)}
    return _error_response(status, str(exc), headers=headers)


async def _database_unavailable(request: Request, exc: Exception) -> JSONResponse:
    # the class name and SQLite's error name only (SQLITE_BUSY, SQLITE_READONLY, SQLITE_FULL:
    # what an operator needs to tell a busy database from a broken one): the message of a
    # driver error can quote SQL and connection details
    code = getattr(getattr(exc, "orig", None), "sqlite_errorname", None)
    log.warning(
        "%s %s: database unavailable (%s%s)",
        request.method,
        request.url.path,
        type(exc).__name__,
        f" {code}" if code else "",
    )
    return _error_response(
        503, DATABASE_UNAVAILABLE, headers={"Retry-After": str(DATABASE_RETRY_AFTER_S)}
    )


async def _integrity_error(request: Request, exc: Exception) -> JSONResponse:
    orig = getattr(exc, "orig", None)
    code = getattr(orig, "sqlstate", None) or getattr(orig, "sqlite_errorname", None)
    if code not in _CONCURRENT_SQLSTATES | _CONCURRENT_SQLITE:
        raise exc  # another constraint (NOT NULL, CHECK): a bug, left to be a 500
    # the class and code only: the message of a driver error can quote SQL and key values
    log.warning(
        "%s %s: refused by the database (%s %s): a concurrent change",
        request.method,
        request.url.path,
        type(orig).__name__,
        code,
    )
    return _error_response(409, CONCURRENT_CHANGE)


def _where(loc: tuple[Any, ...]) -> str:
    parts = [str(p) for p in loc]
    if parts and parts[0] in ("body", "query", "path", "header", "cookie"):
        place, rest = parts[0], parts[1:]
        name = ".".join(rest)
        return f"{name} in the {place}" if name else f"the {place}"
    return ".".join(parts) or "the request"


async def _validation_error(_request: Request, exc: Exception) -> JSONResponse:
    exc = cast(RequestValidationError, exc)
    errors = [
        {k: v for k, v in e.items() if k not in ("input", "url", "ctx")} for e in exc.errors()
    ]
    first = errors[0] if errors else {"loc": (), "msg": "invalid request"}
    msg = str(first.get("msg", "")).removeprefix("Value error, ")
    sentence = f"{_where(tuple(first.get('loc', ())))}: {msg[:1].lower()}{msg[1:]}"
    raw = exc.errors()[0] if exc.errors() else {}
    if raw.get("type") == "json_invalid":  # before: "1 in the body: jSON decode error"
        loc = tuple(raw.get("loc", ()))
        at = f" at character {loc[1]}" if len(loc) > 1 else ""
        why = str((raw.get("ctx") or {}).get("error", "")).strip()
        sentence = f"the request body is not valid JSON{at}" + (f" ({why})" if why else "")
    if len(errors) > 1:
        sentence += f" (and {len(errors) - 1} more problem{'s' if len(errors) > 2 else ''})"
    return _error_response(422, sentence, errors=jsonable_encoder(errors))


async def _http_error(request: Request, exc: Exception) -> JSONResponse:
    exc = cast(StarletteHTTPException, exc)
    detail = str(exc.detail)
    if exc.status_code == 404 and detail == "Not Found":
        detail = f"there is no endpoint {request.url.path}"
    elif exc.status_code == 405:
        detail = f"{request.method} is not allowed on {request.url.path}"
    return _error_response(exc.status_code, detail, headers=getattr(exc, "headers", None))


_DISK_FULL = (errno.ENOSPC, errno.EDQUOT)
_NOT_WRITABLE = (errno.EACCES, errno.EPERM, errno.EROFS)


async def _file_system_error(request: Request, exc: Exception) -> JSONResponse:
    """The server's own files could not be written (a full disk, a directory it may not write):
    one sentence for the user, the path in the log only. Before, a plain-text 500 with a
    traceback in the log, and without the security headers (a hospital-IT review)."""
    err = cast(OSError, exc)
    if err.errno not in _DISK_FULL + _NOT_WRITABLE:
        raise exc  # another OSError: a bug, left to be a 500
    log.error("%s %s: %s", request.method, request.url.path, err)
    if err.errno in _DISK_FULL:
        return _error_response(
            507,
            "the server's disk is full: nothing was stored; ask the administrator to free "
            "space, then try again",
        )
    return _error_response(
        503,
        f"the server cannot write its data directory ({err.strerror or 'not allowed'}): ask "
        "the administrator to check its permissions, then try again",
    )


def install_error_handlers(app: FastAPI) -> None:
    """Register the handlers on ``app`` (called once by ``create_app``)."""
    app.add_exception_handler(TremorLabError, _tremorlab_error)
    app.add_exception_handler(OSError, _file_system_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)
    for cls in DATABASE_ERRORS:
        app.add_exception_handler(cls, _database_unavailable)
    app.add_exception_handler(sa_exc.IntegrityError, _integrity_error)


_DESCRIPTIONS = {
    400: "A device could not be opened or did not answer (one sentence in detail).",
    401: "Not authenticated: missing, wrong, expired or revoked credentials.",
    403: "Not allowed for this role, or a browser change without its CSRF token.",
    404: "No such record.",
    409: (
        "Conflicts with what is stored (a taken name, dependent records), with a change made "
        "at the same time (a record it refers to deleted meanwhile) or with a live session's "
        "state (FES enable while the e-stop is latched)."
    ),
    413: "The upload is over the size limit.",
    422: "Invalid input: one sentence in detail (and pydantic's list in errors).",
    429: "Too many failed sign-ins: wait for the seconds in the Retry-After header.",
    503: "The database is unavailable for the moment (Retry-After): try again shortly.",
}


def error_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` for these error statuses, each a JSON :class:`ErrorBody`.

    The schema is given inline under ``application/json`` (not as ``model``), because FastAPI
    would otherwise document it under the route's own media type (text/csv, application/pdf).
    """
    content = {"application/json": {"schema": ErrorBody.model_json_schema()}}
    return {s: {"description": _DESCRIPTIONS[s], "content": content} for s in statuses}


AUTH_ERRORS = error_responses(401, 403, 422, 503)
"""What every authenticated route can answer besides success."""
