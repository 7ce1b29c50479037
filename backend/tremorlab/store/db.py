"""The database connection: engine, sessions and the start-up migration.

SQLite (the default, ``<data_dir>/tremorlab.db``) runs in WAL mode with foreign keys enforced and
a busy timeout, so readers never wait for the writer; PostgreSQL is reached through psycopg 3,
its pooled connections checked before use (a restarted server is reconnected to by itself).
Engines hide SQL parameters from error messages and logs: they hold patient fields and hashes.
"""

import contextlib
import dataclasses
import logging
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC
from pathlib import Path
from typing import IO, Any

import sqlalchemy.exc
from sqlalchemy import Connection, Engine, create_engine, event, text
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session

from tremorlab.config import Settings
from tremorlab.errors import ConfigError, first_line

__all__ = [
    "DATABASE_ERRORS",
    "POOL_CONNECTIONS",
    "RESTORE_LOCK",
    "STOP_POOL_CONNECTIONS",
    "DatabaseTakenError",
    "NoInstallationError",
    "NoSchemaError",
    "RestoreRunningError",
    "ServerLock",
    "Store",
    "make_engine",
    "open_store",
    "share_data_dir",
]

log = logging.getLogger(__name__)

SQLITE_BUSY_TIMEOUT_MS = 10_000
DATABASE_ERRORS: tuple[type[Exception], ...] = (
    sqlalchemy.exc.OperationalError,  # refused or lost, the server shutting down, SQLite locked
    sqlalchemy.exc.InterfaceError,  # a connection already closed
    sqlalchemy.exc.TimeoutError,  # no pooled connection came free in time
)
"""Errors that mean "the database cannot be used now" (the API's 503, the CLI's one sentence),
not a bug of the caller."""
RESTORE_LOCK = ".restore.lock"
"""``<data_dir>/.restore.lock``: held shared by every open store, exclusively by a restore."""


def _unicode_lower(value: Any) -> Any:
    return value.lower() if isinstance(value, str) else value


def _sqlite_pragmas(dbapi_connection: Any, _record: Any) -> None:
    # SQLite's own lower() folds ASCII only: a search ignoring case (a diagnosis "État
    # parkinsonien" found by "état") differed from PostgreSQL's
    dbapi_connection.create_function("lower", 1, _unicode_lower, deterministic=True)
    cursor = dbapi_connection.cursor()
    try:
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
    finally:
        cursor.close()


POOL_CONNECTIONS = 48
"""The most connections an engine of the server's opens (5 kept, the rest on demand): at least
the requests it serves at once (``tremorlab.api.limits.REQUEST_LIMIT``) and the WebSocket
sign-in checks beside them, so that no request waits for a connection. With SQLAlchemy's 15
(SQLite) a hundred requests at once each held one across a worker-thread hop and stalled for
the pool's 30 s timeout."""

STOP_POOL_CONNECTIONS = 4
"""The connections of the stops' own engine (:attr:`Store.stop_engine`): one per stop
credential thread (``tremorlab.api.stopauth``), so that checking a stop's credential never
waits for the connections every other request shares."""


def _sqlite_file(database: str | None) -> str | None:
    """A SQLite URL's database file; None for an in-memory database."""
    return None if database in (None, "", ":memory:") else database


def make_engine(url: str, *, connections: int = POOL_CONNECTIONS) -> Engine:
    """An engine for ``url`` (``sqlite:///path`` or ``postgresql+psycopg://...``) that opens at
    most ``connections``.

    Raises
    ------
    ConfigError
        A URL that does not parse, an unsupported database or a SQLite file whose directory
        cannot be created.
    """
    try:
        parsed = make_url(url)
    except (ValueError, sqlalchemy.exc.ArgumentError):  # their text would quote the password
        raise ConfigError(
            "TREMORLAB_DATABASE_URL is not a database URL: expected "
            "postgresql://user:password@host:5432/db or sqlite:////path/to/file.db"
        ) from None
    if parsed.get_backend_name() == "sqlite":
        file = _sqlite_file(parsed.database)
        if file is not None:
            try:
                Path(file).parent.mkdir(parents=True, exist_ok=True)
            except OSError as err:
                raise ConfigError(
                    f"cannot create the directory of the database {parsed.database}: "
                    f"{err.strerror or err}"
                ) from None
        kept = min(5, connections)
        sized: dict[str, Any] = (  # (an in-memory database has a pool of its own kind)
            {}
            if _sqlite_file(parsed.database) is None
            else {"pool_size": kept, "max_overflow": connections - kept}
        )
        engine = create_engine(
            parsed, connect_args={"check_same_thread": False}, hide_parameters=True, **sized
        )
        event.listen(engine, "connect", _sqlite_pragmas)
        return engine
    if parsed.get_backend_name() == "postgresql":
        kept = min(5, connections)
        return create_engine(
            parsed,
            pool_pre_ping=True,
            pool_size=kept,
            max_overflow=connections - kept,
            hide_parameters=True,
            # TCP keepalives (libpq's): a connection idle for long, as the server's lock
            # connection is, is not dropped unseen by a firewall's idle timeout
            connect_args={
                "connect_timeout": 10,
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
    server_lock : ServerLock or None
        The database taken for this server (``open_store(hold=True)`` on PostgreSQL).
    """

    engine: Engine
    recordings_dir: Path
    reports_dir: Path
    max_recording_bytes: int
    server_lock: "ServerLock | None" = None
    stop_engine: Engine | None = None

    def session(self) -> Session:
        """A new unit of work (use as a context manager; commit explicitly)."""
        return Session(self.engine, expire_on_commit=False)

    def stop_session(self) -> Session:
        """A unit of work on the stops' own connections (:data:`STOP_POOL_CONNECTIONS`), for
        checking a stop's credential; the shared ones where the store has none."""
        return Session(self.stop_engine or self.engine, expire_on_commit=False)

    @property
    def dialect(self) -> str:
        """``sqlite`` or ``postgresql``."""
        return self.engine.dialect.name

    def close(self) -> None:
        self.engine.dispose()
        if self.stop_engine is not None:
            self.stop_engine.dispose()


# the first key of the server's advisory lock ("tl"); the second is the schema's hash
_SERVER_LOCK_KEY = 0x746C
# the schema: current_schema() at the first take, the same name at every later one
_TAKE = (
    "SELECT current_schema(), pg_backend_pid(), "
    "(SELECT backend_start FROM pg_stat_activity WHERE pid = pg_backend_pid()), "
    "pg_try_advisory_lock(:k, hashtext(coalesce(:schema, current_schema())))"
)
# true while this connection's session holds the lock (a session cannot lose a lock it holds
# while it lives; this reads it from pg_locks rather than trusting that a ping says so)
_STILL_HELD = (
    "SELECT EXISTS (SELECT 1 FROM pg_locks WHERE pid = pg_backend_pid() "
    "AND locktype = 'advisory' AND granted AND objsubid = 2 AND classid = :k "
    "AND objid::bigint = (hashtext(:schema)::bigint & 4294967295))"
)
_HOLDER = (
    "SELECT l.pid, host(a.client_addr), a.backend_start "
    "FROM pg_locks l LEFT JOIN pg_stat_activity a ON a.pid = l.pid "
    "WHERE l.locktype = 'advisory' AND l.granted AND l.objsubid = 2 "
    "AND l.classid = :k "
    "AND l.objid::bigint = (hashtext(:schema)::bigint & 4294967295) "
    "AND l.database = (SELECT oid FROM pg_database WHERE datname = current_database())"
)


class DatabaseTakenError(ConfigError):
    """Another TremorLab server holds the database (schema): the sentence says whose;
    ``holder`` is its PostgreSQL backend, (process id, start), where PostgreSQL says (else
    None; the start None where the role may not see it)."""

    def __init__(self, message: str, holder: "tuple[int, Any] | None" = None) -> None:
        super().__init__(message)
        self.holder = holder

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (str(self), self.holder))


class ServerLock:
    """The database (its current schema) taken for one server, on PostgreSQL: a session-level
    advisory lock on a connection of its own, held as long as that connection (the server
    keeps it for its life; a process that ends, however it ends, ends it).

    A second server on the same database would take the first's live sessions for a dead
    server's (it marks every live session interrupted at start), as on one data directory.

    The lock goes with its connection: a PostgreSQL restart, an ``idle_session_timeout``, a
    ``pg_terminate_backend`` or a cut network path ends it. :meth:`check` (the server calls it
    every ``TREMORLAB_DATABASE_LOCK_CHECK_S``) finds that and takes the lock again on a new
    connection; if another server took it meanwhile, it raises :class:`DatabaseTakenError`.
    Where the holder is this lock's own old connection (PostgreSQL has not ended its backend
    yet, or, after a cut network path, will not until its own keepalives give up), that
    backend is ended and the lock taken at a later check. Its query also keeps the connection
    from ever being idle for long.
    """

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self.schema = ""
        self.retakes = 0  # how often the lock was lost and taken again
        self._conn: Connection | None = None
        # the PostgreSQL backend of the lock's connection: (process id, start)
        self._backend: tuple[int, Any] | None = None
        self._lock = threading.Lock()  # check (the monitor) against release (the server's end)
        self._released = False

    def take(self) -> None:
        """Take the lock on a new connection.

        Raises
        ------
        ConfigError
            The search_path names no schema.
        DatabaseTakenError
            Another connection holds the lock: one sentence, saying whose where PostgreSQL
            says.
        sqlalchemy.exc.OperationalError
            The database is unreachable.
        """
        conn = self.engine.connect()
        try:
            key = {"k": _SERVER_LOCK_KEY, "schema": self.schema or None}
            # twice at most: a holder that ends between the two queries (an old backend being
            # ended, check()) leaves no holder to name, and the lock free to take
            for _attempt in range(2):
                schema, backend_pid, backend_start, got = conn.execute(text(_TAKE), key).one()
                schema = self.schema or schema
                if schema is None:  # no lock taken (its key would be NULL): migrations would fail
                    raise NoSchemaError(_no_schema_sentence(self.engine))
                if got:
                    conn.commit()  # the lock is the connection's, not the transaction's
                    self._conn, self.schema = conn, schema
                    self._backend = (int(backend_pid), backend_start)
                    return
                holder = conn.execute(text(_HOLDER), {**key, "schema": schema}).first()
                if holder is not None:
                    break
                conn.rollback()
        except BaseException:
            _discard(conn)
            raise
        _discard(conn)
        raise DatabaseTakenError(
            self._taken_sentence(schema, holder),
            None if holder is None else (int(holder[0]), holder[2]),
        )

    def _taken_sentence(self, schema: str, holder: Any) -> str:
        where = self.engine.url.render_as_string(hide_password=True)
        whose = f" (schema {schema}"
        if holder is not None:  # its address and start: NULL to a role that may not see them
            _pid, addr, since = holder
            if since is not None:
                whose += (
                    f"; its connection from {addr or 'a local socket'}, opened "
                    f"{since.astimezone(UTC):%Y-%m-%d %H:%M:%S} UTC"
                )
        whose += ")"
        return (
            f"another TremorLab server is running on the database {where}{whose}: stop it "
            "first, or give this one a database of its own"
        )

    def check(self) -> bool:
        """Whether the lock is held now: confirmed on its connection, or, where that connection
        is gone, taken again on a new one (True; ``retakes`` counts these). False while the
        database cannot be reached or the old connection's backend still holds the lock (the
        caller asks again later), and after :meth:`release`.

        Raises
        ------
        DatabaseTakenError
            The lock was lost and another server has taken it.
        """
        with self._lock:
            if self._released:
                return False
            conn = self._conn
            if conn is not None:
                try:
                    held = bool(
                        conn.execute(
                            text(_STILL_HELD), {"k": _SERVER_LOCK_KEY, "schema": self.schema}
                        ).scalar_one()
                    )
                    conn.commit()
                    if held:
                        return True
                except sqlalchemy.exc.SQLAlchemyError:
                    pass  # the connection is gone, and its lock with it
                _discard(conn)
                self._conn = None
                log.warning("the database lock's connection was lost; taking the lock again")
            old = self._backend
            try:
                self.take()
            except sqlalchemy.exc.DBAPIError as err:
                log.warning("the database lock cannot be taken again yet: %s", first_line(err))
                return False
            except DatabaseTakenError as err:
                if not _same_backend(old, err.holder):
                    raise
                assert old is not None
                self._end_backend(old[0])
                return False
            self.retakes += 1
            log.warning("the database lock was taken again (schema %s)", self.schema)
            return True

    def _end_backend(self, pid: int) -> None:
        """End this lock's own old backend, which still holds the lock (its client side gone)."""
        log.warning("the database lock is still held by its old connection's backend %d", pid)
        try:
            with self.engine.connect() as conn:
                conn.execute(text("SELECT pg_terminate_backend(:p)"), {"p": pid})
                conn.commit()
        except sqlalchemy.exc.DBAPIError as err:  # not permitted, or unreachable again
            log.warning("ending that backend failed: %s", first_line(err))

    def release(self) -> None:
        """Close the lock's connection (not to the pool: the lock goes with it). Waits at most
        5 s for a check in progress (a database that stopped answering): after that the lock's
        connection is left to the process's end, which closes it."""
        got = self._lock.acquire(timeout=5.0)
        try:
            self._released = True
            if got and self._conn is not None:
                _discard(self._conn)
                self._conn = None
        finally:
            if got:
                self._lock.release()


def _same_backend(a: "tuple[int, Any] | None", b: "tuple[int, Any] | None") -> bool:
    """Whether two (pid, start) name one PostgreSQL backend (by pid alone where a start is
    not known)."""
    if a is None or b is None or a[0] != b[0]:
        return False
    return a[1] is None or b[1] is None or a[1] == b[1]


def _refuse_older(engine: Engine) -> None:
    """Refuse a database at an older migration than this TremorLab's newest (see open_store's
    ``migrate_older``); an empty one, or one at the newest, passes."""
    from tremorlab.store.migrate import current_revision, head_revision, known_revision

    at, head = current_revision(engine), head_revision()
    if at is None or at == head or not known_revision(at):  # (a newer one: upgrade says so)
        return
    raise ConfigError(
        f"the database is at migration {at}, older than this TremorLab's {head}: start this "
        "version's server (tremorlab serve), which brings it up to date, then run the command "
        "again (changed here, a server of the older version still running on it would break)"
    )


def _check_writable(engine: Engine) -> None:
    """Refuse a SQLite database the server could read but not write (a file whose owner or mode
    changed in a copy or restore; a read-only mount): it started healthy, then answered every
    write 503 'try again in a few seconds' for ever, with no reason in its log.

    Raises
    ------
    ConfigError
        One sentence naming the file.
    """
    try:
        with engine.connect() as connection:
            # a write that changes nothing (pysqlite opens the transaction); never committed
            connection.exec_driver_sql("UPDATE alembic_version SET version_num = version_num")
            connection.rollback()
    except sqlalchemy.exc.OperationalError as err:
        name = getattr(err.orig, "sqlite_errorname", "")
        if name.startswith(("SQLITE_READONLY", "SQLITE_CANTOPEN", "SQLITE_IOERR", "SQLITE_FULL")):
            raise ConfigError(
                f"the database {engine.url.database} can be read but not written "
                f"({first_line(err)}): check that the server's user owns it and its "
                "directory and may write them, and that the disk has room"
            ) from None
        raise


def _hold_sqlite_file(engine: Engine) -> IO[str] | None:
    """Take a SQLite database file for this server: an exclusive ``flock`` on
    ``<file>.server.lock`` beside it, held until the returned file is closed (or the process
    ends, whatever ends it). None for an in-memory database. The default file lies in the data
    directory, which the server holds already; a file named by TREMORLAB_DATABASE_URL may be
    shared by servers of different data directories, and this refuses the second.

    Raises
    ------
    ConfigError
        The lock file cannot be opened.
    DatabaseTakenError
        Another process holds it: one sentence with its pid.
    """
    from tremorlab.locks import hold_lock_file

    database = engine.url.database
    if not database or database == ":memory:":
        return None
    path = Path(f"{database}.server.lock")
    try:
        f, holder = hold_lock_file(path)
    except OSError as err:
        raise ConfigError(
            f"cannot open the database's lock file {path}: {err.strerror or err}"
        ) from None
    if f is None:
        raise DatabaseTakenError(
            f"another TremorLab server (pid {holder}) is running on the database {database}: "
            "stop it first, or give this one a database of its own"
        )
    return f


class RestoreRunningError(ConfigError):
    """A restore is running into the data directory: no store of it is opened meanwhile."""


def share_data_dir(data_dir: Path) -> IO[str] | None:
    """Hold the data directory's restore lock shared, for as long as the returned file stays
    open (None where there is no lock file and none can be made: nobody holds it then).

    Raises
    ------
    RestoreRunningError
        A restore holds it (``tremorlab restore``): one sentence.
    ConfigError
        The lock file cannot be opened.
    """
    from tremorlab.locks import share_lock_file

    path = data_dir / RESTORE_LOCK
    try:
        f, holder = share_lock_file(path)
    except OSError as err:
        raise ConfigError(
            f"cannot open the data directory's lock file {path}: {err.strerror or err}"
        ) from None
    if f is None and holder:
        raise RestoreRunningError(
            f"a restore is running into {data_dir} (pid {holder}): wait for it to end"
        )
    return f


def _discard(conn: Connection) -> None:
    """Close ``conn`` for good: invalidated, so the pool does not keep it (nor a lock on it)."""
    with contextlib.suppress(Exception):
        conn.invalidate()
    with contextlib.suppress(Exception):
        conn.close()


class NoSchemaError(ConfigError):
    """The PostgreSQL search_path names no schema that exists."""


_INVALID_SCHEMA_NAME = "3F000"  # PostgreSQL's SQLSTATE: "no schema has been selected"


class NoInstallationError(ConfigError):
    """No TremorLab installation where the settings point (see open_store's ``existing``)."""


def _no_installation(where: str) -> NoInstallationError:
    return NoInstallationError(
        f"there is no TremorLab installation at {where}: nothing was created. Check "
        "TREMORLAB_DATA_DIR (or TREMORLAB_DATABASE_URL); an installation begins with "
        "'tremorlab users create' or 'tremorlab serve'"
    )


def _refuse_missing_file(url: str) -> None:
    """A SQLite database file that does not exist or is empty (checked before the engine
    makes it, or its first connection writes its header)."""
    try:
        parsed = make_url(url)
    except (ValueError, sqlalchemy.exc.ArgumentError):
        return  # make_engine says what is wrong
    name = _sqlite_file(parsed.database)
    if parsed.get_backend_name() == "sqlite" and name is not None:
        path = Path(name)
        if not path.is_file() or path.stat().st_size == 0:
            raise _no_installation(name)


@contextmanager
def _said_database_errors(engine: Engine) -> Iterator[None]:
    """A database that cannot be used, said in one sentence (:class:`ConfigError`)."""
    try:
        yield
    except sqlalchemy.exc.DBAPIError as err:
        where = engine.url.render_as_string(hide_password=True)
        if getattr(err.orig, "sqlstate", None) == _INVALID_SCHEMA_NAME:  # the migrations'
            raise NoSchemaError(_no_schema_sentence(engine)) from None
        # unreachable, refused, no such database; an option libpq does not know (raised
        # as a ProgrammingError at connect, so no statement)
        if isinstance(err, sqlalchemy.exc.OperationalError) or err.statement is None:
            raise ConfigError(f"cannot reach the database {where}: {first_line(err)}") from None
        raise


def _refuse_missing_schema(engine: Engine) -> None:
    """A database without TremorLab's migrations table (an empty file, a new PostgreSQL
    database); on PostgreSQL a search_path that names no schema, as the migrations say it."""
    from tremorlab.store.migrate import current_revision

    if engine.dialect.name == "postgresql":
        with engine.connect() as connection:
            if connection.exec_driver_sql("SELECT current_schema()").scalar() is None:
                raise NoSchemaError(_no_schema_sentence(engine))
    if current_revision(engine) is None:
        where = engine.url.database if engine.dialect.name == "sqlite" else None
        raise _no_installation(where or engine.url.render_as_string(hide_password=True))


def _no_schema_sentence(engine: Engine) -> str:
    return (
        f"the database {engine.url.render_as_string(hide_password=True)} has no schema to "
        "use: the search_path names none that exists"
    )


@contextmanager
def open_store(
    settings: Settings,
    *,
    url: str | None = None,
    migrate: bool = True,
    hold: bool = False,
    restoring: bool = False,
    migrate_older: bool = True,
    existing: bool = False,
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
        Take the database for this process first, before the migrations (``tremorlab serve``
        does); released when the store closes. On PostgreSQL a :class:`ServerLock`
        (``store.server_lock``; the server checks it while it runs), on SQLite a lock file
        beside the database file.
    migrate_older : bool
        With ``migrate``, also migrate a database made by an older TremorLab (an empty one is
        always set up). Without, such a database is refused in one sentence: the commands
        beside a server (``tremorlab users``, ``tokens``) must not change the schema under a
        server of the older version still running on it; ``serve`` migrates.
    restoring : bool
        The caller holds the data directory's restore lock exclusively (``tremorlab restore``);
        every other store holds it shared (``<data_dir>/.restore.lock``, a non-blocking
        ``flock``: no wait, and none while no restore runs), so that a restore never starts
        beside an open store, nor a store opens during a restore.
    existing : bool
        The installation must exist (a database TremorLab has set up): else a
        :class:`NoInstallationError`, and nothing created, no directory nor file. For the
        commands that only read or change what is there (``users list``, ``tokens``,
        ``reports refresh``): a mistyped ``TREMORLAB_DATA_DIR`` made an empty installation
        and listed nothing, as if it had no users.

    Raises
    ------
    ConfigError
        The database is unreachable, or (``hold``) another server holds it;
        :class:`RestoreRunningError`: a restore is running into the data directory.
    """
    from tremorlab.store.migrate import upgrade

    resolved = url or settings.resolved_database_url
    if existing:
        _refuse_missing_file(resolved)
    engine = make_engine(resolved)
    store = Store(
        engine=engine,
        recordings_dir=settings.recordings_dir,
        reports_dir=settings.reports_dir,
        max_recording_bytes=settings.max_recording_bytes,
        # (an in-memory SQLite database is one per engine: the stops' would be another, empty)
        stop_engine=None
        if engine.dialect.name == "sqlite" and _sqlite_file(engine.url.database) is None
        else make_engine(resolved, connections=STOP_POOL_CONNECTIONS),
    )
    lock: ServerLock | None = None
    held_file: IO[str] | None = None
    shared_file: IO[str] | None = None
    try:
        if existing:
            with _said_database_errors(engine):
                _refuse_missing_schema(engine)
        for directory in (store.recordings_dir, store.reports_dir):
            try:
                directory.mkdir(parents=True, exist_ok=True)
            except OSError as err:
                raise ConfigError(
                    f"cannot create the data directory {directory}: {err.strerror or err}"
                ) from None
        if not restoring:
            shared_file = share_data_dir(settings.data_dir)
        with _said_database_errors(engine):
            if hold and engine.dialect.name == "postgresql":
                lock = ServerLock(engine)
                lock.take()
                store = dataclasses.replace(store, server_lock=lock)
            elif hold:
                held_file = _hold_sqlite_file(engine)
            if migrate and not migrate_older:
                _refuse_older(engine)
            if migrate:
                upgrade(engine)
            if hold and migrate and engine.dialect.name == "sqlite":  # (a restore's is empty)
                _check_writable(engine)
        yield store
    finally:
        if lock is not None:
            lock.release()
        if held_file is not None:
            held_file.close()  # the flock with it
        store.close()
        if shared_file is not None:
            shared_file.close()
