"""A backup's ``manifest.json``: what the backup holds, written last, read first.

A directory with a manifest is a finished backup (one without is not a backup, or one cut
short). Paths in it are relative to the backup directory and use ``/``; one that is absolute or
climbs out (``..``) is refused on reading, so a doctored manifest cannot make ``restore`` write
outside the data directory.
"""

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, Literal

from tremorlab.store.errors import BackupError

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "MANIFEST_NAME",
    "DatabaseEntry",
    "FileEntry",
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


def write_manifest(directory: Path, manifest: Manifest) -> Path:
    """Write ``<directory>/manifest.json`` (atomically, flushed to disk)."""
    path = directory / MANIFEST_NAME
    tmp = directory / f".{MANIFEST_NAME}.part"
    text = json.dumps(manifest.to_json(), indent=2, ensure_ascii=False) + "\n"
    with tmp.open("w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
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
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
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


def _parse(raw: Any) -> Manifest:
    if not isinstance(raw, dict) or raw.get("format") != FORMAT:
        raise ValueError(f"expected format '{FORMAT}'")
    version = raw.get("format_version")
    if version != FORMAT_VERSION:
        raise ValueError(
            f"expected format version {FORMAT_VERSION} but found {version!r} (a newer "
            "TremorLab's backup?)"
        )
    database = DatabaseEntry(**raw["database"])
    if database.kind not in ("sqlite", "postgresql") or safe_relative(database.file) is None:
        raise ValueError(f"unexpected database entry {raw['database']!r}")
    files = [FileEntry(**f) for f in raw["files"]]
    for entry in files:
        if safe_relative(entry.path) is None or entry.path.split("/")[0] not in (
            "recordings",
            "reports",
        ):
            raise ValueError(
                f"the file path {entry.path!r} is not a path inside recordings/ or reports/"
            )
    counts = {str(k): int(v) for k, v in dict(raw["row_counts"]).items()}
    return Manifest(
        tremorlab_version=str(raw["tremorlab_version"]),
        created_at=str(raw["created_at"]),
        database=database,
        row_counts=counts,
        files=files,
        problems=[Problem(**p) for p in raw.get("problems", [])],
        skipped={str(k): int(v) for k, v in dict(raw.get("skipped", {})).items()},
    )
