"""A backup's ``manifest.json``: what the backup holds, written last, read first.

A directory with a manifest is a finished backup (one without is not a backup, or one cut
short). Paths in it are relative to the backup directory and use ``/``; one that is absolute or
climbs out (``..``) is refused on reading, so a doctored manifest cannot make ``restore`` write
outside the data directory.
"""

import errno
import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, Literal

from tremorlab.store.backup.files import FILE_MODE, Created, not_a_regular_file
from tremorlab.store.errors import BackupError

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "MANIFEST_NAME",
    "DatabaseEntry",
    "FileEntry",
    "LeftOut",
    "Manifest",
    "Problem",
    "ProblemKind",
    "read_manifest",
    "safe_relative",
    "write_manifest",
]

MANIFEST_NAME = "manifest.json"
FORMAT = "tremorlab-backup"
FORMAT_VERSION = 1
DatabaseKind = Literal["sqlite", "postgresql"]
ProblemKind = Literal["missing", "sha256_differs", "outside", "unreadable"]
LeftOutReason = Literal["rendering_missing", "deleted_meanwhile"]


@dataclass(frozen=True)
class DatabaseEntry:
    """The database snapshot: ``tremorlab.db`` (SQLite) or ``database.pgdump`` (pg_dump's
    custom format) and what it holds.

    Attributes
    ----------
    schema : str or None
        The PostgreSQL schema dumped (the installation's ``current_schema()``); None on SQLite.
    """

    kind: DatabaseKind
    file: str
    size_bytes: int
    sha256: str
    alembic_revision: str | None
    schema: str | None = None


@dataclass(frozen=True)
class FileEntry:
    """A file of the backup: ``recordings/<Recording.path>`` or ``reports/<html or pdf>``."""

    path: str
    size_bytes: int
    sha256: str
    belongs_to: str
    """The row that names it: ``recording 3``, ``report 5 (html)``."""


@dataclass(frozen=True)
class Problem:
    """A file the snapshot names that could not be backed up as it should (one sentence)."""

    path: str
    belongs_to: str
    kind: ProblemKind
    sentence: str


@dataclass(frozen=True)
class LeftOut:
    """A file the snapshot names that was left out, and is no problem (one sentence):
    ``rendering_missing``, a report's HTML or PDF that was not there (a cache, rendered again
    when next asked for: a report rendered anew meanwhile removes the one it replaces);
    ``deleted_meanwhile``, a recording deleted while the backup ran (the live database no
    longer names it; the snapshot, taken before, still does)."""

    path: str
    belongs_to: str
    reason: LeftOutReason
    sentence: str


@dataclass(frozen=True)
class Manifest:
    """Everything ``manifest.json`` says (:func:`write_manifest`, :func:`read_manifest`)."""

    tremorlab_version: str
    created_at: str
    """UTC, ISO 8601 ending in ``Z``."""
    database: DatabaseEntry
    row_counts: dict[str, int]
    files: list[FileEntry]
    problems: list[Problem] = field(default_factory=list)
    skipped: dict[str, int] = field(default_factory=dict)
    """Files left out on purpose: ``live`` (live sessions still being written, no row yet),
    ``unreferenced`` (named by no row of the snapshot: interrupted uploads, leftovers)."""
    left_out: list[LeftOut] = field(default_factory=list)
    """Files the snapshot names that were left out and are no problem (:class:`LeftOut`)."""

    @property
    def total_bytes(self) -> int:
        """The size of the snapshot and every file, bytes."""
        return self.database.size_bytes + sum(f.size_bytes for f in self.files)

    def to_json(self) -> dict[str, Any]:
        return {"format": FORMAT, "format_version": FORMAT_VERSION, **asdict(self)}


def safe_relative(path: str) -> PurePosixPath | None:
    """``path`` as a relative path that stays inside its directory; None if it is empty,
    absolute or climbs out with ``..``."""
    if not path or "\\" in path or "\x00" in path:
        return None
    pure = PurePosixPath(path)
    if pure.is_absolute() or ".." in pure.parts or pure == PurePosixPath("."):
        return None
    return pure


def write_manifest(directory: Path, manifest: Manifest, created: Created | None = None) -> Path:
    """Write ``<directory>/manifest.json`` (atomically, flushed to disk; a new file, its
    owner's only, recorded in ``created``)."""
    made = created if created is not None else Created(file_mode=FILE_MODE)
    path = directory / MANIFEST_NAME
    tmp = directory / f".{MANIFEST_NAME}.part"
    text = json.dumps(manifest.to_json(), indent=2, ensure_ascii=False) + "\n"
    with os.fdopen(made.new_file(tmp), "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    if path.exists() or path.is_symlink():  # never over another's
        raise FileExistsError(errno.EEXIST, os.strerror(errno.EEXIST), str(path))
    made.add(path)
    os.replace(tmp, path)
    return path


def read_manifest(directory: Path) -> Manifest:
    """The manifest of the backup in ``directory``.

    Raises
    ------
    BackupError
        No manifest (not a backup, or one cut short), or one that cannot be read as one.
    """
    path = directory / MANIFEST_NAME
    if not directory.is_dir():
        raise BackupError(f"{directory} is not a directory: expected a TremorLab backup")
    why = not_a_regular_file(directory, MANIFEST_NAME)
    if why is not None and why != "is missing":
        raise BackupError(f"{path} {why}")
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC | os.O_NOFOLLOW)
        with os.fdopen(fd, encoding="utf-8") as f:
            raw = json.loads(f.read())
    except FileNotFoundError:
        raise BackupError(
            f"{directory} holds no {MANIFEST_NAME}: it is not a TremorLab backup, or one cut "
            "short before it was finished"
        ) from None
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise BackupError(f"cannot read {path}: {err}") from None
    try:
        return _parse(raw)
    except (KeyError, TypeError, ValueError) as err:
        raise BackupError(f"{path} is not a TremorLab backup manifest: {err}") from None


_SHA256_DIGITS = frozenset("0123456789abcdef")
_PROBLEM_KINDS = ("missing", "sha256_differs", "outside", "unreadable")
_LEFT_OUT_REASONS = ("rendering_missing", "deleted_meanwhile")


def _field(
    entry: dict[str, Any], key: str, where: str, kind: type, *, optional: bool = False
) -> Any:
    """``entry[key]``, which must be of ``kind`` (or None where ``optional``)."""
    if key not in entry:
        if optional:
            return None
        raise ValueError(f"{where} has no {key!r}")
    value = entry[key]
    if value is None and optional:
        return None
    # bool is an int to Python, never a size or a count here
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise ValueError(f"{where}: {key} is {value!r}, expected {_KIND_NAMES[kind]}")
    if isinstance(value, int) and value < 0:
        raise ValueError(f"{where}: {key} is {value!r}, expected a number of 0 or more")
    return value


_KIND_NAMES: dict[type, str] = {str: "a string", int: "a whole number", dict: "an object"}


def _object(raw: Any, where: str) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise ValueError(f"{where} is {type(raw).__name__}, expected an object")
    return raw


def _sha256(entry: dict[str, Any], where: str) -> str:
    value: str = _field(entry, "sha256", where, str)
    if len(value) != 64 or not _SHA256_DIGITS.issuperset(value):
        raise ValueError(f"{where}: sha256 is {value!r}, expected 64 lowercase hex digits")
    return value


def _counts(raw: Any, where: str) -> dict[str, int]:
    counts = _object(raw, where)
    return {str(k): _field(counts, k, where, int) for k in counts}


def _parse(raw: Any) -> Manifest:
    if not isinstance(raw, dict) or raw.get("format") != FORMAT:
        raise ValueError(f"expected format '{FORMAT}'")
    version = raw.get("format_version")
    if version != FORMAT_VERSION:
        raise ValueError(
            f"expected format version {FORMAT_VERSION} but found {version!r} (a newer "
            "TremorLab's backup?)"
        )
    db = _object(raw.get("database"), "the database entry")
    database = DatabaseEntry(
        kind=_field(db, "kind", "the database entry", str),
        file=_field(db, "file", "the database entry", str),
        size_bytes=_field(db, "size_bytes", "the database entry", int),
        sha256=_sha256(db, "the database entry"),
        alembic_revision=_field(db, "alembic_revision", "the database entry", str, optional=True),
        schema=_field(db, "schema", "the database entry", str, optional=True),
    )
    if database.kind not in ("sqlite", "postgresql") or safe_relative(database.file) is None:
        raise ValueError(f"unexpected database entry {raw['database']!r}")
    if not isinstance(raw.get("files"), list):
        raise ValueError("the files are not a list")
    files: list[FileEntry] = []
    seen: dict[PurePosixPath, str] = {PurePosixPath(database.file): database.file}
    for i, item in enumerate(raw["files"]):
        where = f"file entry {i + 1}"
        f = _object(item, where)
        entry = FileEntry(
            path=_field(f, "path", where, str),
            size_bytes=_field(f, "size_bytes", where, int),
            sha256=_sha256(f, where),
            belongs_to=_field(f, "belongs_to", where, str),
        )
        pure = safe_relative(entry.path)
        if pure is None or len(pure.parts) < 2 or pure.parts[0] not in ("recordings", "reports"):
            raise ValueError(
                f"the file path {entry.path!r} is not a path inside recordings/ or reports/"
            )
        if pure in seen:  # one file, restored once: a second entry is a doctored manifest
            raise ValueError(f"the file path {entry.path!r} is listed twice (as {seen[pure]!r})")
        seen[pure] = entry.path
        files.append(entry)
    if not isinstance(raw.get("problems", []), list):
        raise ValueError("the problems are not a list")
    problems: list[Problem] = []
    for i, item in enumerate(raw.get("problems", [])):
        where = f"problem {i + 1}"
        p = _object(item, where)
        problem = Problem(
            path=_field(p, "path", where, str),
            belongs_to=_field(p, "belongs_to", where, str),
            kind=_field(p, "kind", where, str),
            sentence=_field(p, "sentence", where, str),
        )
        if problem.kind not in _PROBLEM_KINDS:
            raise ValueError(f"{where}: kind is {problem.kind!r}, expected one of {_PROBLEM_KINDS}")
        problems.append(problem)
    if not isinstance(raw.get("left_out", []), list):
        raise ValueError("the files left out are not a list")
    left_out: list[LeftOut] = []
    for i, item in enumerate(raw.get("left_out", [])):
        where = f"left-out file {i + 1}"
        o = _object(item, where)
        gone = LeftOut(
            path=_field(o, "path", where, str),
            belongs_to=_field(o, "belongs_to", where, str),
            reason=_field(o, "reason", where, str),
            sentence=_field(o, "sentence", where, str),
        )
        if gone.reason not in _LEFT_OUT_REASONS:
            raise ValueError(
                f"{where}: reason is {gone.reason!r}, expected one of {_LEFT_OUT_REASONS}"
            )
        left_out.append(gone)
    return Manifest(
        tremorlab_version=_field(raw, "tremorlab_version", "the manifest", str),
        created_at=_field(raw, "created_at", "the manifest", str),
        database=database,
        row_counts=_counts(raw.get("row_counts"), "the row counts"),
        files=files,
        problems=problems,
        skipped=_counts(raw.get("skipped", {}), "the skipped counts"),
        left_out=left_out,
    )
