"""Errors of the store: each is a :class:`~tremorlab.errors.TremorLabError` with one sentence.

``api`` maps them once to HTTP statuses (404, 409, 422, 401, 403, 413, 429, 503); ``cli`` to
exit code 2.
"""

from tremorlab.errors import RecordingError, TremorLabError

__all__ = [
    "AuthenticationError",
    "BackupError",
    "ConflictError",
    "InvalidInputError",
    "NotFoundError",
    "NotStoredError",
    "PayloadTooLargeError",
    "PermissionDeniedError",
    "TooManyAttemptsError",
]


class NotFoundError(TremorLabError, LookupError):
    """No record with that id (or name)."""


class ConflictError(TremorLabError, ValueError):
    """The change clashes with what is stored (a taken name, dependent records)."""


class InvalidInputError(TremorLabError, ValueError):
    """Values that are well-formed but make no sense together (an end before its start)."""


class AuthenticationError(TremorLabError, PermissionError):
    """Missing, wrong, expired or revoked credentials."""


class PermissionDeniedError(TremorLabError, PermissionError):
    """Authenticated, but the role does not allow this."""


class TooManyAttemptsError(TremorLabError, PermissionError):
    """Too many failed sign-ins: refused until ``retry_after_s`` has passed (429).

    Attributes
    ----------
    retry_after_s : int, s
        When to try again (the ``Retry-After`` header).
    """

    def __init__(self, message: str, *, retry_after_s: int) -> None:
        super().__init__(message)
        self.retry_after_s = retry_after_s


class BackupError(TremorLabError, ValueError):
    """A backup that cannot be taken, read, verified or restored as asked (an output directory
    that is not empty, a damaged backup, a missing ``pg_dump``)."""


class PayloadTooLargeError(RecordingError):
    """An upload over the size limit (``TREMORLAB_MAX_RECORDING_BYTES``)."""


class NotStoredError(TremorLabError, RuntimeError):
    """Work that was done but could not be stored (a live session stopped, its storing failed):
    the sentence says what was done and what is kept (503)."""
