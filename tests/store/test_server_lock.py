"""The database taken for one server (``ServerLock``, PostgreSQL's advisory lock): checked,
taken again when its connection is gone, refused when another holds it."""

import time
from pathlib import Path

import pytest
from sqlalchemy import create_engine, event, text

from tests.server import free_port
from tests.store.dbfixtures import (  # noqa: F401  (a fixture)
    lock_holder,
    postgres_schema_url,
)
from tremorlab.config import Settings
from tremorlab.store import open_store
from tremorlab.store.db import DatabaseTakenError, ServerLock, make_engine


def test_an_unreachable_database_is_asked_again_later_not_raised() -> None:
    # the monitor thread asks every few seconds while PostgreSQL restarts
    lock = ServerLock(make_engine(f"postgresql+psycopg://postgres@127.0.0.1:{free_port()}/x"))
    try:
        assert lock.check() is False
        assert lock.retakes == 0
    finally:
        lock.engine.dispose()


def test_the_lock_is_confirmed_taken_again_and_refused_to_another(
    tmp_path: Path,
    postgres_schema_url: str,  # noqa: F811  (the fixture)
) -> None:
    admin = create_engine(postgres_schema_url, isolation_level="AUTOCOMMIT")
    settings = Settings(data_dir=tmp_path)
    try:
        with open_store(settings, url=postgres_schema_url, hold=True) as store:
            lock = store.server_lock
            assert lock is not None and lock.schema.startswith("tl_test_")
            assert lock.check() is True and lock.retakes == 0
            with admin.connect() as conn:
                pid = lock_holder(conn)
                assert pid is not None
                conn.execute(text("SELECT pg_terminate_backend(:p, 5000)"), {"p": pid})
            assert lock.check() is True and lock.retakes == 1  # a new connection holds it
            with pytest.raises(DatabaseTakenError, match="another TremorLab server is running"):
                ServerLock(store.engine).take()  # a second server
        assert lock.check() is False  # released with the store
        # released: another may take it now (once PostgreSQL has ended the closed connection's
        # backend, a moment after the close)
        other = ServerLock(admin)
        deadline = time.monotonic() + 10
        while True:
            try:
                other.take()
                break
            except DatabaseTakenError:
                assert time.monotonic() < deadline, "the lock was not released"
                time.sleep(0.05)
        other.release()
    finally:
        admin.dispose()


def test_its_own_old_backend_still_holding_the_lock_is_ended_not_taken_for_another(
    tmp_path: Path,
    postgres_schema_url: str,  # noqa: F811  (the fixture)
) -> None:
    # after a cut network path the client side of the lock's connection is gone while its
    # backend still holds the lock (until PostgreSQL's own keepalives give up, hours by
    # default); before, the retake found the lock held and took this server's own old
    # backend for another server's: it stopped every stimulation and exited
    with open_store(Settings(data_dir=tmp_path), url=postgres_schema_url, hold=True) as store:
        lock = store.server_lock
        assert lock is not None
        stale = lock._conn  # the client side forgotten, the backend left holding the lock
        lock._conn = None
        assert stale is not None
        try:
            assert lock.check() is False  # the old backend ended, the lock not yet free
            deadline = time.monotonic() + 10
            while not lock.check():
                assert time.monotonic() < deadline, "the lock was not taken again"
                time.sleep(0.05)
            assert lock.retakes == 1
        finally:
            stale.invalidate()


def test_a_holder_gone_between_the_take_and_the_holders_query_leaves_the_lock_to_take(
    postgres_schema_url: str,  # noqa: F811  (the fixture)
) -> None:
    # The lock was held when the take tried it, and its holder ended before the query that
    # names the holder (an old backend being ended, as in the test above): no holder was found,
    # and the take raised "another TremorLab server is running" for a lock that was free.
    first = ServerLock(make_engine(postgres_schema_url))
    second = ServerLock(make_engine(postgres_schema_url))
    try:
        first.take()
        holder_conn = first._conn
        assert holder_conn is not None
        released = []

        def release_first(_conn, _cursor, statement, *_args) -> None:  # type: ignore[no-untyped-def]
            if "FROM pg_locks l LEFT JOIN" in statement and not released:
                released.append(True)
                holder_conn.execute(text("SELECT pg_advisory_unlock_all()"))  # it lets go

        event.listen(second.engine, "before_cursor_execute", release_first)
        second.take()  # found held, then free: taken
        assert released and second.check() is True
    finally:
        for lock in (first, second):
            lock.release()
            lock.engine.dispose()
