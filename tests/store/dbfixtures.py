"""Database fixtures shared by tests/store and tests/api (imported into their conftest).

``store_url`` runs each test that uses it on SQLite and, when ``TREMORLAB_TEST_POSTGRES_URL`` is
set (CI sets it), on the real PostgreSQL server too: a fresh schema per test session, dropped at
the end. Tests get a clean database (every row deleted, the recordings emptied) but the schema
is migrated once per backend.
"""

import os
import secrets
import shutil
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import quote

import pytest
from argon2 import PasswordHasher
from sqlalchemy import Connection, create_engine, delete, text
from sqlalchemy.orm import Session

from tremorlab.config import Settings
from tremorlab.store import Store, credentials, open_store
from tremorlab.store.models import Base

POSTGRES_ENV = "TREMORLAB_TEST_POSTGRES_URL"
BACKENDS = ("sqlite", "postgres")


def postgres_url() -> str | None:
    return os.environ.get(POSTGRES_ENV) or None


@pytest.fixture(scope="session", autouse=True)
def _cheap_password_hashing() -> Iterator[None]:
    """argon2 with its cheapest parameters: the tests hash hundreds of passwords."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(
            credentials, "_hasher", PasswordHasher(time_cost=1, memory_cost=8, parallelism=1)
        )
        yield


def _with_search_path(url: str, schema: str) -> str:
    sep = "&" if "?" in url else "?"
    return f"{url}{sep}options={quote(f'-csearch_path={schema}')}"


@pytest.fixture(scope="session")
def postgres_schema_url() -> Iterator[str]:
    """A fresh PostgreSQL schema for this test session (dropped afterwards)."""
    url = postgres_url()
    if url is None:
        pytest.skip(f"{POSTGRES_ENV} is not set: PostgreSQL tests skipped")
    schema = f"tl_test_{os.getpid()}_{secrets.token_hex(4)}"
    admin = create_engine(url, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    try:
        yield _with_search_path(url, schema)
    finally:
        with admin.connect() as conn:
            conn.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()


def open_test_store(backend: str, data_dir: Path, request: pytest.FixtureRequest) -> Store:
    url = None
    if backend == "postgres":
        url = request.getfixturevalue("postgres_schema_url")
    settings = Settings(data_dir=data_dir)
    cm = open_store(settings, url=url)
    store = cm.__enter__()
    request.addfinalizer(lambda: cm.__exit__(None, None, None))
    return store


@pytest.fixture(scope="session", params=BACKENDS)
def backend_store(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Store:
    """A migrated store per backend (SQLite file; PostgreSQL schema when configured)."""
    return open_test_store(request.param, tmp_path_factory.mktemp(request.param), request)


def wipe(store: Store) -> None:
    """Delete every row and every stored file (the schema stays)."""
    with Session(store.engine) as db:
        for table in reversed(Base.metadata.sorted_tables):
            db.execute(delete(table))
        db.commit()
    for directory in (store.recordings_dir, store.reports_dir):
        shutil.rmtree(directory, ignore_errors=True)
        directory.mkdir(parents=True)


@pytest.fixture
def store(backend_store: Store) -> Iterator[Store]:
    """A clean store for one test, on each backend."""
    wipe(backend_store)
    yield backend_store


@pytest.fixture
def db(store: Store) -> Iterator[Session]:
    with store.session() as session:
        yield session


# the server's advisory lock on the connection's schema, as pg_locks shows it
# (tremorlab.store.db.ServerLock: keys 0x746C and the schema's hash)
_LOCK_HOLDER = text(
    "SELECT pid FROM pg_locks WHERE locktype = 'advisory' AND granted AND objsubid = 2 "
    "AND classid = 29804 AND objid::bigint = (hashtext(current_schema())::bigint & 4294967295)"
)


def lock_holder(conn: Connection) -> int | None:
    """The backend pid that holds the server's lock on ``conn``'s schema, if one does."""
    pid = conn.execute(_LOCK_HOLDER).scalar()
    return None if pid is None else int(pid)
