"""Taking a backup beside a running server: the database snapshot first, then its files.

The snapshot fixes what the backup holds. SQLite: the online backup API
(``sqlite3.Connection.backup``) copies every page in one step, inside one read transaction, so
a writer committing meanwhile (WAL mode lets it) is either wholly in the copy or not at all.
PostgreSQL: a REPEATABLE READ transaction exports its snapshot, ``pg_dump --snapshot`` dumps
exactly that, and the same transaction reads the rows that name files. The files those rows
name (recordings and rendered reports never change once a row names them) are then copied and
hashed in one read; a recording whose file is missing or whose SHA-256 differs from its row's is
a :class:`~tremorlab.store.backup.manifest.Problem`: listed, not fatal. Two missing files are
no problem, and left out (:class:`~tremorlab.store.backup.manifest.LeftOut`): a report's
rendering (a cache, rendered again when next asked for; a report rendered anew after the
snapshot removes the file the snapshot names) and a recording the live database no longer
names (deleted while the backup ran). Files no row of the snapshot names are left out and
counted: a live session's recording still being written (``recordings/live/``, a row only when
it ends), interrupted uploads.
"""

import contextlib
import os
import sqlite3
from pathlib import Path
from urllib.parse import quote

import sqlalchemy.exc
from sqlalchemy import text

from tremorlab import __version__
from tremorlab.clock import utcnow
from tremorlab.store.backup.catalogue import (
    Catalogue,
    FileRef,
    catalogue_from_query,
    sqlite_catalogue,
)
from tremorlab.store.backup.files import (
    DIR_MODE,
    FILE_MODE,
    Created,
    Progress,
    WriteError,
    stream_file,
)
from tremorlab.store.backup.manifest import (
    DatabaseEntry,
    FileEntry,
    LeftOut,
    Manifest,
    Problem,
    safe_relative,
    write_manifest,
)
from tremorlab.store.backup.postgres import dump_database
from tremorlab.store.db import SQLITE_BUSY_TIMEOUT_MS, Store, _no_schema_sentence
from tremorlab.store.errors import BackupError

__all__ = ["PGDUMP_FILE", "SQLITE_FILE", "take_backup"]

SQLITE_FILE = "tremorlab.db"
PGDUMP_FILE = "database.pgdump"
LIVE_DIR = "live"  # tremorlab.api.live writes <recordings>/live/<session id>.tlrec


def take_backup(store: Store, out_dir: Path, *, progress: Progress | None = None) -> Manifest:
    """Back up the installation of ``store`` into ``out_dir`` (new or empty) and write its
    manifest; returns it (``manifest.problems``: the files that could not be backed up).

    Raises
    ------
    BackupError
        ``out_dir`` is not empty or cannot be written (a full disk), the database cannot be
        reached or holds no TremorLab schema, pg_dump is missing or fails (one sentence).
        Nothing it wrote is left in ``out_dir`` then (nor when interrupted), and nothing else
        is removed.
    """
    created = Created(file_mode=FILE_MODE, dir_mode=DIR_MODE)
    try:
        _claim(out_dir, created)
        schema: str | None = None
        if store.dialect == "sqlite":
            db_file = SQLITE_FILE
            catalogue = _snapshot_sqlite(store, out_dir / db_file, created)
        else:
            db_file = PGDUMP_FILE
            _new_file(out_dir / db_file, created)  # pg_dump writes into it: its mode kept
            schema, catalogue = _snapshot_postgres(store, out_dir / db_file)
        if catalogue.revision is None:
            raise BackupError(
                f"the database {_where(store)} holds no TremorLab schema (no Alembic revision): "
                "nothing to back up (do TREMORLAB_DATA_DIR and TREMORLAB_DATABASE_URL name the "
                "installation?)"
            )
        try:
            size, sha256 = _hashed(out_dir / db_file, "database snapshot", progress)
        except OSError as err:  # the snapshot it has just written
            raise _cannot_write(out_dir, err) from None
        files, problems, left_out = _copy_files(store, out_dir, catalogue, progress, created)
        manifest = Manifest(
            tremorlab_version=__version__,
            created_at=utcnow().isoformat(timespec="seconds").replace("+00:00", "Z"),
            database=DatabaseEntry(
                kind="sqlite" if store.dialect == "sqlite" else "postgresql",
                file=db_file,
                size_bytes=size,
                sha256=sha256,
                alembic_revision=catalogue.revision,
                schema=schema,
            ),
            row_counts=catalogue.row_counts,
            files=files,
            problems=problems,
            skipped=_skipped(store, catalogue),
            left_out=left_out,
        )
        try:
            write_manifest(out_dir, manifest, created)
        except OSError as err:
            raise _cannot_write(out_dir, err) from None
    except BaseException:
        created.remove()  # what it wrote, and only that
        raise
    return manifest


def _cannot_write(out_dir: Path, err: OSError | sqlite3.Error) -> BackupError:
    """``cannot write the backup to DIR: No space left on device``: the backup's own disk, not
    the installation's problem (the backup is abandoned)."""
    why = err.strerror if isinstance(err, OSError) else str(err)
    return BackupError(f"cannot write the backup to {out_dir}: {why or err}")


def _where(store: Store) -> str:
    return store.engine.url.render_as_string(hide_password=True)


def _claim(out_dir: Path, created: Created) -> None:
    """Check that ``out_dir`` is new or empty; create it (and its missing parents) if new."""
    if out_dir.exists() or out_dir.is_symlink():
        if not out_dir.is_dir():
            raise BackupError(f"{out_dir} is not a directory: give a new or empty one")
        entries = sorted(p.name for p in out_dir.iterdir())
        if entries:
            raise BackupError(
                f"{out_dir} is not empty (it holds {len(entries)} entries: "
                f"{', '.join(entries[:3])}{', ...' if len(entries) > 3 else ''}): a backup "
                "goes into a new or empty directory, never over another"
            )
        return
    try:
        created.makedirs(out_dir)
    except OSError as err:
        raise BackupError(f"cannot create {out_dir}: {err.strerror or err}") from None


def _new_file(path: Path, created: Created) -> None:
    """Create the empty file ``path`` of the backup (its owner's only), recorded."""
    try:
        os.close(created.new_file(path))
    except OSError as err:
        raise _cannot_write(path.parent, err) from None


def _snapshot_sqlite(store: Store, dest: Path, created: Created) -> Catalogue:
    database = store.engine.url.database
    if not database or database == ":memory:":
        raise BackupError("the database is in memory: there is no file to back up")
    source = Path(database)
    if not source.is_file():
        raise BackupError(
            f"there is no database at {source}: nothing to back up (do TREMORLAB_DATA_DIR and "
            "TREMORLAB_DATABASE_URL name the installation?)"
        )
    _new_file(dest, created)  # empty: SQLite takes it for an empty database, keeps its mode
    created.add(Path(f"{dest}-journal"))  # SQLite's, while it writes the copy
    try:
        # read-only: the backup never writes to the installation's database
        src = sqlite3.connect(
            f"file:{quote(str(source.resolve()))}?mode=ro",
            uri=True,
            timeout=SQLITE_BUSY_TIMEOUT_MS / 1000,
        )
        try:
            dst = sqlite3.connect(dest)
            try:
                src.backup(dst)  # pages=-1: every page in one step, one read transaction
                # a single self-contained file, which nothing opens for writing again
                dst.execute("PRAGMA journal_mode=DELETE")
                catalogue = sqlite_catalogue(dst)
            finally:
                dst.close()
        finally:
            src.close()
    except sqlite3.Error as err:
        if getattr(err, "sqlite_errorcode", None) == sqlite3.SQLITE_FULL:
            raise _cannot_write(dest.parent, err) from None  # the copy's disk, not the source
        raise BackupError(f"cannot back up the database {source}: {err}") from None
    try:
        with dest.open("rb+") as f:
            os.fsync(f.fileno())
    except OSError as err:
        raise _cannot_write(dest.parent, err) from None
    return catalogue


_TABLES_OF_SCHEMA = (
    "SELECT table_name FROM information_schema.tables "
    "WHERE table_schema = current_schema() AND table_type = 'BASE TABLE'"
)


def _snapshot_postgres(store: Store, dest: Path) -> tuple[str, Catalogue]:
    try:
        with store.engine.connect() as conn:
            conn = conn.execution_options(isolation_level="REPEATABLE READ")
            with conn.begin():
                # the transaction's snapshot, taken by its first statement and shared with
                # pg_dump: the rows read here are the rows it dumps
                snapshot = str(conn.execute(text("SELECT pg_export_snapshot()")).scalar_one())
                schema = conn.execute(text("SELECT current_schema()")).scalar()
                if schema is None:
                    raise BackupError(_no_schema_sentence(store.engine))
                present = [str(r[0]) for r in conn.execute(text(_TABLES_OF_SCHEMA))]
                catalogue = catalogue_from_query(present, lambda sql: conn.execute(text(sql)).all())
                dump_database(store.engine.url, schema=str(schema), snapshot=snapshot, out=dest)
    except sqlalchemy.exc.DBAPIError as err:  # unreachable, refused; a hot standby's refusal
        first = str(err.orig or err).strip().splitlines()[0]
        raise BackupError(f"cannot back up the database {_where(store)}: {first}") from None
    return str(schema), catalogue


def _hashed(path: Path, label: str, progress: Progress | None) -> tuple[int, str]:
    if progress is not None:
        progress.start(label, path.stat().st_size)
    size, sha256 = stream_file(path, advance=progress.advance if progress else None)
    if progress is not None:
        progress.finish()
    return size, sha256


def _still_named(store: Store, ref: FileRef) -> bool:
    """Whether the live database still has the recording row of ``ref`` with its path (True
    where that cannot be read: then the missing file is a problem, as it would be)."""
    try:
        if store.dialect == "sqlite":
            source = Path(store.engine.url.database or "")
            conn = sqlite3.connect(  # read-only, as the snapshot was taken
                f"file:{quote(str(source.resolve()))}?mode=ro",
                uri=True,
                timeout=SQLITE_BUSY_TIMEOUT_MS / 1000,
            )
            try:
                row = conn.execute(
                    "SELECT count(*) FROM recordings WHERE id = ? AND path = ?",
                    (ref.row_id, ref.path),
                ).fetchone()
            finally:
                conn.close()
            return bool(row[0])
        with store.engine.connect() as live:
            return bool(
                live.execute(
                    text("SELECT count(*) FROM recordings WHERE id = :id AND path = :path"),
                    {"id": ref.row_id, "path": ref.path},
                ).scalar_one()
            )
    except (sqlite3.Error, sqlalchemy.exc.SQLAlchemyError, OSError):
        return True


def _copy_files(
    store: Store,
    out_dir: Path,
    catalogue: Catalogue,
    progress: Progress | None,
    created: Created,
) -> tuple[list[FileEntry], list[Problem], list[LeftOut]]:
    bases = {"recordings": store.recordings_dir, "reports": store.reports_dir}
    total = 0
    for ref in catalogue.files:
        with contextlib.suppress(OSError):
            total += (bases[ref.area] / ref.path).stat().st_size
    if progress is not None:
        progress.start("copying files", total)
    files: list[FileEntry] = []
    problems: list[Problem] = []
    left_out: list[LeftOut] = []
    for ref in catalogue.files:
        relative = safe_relative(ref.path)
        shown = f"{ref.backup_path} ({ref.belongs_to})"
        if relative is None:
            problems.append(
                Problem(
                    ref.backup_path,
                    ref.belongs_to,
                    "outside",
                    f"{shown}: the path is not inside the {ref.area} directory, so the file "
                    "was not backed up",
                )
            )
            continue
        src = bases[ref.area] / relative
        dst = out_dir / ref.area / relative
        try:
            size, sha256 = stream_file(
                src, dst, advance=progress.advance if progress else None, created=created
            )
        except WriteError as err:  # the backup's disk (full): the backup is abandoned
            raise _cannot_write(out_dir, err) from None
        except FileNotFoundError:
            if ref.area == "reports":
                left_out.append(
                    LeftOut(
                        ref.backup_path,
                        ref.belongs_to,
                        "rendering_missing",
                        f"{shown} is missing from {bases[ref.area]}: a rendering, made again "
                        "when it is next asked for",
                    )
                )
                continue
            if not _still_named(store, ref):
                left_out.append(
                    LeftOut(
                        ref.backup_path,
                        ref.belongs_to,
                        "deleted_meanwhile",
                        f"{shown} was deleted while the backup ran (the snapshot, taken "
                        "before, still has its row)",
                    )
                )
                continue
            problems.append(
                Problem(
                    ref.backup_path,
                    ref.belongs_to,
                    "missing",
                    f"{shown} is missing from {bases[ref.area]}",
                )
            )
            continue
        except OSError as err:
            problems.append(
                Problem(
                    ref.backup_path,
                    ref.belongs_to,
                    "unreadable",
                    f"{shown} cannot be read from {bases[ref.area]}: {err.strerror or err}",
                )
            )
            continue
        files.append(FileEntry(ref.backup_path, size, sha256, ref.belongs_to))
        if ref.sha256 is not None and sha256 != ref.sha256:
            problems.append(
                Problem(
                    ref.backup_path,
                    ref.belongs_to,
                    "sha256_differs",
                    f"{shown} has SHA-256 {sha256[:12]}… but its row says "
                    f"{ref.sha256[:12]}…: the file changed after it was stored (backed up as "
                    "it is now)",
                )
            )
    if progress is not None:
        progress.finish()
    return files, problems, left_out


def _skipped(store: Store, catalogue: Catalogue) -> dict[str, int]:
    """Files in the data directory that no row of the snapshot names, counted: ``live``
    (recordings of live sessions still being written), ``unreferenced`` (the rest)."""
    named = {ref.backup_path for ref in catalogue.files}
    live = unreferenced = 0
    for area, base in (("recordings", store.recordings_dir), ("reports", store.reports_dir)):
        if not base.is_dir():
            continue
        for path in base.rglob("*"):
            if not path.is_file():
                continue
            relative = path.relative_to(base)
            if f"{area}/{relative.as_posix()}" in named:
                continue
            if area == "recordings" and relative.parts[0] == LIVE_DIR:
                live += 1
            else:
                unreferenced += 1
    return {"live": live, "unreferenced": unreferenced}
