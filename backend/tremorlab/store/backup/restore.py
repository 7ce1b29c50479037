"""Restoring a backup into an empty installation, all or nothing.

Nothing already stored is lost: the installation must hold nothing (nothing in its database,
no file in its recordings and reports directories), and the backup must verify, before
anything is written. Emptiness is checked before the verify (a quick refusal), after it (a
verify takes minutes), and the database's once more right before it is put in place. The files
are copied (and hashed again on the way), then the database is put in place last: SQLite's
snapshot moved in whole, a dump restored by ``pg_restore`` in one transaction. A failure
removes what was copied. The schema is not migrated here: the server
migrates it when it starts (``open_store``), as after any upgrade.
"""

import contextlib
import os
import signal
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from urllib.parse import quote

import sqlalchemy.exc
from sqlalchemy import text

from tremorlab.store.backup.files import Created, Progress, WriteError, stream_file
from tremorlab.store.backup.manifest import Manifest, read_manifest, safe_relative
from tremorlab.store.backup.postgres import (
    quoted_identifier,
    restore_dump,
    schema_objects,
    search_path_query,
)
from tremorlab.store.backup.verify import verify_backup
from tremorlab.store.db import Store
from tremorlab.store.errors import BackupError, ConflictError
from tremorlab.store.migrate import known_revision

__all__ = ["DamagedBackupError", "Restored", "restore_backup"]


class DamagedBackupError(BackupError):
    """A backup that does not verify; ``problems`` says each thing found, one sentence each."""

    def __init__(self, message: str, problems: list[str]) -> None:
        super().__init__(message)
        self.problems = problems


@dataclass(frozen=True)
class Restored:
    """What :func:`restore_backup` put in place."""

    manifest: Manifest
    n_files: int
    n_bytes: int


def restore_backup(
    store: Store,
    directory: Path,
    *,
    accept_listed_problems: bool = False,
    progress: Progress | None = None,
) -> Restored:
    """Restore the backup in ``directory`` into the (empty) installation of ``store``.

    Take the installation for this process first (the data directory's locks,
    :func:`tremorlab.cli._common.take_for_restore`, and ``open_store(hold=True,
    restoring=True)``): no server may start on it meanwhile, nor another command open it.

    Parameters
    ----------
    accept_listed_problems : bool
        Restore a backup whose manifest lists problems found when it was taken (a recording's
        file that was already missing): the installation then lacks those files, as it did.

    Raises
    ------
    ConflictError
        The installation is not empty (the sentence says what it holds).
    DamagedBackupError
        The backup does not verify; nothing was changed.
    BackupError
        Not a backup, one of another kind of database, of a newer TremorLab, or one whose
        manifest lists problems (without ``accept_listed_problems``).
    """
    manifest = read_manifest(directory)
    kind = manifest.database.kind
    if (kind == "sqlite") != (store.dialect == "sqlite"):
        setting = "names PostgreSQL" if kind == "sqlite" else "names SQLite (or is unset)"
        raise BackupError(
            f"the backup in {directory} is of a {'SQLite' if kind == 'sqlite' else 'PostgreSQL'} "
            f"database but TREMORLAB_DATABASE_URL {setting}: restore it into an installation "
            "of the same kind"
        )
    revision = manifest.database.alembic_revision
    if revision is None or not known_revision(revision):
        raise BackupError(
            f"the backup in {directory} is at Alembic revision {revision}, which this "
            "TremorLab does not know: it was taken by a newer version "
            f"({manifest.tremorlab_version}); restore it with that version or a later one"
        )
    _check_empty(store, manifest)  # a quick refusal, before a verify that takes minutes
    found = verify_backup(directory, progress=progress)
    if found.damage:
        raise DamagedBackupError(
            f"the backup in {directory} is damaged ({len(found.damage)} problem(s), above): "
            "nothing was restored",
            found.damage,
        )
    if found.listed and not accept_listed_problems:
        raise DamagedBackupError(
            f"the backup in {directory} lists {len(found.listed)} problem(s) found when it was "
            "taken (above): give --accept-listed-problems to restore it without those files, "
            "or restore another backup",
            found.listed,
        )
    _check_empty(store, manifest)  # again: written to while the backup was verified?
    created = Created()  # the data directory's files: the modes the server gives its own
    application_name = f"tremorlab restore {os.getpid()}"
    dumping = False
    try:
        n_bytes = _copy_files(store, directory, manifest, created, progress)
        if kind == "sqlite":
            n_bytes += _place_sqlite(store, directory, manifest, created)
        else:
            _check_database_still_empty(store)
            dumping = True
            restore_dump(
                store.engine.url,
                directory / manifest.database.file,
                schema=manifest.database.schema or "public",
                application_name=application_name,
            )
            n_bytes += manifest.database.size_bytes
    except BaseException as err:
        # a pg_restore that failed rolled its one transaction back; one interrupted (Ctrl-C,
        # SIGTERM: it is killed) may have committed first, and its files are then kept
        interrupted = not isinstance(err, Exception)
        if not (dumping and interrupted and _dump_committed(store, application_name)):
            created.remove()
        raise
    return Restored(manifest, len(manifest.files), n_bytes)


def _dump_committed(store: Store, application_name: str) -> bool:
    """After pg_restore was interrupted: whether its transaction committed (its backend gone,
    the schema holds objects now). True where that cannot be told: the files are kept then,
    never a restored database without its files."""
    try:
        with store.engine.connect() as conn:
            deadline = time.monotonic() + 30.0
            while time.monotonic() < deadline:
                running = conn.execute(
                    text("SELECT count(*) FROM pg_stat_activity WHERE application_name = :n"),
                    {"n": application_name},
                ).scalar_one()
                conn.rollback()  # the next query reads pg_stat_activity anew
                if not running:
                    return bool(schema_objects(conn))
                time.sleep(0.1)
    except sqlalchemy.exc.SQLAlchemyError:
        pass
    return True


@contextlib.contextmanager
def _uninterrupted() -> Iterator[None]:
    """SIGINT and SIGTERM held back until the block ends (then delivered): a step that must
    not be cut in two. Main thread only, where Python runs signal handlers."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []

    def note(signum: int, _frame: FrameType | None) -> None:
        got.append(signum)

    previous = {s: signal.signal(s, note) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
        if got:
            signal.raise_signal(got[0])


def _sqlite_path(store: Store) -> Path:
    database = store.engine.url.database
    if not database or database == ":memory:":
        raise BackupError("the database is in memory: there is no file to restore into")
    return Path(database)


def _open_held(path: Path) -> sqlite3.Connection:
    """A read-only connection to the SQLite file ``path`` of an installation held by this
    process (no server writes to it). Without a WAL file beside it, ``immutable``: nothing is
    written beside it either (a read-only connection in WAL mode would leave -wal and -shm)."""
    uri = f"file:{quote(str(path.resolve()))}?mode=ro"
    if not Path(f"{path}-wal").exists():
        uri += "&immutable=1"
    return sqlite3.connect(uri, uri=True)


def _sqlite_objects(path: Path) -> dict[str, int] | None:
    """What the SQLite file ``path`` holds: the number of each type of object in its
    ``sqlite_master`` (table, index, view, trigger); empty where it is missing or empty, or
    None if it is not a SQLite database. Any object at all, whatever its name, is something
    stored (no pattern: ``LIKE 'sqlite_%'`` would take ``_`` for any character)."""
    if not path.exists() and not path.is_symlink():
        return {}
    if path.is_file() and path.stat().st_size == 0 and not Path(f"{path}-wal").exists():
        return {}
    try:
        conn = _open_held(path)
        try:
            rows = conn.execute("SELECT type, count(*) FROM sqlite_master GROUP BY type")
            return {str(kind): int(n) for kind, n in rows.fetchall()}
        finally:
            conn.close()
    except sqlite3.Error:
        return None


_KINDS = (
    "table",
    "foreign table",
    "view",
    "materialized view",
    "sequence",
    "index",
    "trigger",
    "composite type",
    "type",
    "function",
)


def _counted(objects: dict[str, int]) -> str:
    """``12 table(s), 20 index(es)``: SQLite's or PostgreSQL's objects, by kind."""
    order = {kind: i for i, kind in enumerate(_KINDS)}
    return ", ".join(
        f"{n} {'index(es)' if kind == 'index' else f'{kind}(s)'}"
        for kind, n in sorted(objects.items(), key=lambda kv: (order.get(kv[0], 99), kv[0]))
        if n
    )


def _restore_part(target: Path) -> Path:
    """Where the snapshot is copied before it is moved in as ``target``."""
    return target.with_name(f"{target.name}.restore.part")


def _files_in(directory: Path) -> int:
    if not directory.is_dir():
        return 0
    return sum(1 for p in directory.rglob("*") if p.is_file() or p.is_symlink())


def _database_contents(store: Store) -> str | None:
    """What the installation's database holds, as a phrase (``the database ... has 12
    table(s) ...``), or None if it holds nothing."""
    if store.dialect == "sqlite":
        path = _sqlite_path(store)
        objects = _sqlite_objects(path)
        if objects is None:
            return f"{path} is a file that is not a SQLite database"
        if objects:
            return f"the database {path} has {_counted(objects)}{_rows(store)}"
        return None
    where = store.engine.url.render_as_string(hide_password=True)
    with store.engine.connect() as conn:
        schema = conn.execute(text("SELECT current_schema()")).scalar()
        objects = schema_objects(conn)
    if objects:
        return f"the database {where} has {_counted(objects)} in schema {schema}"
    return None


def _check_empty(store: Store, manifest: Manifest) -> None:
    """Refuse an installation that holds anything (one sentence naming what)."""
    there: list[str] = []
    if store.dialect == "sqlite":
        part = _restore_part(_sqlite_path(store))
        if part.exists() or part.is_symlink():
            there.append(
                f"{part} exists (left by a restore that was killed, or another's file: remove "
                "it if nothing needs it)"
            )
    else:
        _check_schema(store, manifest.database.schema or "public")
    held = _database_contents(store)
    if held is not None:
        there.insert(0, held)
    for directory in (store.recordings_dir, store.reports_dir):
        n = _files_in(directory)
        if n:
            there.append(f"{directory} holds {n} file(s)")
    if there:
        raise ConflictError(
            f"the installation is not empty: {'; '.join(there)}; a backup is restored only "
            "into an empty installation (a new TREMORLAB_DATA_DIR and database), so that "
            "nothing already stored is lost"
        )


def _check_schema(store: Store, wanted: str) -> None:
    """Refuse a PostgreSQL database whose search_path does not give the backup's schema,
    saying how to give it (quoted as ``options`` needs it) and, where it is missing, to
    create it."""
    where = store.engine.url.render_as_string(hide_password=True)
    with store.engine.connect() as conn:
        schema = conn.execute(text("SELECT current_schema()")).scalar()
        exists = conn.execute(
            text("SELECT EXISTS (SELECT 1 FROM pg_namespace WHERE nspname = :name)"),
            {"name": wanted},
        ).scalar_one()
    if schema == wanted:
        return
    how = f"a URL ending in {search_path_query(wanted)}"
    if not exists:
        how = f"CREATE SCHEMA {quoted_identifier(wanted)} there first, then {how}"
    elif wanted == "public":
        how += ", or the public schema of a new database"
    raise BackupError(
        f"the backup holds the schema {wanted} but the database {where} uses {schema}: "
        f"restore it where the search_path gives {wanted} ({how})"
    )


def no_schema_hint(manifest: Manifest) -> str:
    """What to do when the target's search_path names no schema that exists (its database
    has no schema to use), for a PostgreSQL backup."""
    wanted = manifest.database.schema or "public"
    return (
        f"the backup holds the schema {wanted}: create it there (CREATE SCHEMA "
        f"{quoted_identifier(wanted)}) and give TREMORLAB_DATABASE_URL a query of "
        f"{search_path_query(wanted)}"
    )


def _check_database_still_empty(store: Store) -> None:
    """Refuse, right before the database is put in place, one written to since it was found
    empty (by a command of another data directory on the same database)."""
    held = _database_contents(store)
    if held is not None:
        raise ConflictError(
            f"the database was written to while the backup was being restored: {held}; "
            "nothing was restored, and what it holds was left as it is"
        )


def _rows(store: Store) -> str:
    """`` (3 patients, 12 recordings)``: what a SQLite file holds, where it says."""
    try:
        conn = _open_held(_sqlite_path(store))
        try:
            counts = []
            for table in ("patients", "recordings"):
                n = conn.execute(f'SELECT count(*) FROM "{table}"').fetchone()[0]
                counts.append(f"{n} {table}")
            return f" ({', '.join(counts)})"
        finally:
            conn.close()
    except sqlite3.Error:
        return ""


def _copy_files(
    store: Store,
    directory: Path,
    manifest: Manifest,
    created: Created,
    progress: Progress | None,
) -> int:
    bases = {"recordings": store.recordings_dir, "reports": store.reports_dir}
    if progress is not None:
        progress.start("restoring files", sum(f.size_bytes for f in manifest.files))
    n_bytes = 0
    for entry in manifest.files:
        area, _, rest = entry.path.partition("/")
        relative = safe_relative(rest)
        if relative is None:  # read_manifest refuses these already
            raise BackupError(f"{entry.path}: not a path inside the {area} directory")
        dst = bases[area] / relative
        size, sha256 = _restore_file(
            directory / entry.path,
            dst,
            created,
            advance=progress.advance if progress else None,
        )
        if sha256 != entry.sha256:
            raise BackupError(
                f"{entry.path} changed while it was being restored (SHA-256 {sha256[:12]}…, "
                f"the manifest says {entry.sha256[:12]}…): nothing was restored"
            )
        n_bytes += size
    if progress is not None:
        progress.finish()
    return n_bytes


def _place_sqlite(store: Store, directory: Path, manifest: Manifest, created: Created) -> int:
    """Move the snapshot in as the installation's database file (found empty before)."""
    target = _sqlite_path(store)
    part = _restore_part(target)
    # a new file: never one that was there (EEXIST), which is not ours to remove
    size, sha256 = _restore_file(directory / manifest.database.file, part, created)
    if sha256 != manifest.database.sha256:
        raise BackupError(
            f"{manifest.database.file} changed while it was being restored: nothing was restored"
        )
    _check_database_still_empty(store)
    try:
        # an empty database's journal files hold nothing; left, SQLite would read them as its
        # own
        for suffix in ("-wal", "-shm", "-journal"):
            Path(f"{target}{suffix}").unlink(missing_ok=True)
        with _uninterrupted():  # moved in and recorded, or neither: a failure removes it
            os.replace(part, target)
            created.add(target)
    except OSError as err:
        raise _cannot_write(Path(err.filename or target), err) from None
    return size


def _cannot_write(path: Path, err: OSError) -> BackupError:
    return BackupError(f"cannot write {path}: {err.strerror or err}: nothing was restored")


def _restore_file(
    src: Path, dst: Path, created: Created, *, advance: Callable[[int], None] | None = None
) -> tuple[int, str]:
    """:func:`stream_file` from the backup (never through a link) into the installation, its
    failures one sentence each (what was copied before is removed by the caller)."""
    try:
        return stream_file(src, dst, advance=advance, created=created, nofollow=True)
    except WriteError as err:  # the installation's disk full, a file there meanwhile
        raise _cannot_write(dst, err) from None
    except OSError as err:  # the backup's file, gone or unreadable since it was verified
        raise BackupError(
            f"cannot read {src}: {err.strerror or err}: nothing was restored"
        ) from None
