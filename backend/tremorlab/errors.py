"""The project's exception tree.

Every error a user can meet is one of these, raised with one clear sentence that names what was
expected and what was found. Each derives from a builtin too, so callers that do not know the
project still catch them sensibly (``except ValueError``). ``cli`` maps :class:`TremorLabError` to
exit code 2 and one line on stderr; ``api`` maps it to a 4xx JSON body.
"""

__all__ = [
    "AnalysisError",
    "ConfigError",
    "DeviceError",
    "RecordingError",
    "TremorLabError",
    "excerpt",
    "first_line",
]


class TremorLabError(Exception):
    """Base of every user-facing error; ``str(err)`` is the sentence shown to the user."""


class RecordingError(TremorLabError, ValueError):
    """A recording file or array that cannot be read, written or used as given."""


class AnalysisError(TremorLabError, ValueError):
    """Analysis parameters or data that make an analysis impossible (too short, too slow, ...)."""


class DeviceError(TremorLabError, OSError):
    """A serial device, port or stimulator that fails or answers wrongly."""


class ConfigError(TremorLabError, ValueError):
    """A setting with a value TremorLab refuses."""


def excerpt(text: str, max_chars: int = 60) -> str:
    """``text`` fit to be quoted in an error sentence: one line, at most ``max_chars``.

    Control and other unprintable characters (``\\r``, NUL, line separators) are shown escaped,
    as Python writes them, so that a message quoting a damaged file stays one readable line.
    """
    shown = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
    return shown if len(shown) <= max_chars else shown[: max_chars - 1] + "…"


def first_line(err: BaseException, max_chars: int = 200) -> str:
    """The first line of an exception's text, fit to quote (:func:`excerpt`); a database
    driver's own error for SQLAlchemy's wrapper (its ``orig``, without the SQL); the type's
    name for an exception without text."""
    cause = getattr(err, "orig", None) or err
    text = str(cause).strip()
    return excerpt(text.splitlines()[0], max_chars) if text else type(cause).__name__
