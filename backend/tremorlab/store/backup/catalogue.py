"""What a database snapshot holds: its Alembic revision, its row counts and the files it names.

The same catalogue is read from a SQLite snapshot file, from a PostgreSQL transaction (the one
whose snapshot ``pg_dump`` exports) and from a ``pg_dump`` archive (its table data), so that
the backup, ``--verify`` and ``restore`` all check the files against the rows of the snapshot
itself, never against the live database. Queries are plain SQL on the columns every Alembic
revision has, so a snapshot of an older schema is read too.
"""

import sqlite3
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal
from urllib.parse import quote

from tremorlab.store.models import Base

__all__ = [
    "TABLES",
    "Catalogue",
    "FileRef",
    "catalogue_from_query",
    "catalogue_from_rows",
    "open_sqlite_snapshot",
    "sqlite_catalogue",
]

TABLES: tuple[str, ...] = tuple(t.name for t in Base.metadata.sorted_tables)
"""TremorLab's tables, counted in the manifest (those an older snapshot lacks are left out)."""

Area = Literal["recordings", "reports"]
Query = Callable[[str], Sequence[Sequence[Any]]]


@dataclass(frozen=True)
class FileRef:
    """A file named by a row: ``Recording.path`` (relative to the recordings directory) or a
    report's ``html_path``/``pdf_path`` (relative to the reports directory).

    Attributes
    ----------
    sha256 : str or None
        The row's SHA-256 of the file (recordings; renderings have none).
    row_id : int
        The id of the row (``belongs_to`` says of which table).
    """

    area: Area
    path: str
    sha256: str | None
    belongs_to: str
    row_id: int

    @property
    def backup_path(self) -> str:
        """Its path in a backup: ``recordings/<path>`` or ``reports/<path>``."""
        return f"{self.area}/{self.path}"


@dataclass(frozen=True)
class Catalogue:
    """What one snapshot holds."""

    revision: str | None
    row_counts: dict[str, int]
    files: list[FileRef]


def catalogue_from_rows(
    revision: str | None,
    row_counts: dict[str, int],
    recordings: Iterable[Sequence[Any]],
    reports: Iterable[Sequence[Any]],
) -> Catalogue:
    """The catalogue of ``recordings`` rows ``(id, path, sha256)`` and ``reports`` rows
    ``(id, html_path, pdf_path)``, each sorted by id."""
    files = [
        FileRef("recordings", str(path), str(sha256).lower(), f"recording {rid}", int(rid))
        for rid, path, sha256 in sorted(recordings, key=lambda r: int(r[0]))
    ]
    for rid, html, pdf in sorted(reports, key=lambda r: int(r[0])):
        for kind, path in (("html", html), ("pdf", pdf)):
            if path:
                files.append(
                    FileRef("reports", str(path), None, f"report {rid} ({kind})", int(rid))
                )
    return Catalogue(revision, row_counts, files)


def catalogue_from_query(present: Iterable[str], query: Query) -> Catalogue:
    """The catalogue read through ``query`` (SQL in, rows out) from a database whose tables
    are ``present``."""
    tables = set(present)
    revision = None
    if "alembic_version" in tables:
        rows = query("SELECT version_num FROM alembic_version")
        revision = str(rows[0][0]) if rows else None
    counts = {
        name: int(query(f'SELECT count(*) FROM "{name}"')[0][0])
        for name in sorted(TABLES)
        if name in tables
    }
    recordings = query("SELECT id, path, sha256 FROM recordings") if "recordings" in tables else []
    reports = query("SELECT id, html_path, pdf_path FROM reports") if "reports" in tables else []
    return catalogue_from_rows(revision, counts, recordings, reports)


def open_sqlite_snapshot(path: Path) -> sqlite3.Connection:
    """A read-only connection to a SQLite snapshot that writes nothing beside it (``immutable``:
    a backup is never changed, not even by a journal)."""
    return sqlite3.connect(f"file:{quote(str(path.resolve()))}?mode=ro&immutable=1", uri=True)


def sqlite_catalogue(conn: sqlite3.Connection) -> Catalogue:
    """The catalogue of the SQLite database on ``conn``."""
    present = [
        str(r[0]) for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")
    ]
    return catalogue_from_query(present, lambda sql: conn.execute(sql).fetchall())
