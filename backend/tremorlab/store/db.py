"""The database connection: engine, sessions and the start-up migration.

SQLite (the default, ``<data_dir>/tremorlab.db``) runs in WAL mode with foreign keys enforced and
a busy timeout, so readers never wait for the writer; PostgreSQL is reached through psycopg 3,
its pooled connections checked before use (a restarted server is reconnected to by itself).
Engines hide SQL parameters from error messages and logs: they hold patient fields and hashes.
"""

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC
from pathlib import Path
from typing import Any

import sqlalchemy.exc
from sqlalchemy import Connection, Engine, create_engine, event, text
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session

from tremorlab.config import Settings
from tremorlab.errors import ConfigError

__all__ = ["Store", "make_engine", "open_store"]

SQLITE_BUSY_TIMEOUT_MS = 10_000


def _sqlite_pragmas(dbapi_connection: Any, _record: Any) -> None:
    cursor = dbapi_connection.cursor()
    try:
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
    finally:
        cursor.close()


def make_engine(url: str) -> Engine:
    """An engine for ``url`` (``sqlite:///path`` or ``postgresql+psycopg://...``).

    Raises
    ------
    ConfigError
        An unsupported database or a SQLite file whose directory cannot be created.
    """
    parsed = make_url(url)
    if parsed.get_backend_name() == "sqlite":
        if parsed.database and parsed.database != ":memory:":
            try:
                Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)
            except OSError as err:
                raise ConfigError(
                    f"cannot create the directory of the database {parsed.database}: "
                    f"{err.strerror or err}"
                ) from None
        engine = create_engine(
            parsed, connect_args={"check_same_thread": False}, hide_parameters=True
        )
        event.listen(engine, "connect", _sqlite_pragmas)
        return engine
    if parsed.get_backend_name() == "postgresql":
        return create_engine(
            parsed,
            pool_pre_ping=True,
            pool_size=10,
            max_overflow=10,
            hide_parameters=True,
            # TCP keepalives (libpq's): a connection idle for long, as the server's lock
            # connection is, is not dropped unseen by a firewall's idle timeout
            connect_args={
                "keepalives": 1,
                "keepalives_idle": 60,
                "keepalives_interval": 10,
                "keepalives_count": 3,
            },
        )
    raise ConfigError(
        f"unsupported database '{parsed.get_backend_name()}': expected sqlite or postgresql"
    )


@dataclass(frozen=True)
class Store:
    """The database and the data directories, shared by every request of a process.

    Attributes
    ----------
    engine : Engine
    recordings_dir : Path
        ``<data_dir>/recordings``: the recording files (paths in the database are relative).
    reports_dir : Path
        ``<data_dir>/reports``: rendered HTML and PDF reports.
    max_recording_bytes : int
        The upload size limit, bytes.
    """

    engine: Engine
    recordings_dir: Path
    reports_dir: Path
    max_recording_bytes: int

    def session(self) -> Session:
        """A new unit of work (use as a context manager; commit explicitly)."""
        return Session(self.engine, expire_on_commit=False)

    @property
    def dialect(self) -> str:
        """``sqlite`` or ``postgresql``."""
        return self.engine.dialect.name

    def close(self) -> None:
        self.engine.dispose()


# the first key of the server's advisory lock ("tl"); the second is the schema's hash
_SERVER_LOCK_KEY = 0x746C


def _hold_for_server(engine: Engine) -> Connection | None:
    """On PostgreSQL, take the database (its current schema) for this server: a session-level
    advisory lock on a connection of its own, held as long as that connection (the caller
    keeps it open for the server's life; a process that ends, however, ends it). None on
    SQLite, whose default file lies in the data directory that the server's own lock holds.

    A second server on the same database would take the first's live sessions for a dead
    server's (it marks every live session interrupted at start), as on one data directory.

    Raises
    ------
    ConfigError
        Another connection holds the lock: one sentence, saying whose where PostgreSQL says.
    """
    if engine.dialect.name != "postgresql":
        return None
    conn = engine.connect()
    try:
        key = {"k": _SERVER_LOCK_KEY}
        schema, got = conn.execute(
            text("SELECT current_schema(), pg_try_advisory_lock(:k, hashtext(current_schema()))"),
            key,
        ).one()
        if schema is None:  # no lock taken (its key would be NULL): the migrations would fail
            raise ConfigError(
                f"the database {engine.url.render_as_string(hide_password=True)} has no "
                "schema to use: the search_path names none that exists"
            )
        if got:
            conn.commit()  # the lock is the connection's, not the transaction's
            return conn
        holder = conn.execute(
            text(
                "SELECT host(a.client_addr), a.backend_start "
                "FROM pg_locks l JOIN pg_stat_activity a ON a.pid = l.pid "
                "WHERE l.locktype = 'advisory' AND l.granted AND l.objsubid = 2 "
                "AND l.classid = :k "
                "AND l.objid::bigint = (hashtext(current_schema())::bigint & 4294967295) "
                "AND l.database = (SELECT oid FROM pg_database WHERE datname = current_database())"
            ),
            key,
        ).first()
    except BaseException:
        conn.close()
        raise
    conn.close()
    where = engine.url.render_as_string(hide_password=True)
    if holder is not None:  # its address and start: NULL to a role that may not see them
        addr, since = holder
        whose = f" (schema {schema}"
        if since is not None:
            whose += (
                f"; its connection from {addr or 'a local socket'}, opened "
                f"{since.astimezone(UTC):%Y-%m-%d %H:%M:%S} UTC"
            )
        whose += ")"
    else:
        whose = f" (schema {schema})"
    raise ConfigError(
        f"another TremorLab server is running on the database {where}{whose}: stop it first, "
        "or give this one a database of its own"
    )


@contextmanager
def open_store(
    settings: Settings, *, url: str | None = None, migrate: bool = True, hold: bool = False
) -> Iterator[Store]:
    """Connect to the database of ``settings``, bring its schema up to date, yield the store.

    Parameters
    ----------
    settings : Settings
    url : str, optional
        Override the database URL (tests pass a fresh PostgreSQL schema here).
    migrate : bool
        Apply the Alembic migrations first (``upgrade head``), as every start-up does.
    hold : bool
        Take the database for this process first, before the migrations
        (:func:`_hold_for_server`: ``tremorlab serve`` does); released when the store closes.

    Raises
    ------
    ConfigError
        The database is unreachable, or (``hold``) another server holds it.
    """
    from tremorlab.store.migrate import upgrade

    engine = make_engine(url or settings.resolved_database_url)
    store = Store(
        engine=engine,
        recordings_dir=settings.recordings_dir,
        reports_dir=settings.reports_dir,
        max_recording_bytes=settings.max_recording_bytes,
    )
    held: Connection | None = None
    try:
        for directory in (store.recordings_dir, store.reports_dir):
            try:
                directory.mkdir(parents=True, exist_ok=True)
            except OSError as err:
                raise ConfigError(
                    f"cannot create the data directory {directory}: {err.strerror or err}"
                ) from None
        try:
            if hold:
                held = _hold_for_server(engine)
            if migrate:
                upgrade(engine)
        except sqlalchemy.exc.OperationalError as err:  # unreachable, refused, no such database
            where = engine.url.render_as_string(hide_password=True)
            cause = str(err.orig or err).strip().splitlines()[0]
            raise ConfigError(f"cannot reach the database {where}: {cause}") from None
        yield store
    finally:
        if held is not None:  # its connection closed, not pooled: the lock goes with it
            held.invalidate()
            held.close()
        store.close()
