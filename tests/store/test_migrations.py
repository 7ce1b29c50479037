"""The schema comes from the shipped migrations, and they agree with the models."""

from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import Engine, text
from sqlalchemy.orm import Session

from tremorlab.config import Settings
from tremorlab.store import Store, credentials, deletion, open_store, patients, sessions, users
from tremorlab.store.db import make_engine
from tremorlab.store.enums import Role
from tremorlab.store.migrate import (
    EXPRESSION_INDEXES,
    current_revision,
    head_revision,
    pending_changes,
    upgrade,
)


def test_database_is_at_the_newest_migration(store: Store) -> None:
    assert head_revision() == "0004"
    assert current_revision(store.engine) == head_revision()


def test_names_and_codes_are_unique_in_any_case_in_the_database(store: Store) -> None:
    # the store's check before an insert could not stop two requests at once: the database
    # refuses the second (migration 0004)
    from sqlalchemy.exc import IntegrityError

    from tremorlab.store.migrate import missing_expression_indexes
    from tremorlab.store.models import Patient, User

    assert missing_expression_indexes(store.engine) == set()
    for row in (
        (
            lambda: Patient(code="CASE-a"),
            lambda: Patient(code="case-A"),
        ),
        (
            lambda: User(username="Casey", role=Role.viewer, password_hash="x"),
            lambda: User(username="casey", role=Role.viewer, password_hash="x"),
        ),
    ):
        with Session(store.engine) as db:
            db.add(row[0]())
            db.commit()
            db.add(row[1]())  # past the store's own check, as a request at the same moment
            with pytest.raises(IntegrityError):
                db.commit()


def test_migrations_match_the_models(store: Store) -> None:
    assert pending_changes(store.engine) == []


def test_upgrade_twice_changes_nothing(store: Store) -> None:
    upgrade(store.engine)
    assert current_revision(store.engine) == head_revision()
    assert pending_changes(store.engine) == []


def test_sqlite_default_location_wal_and_foreign_keys(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path / "data")
    assert settings.resolved_database_url.endswith(str(tmp_path / "data" / "tremorlab.db"))
    with open_store(settings) as store, store.engine.connect() as conn:
        assert (tmp_path / "data" / "tremorlab.db").is_file()
        assert conn.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert conn.execute(text("PRAGMA foreign_keys")).scalar() == 1
        assert store.recordings_dir.is_dir() and store.reports_dir.is_dir()


def _rows(engine: Engine) -> dict[str, list[tuple[object, ...]]]:
    with engine.connect() as conn:
        names = [
            r[0]
            for r in conn.exec_driver_sql(
                "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%' "
                "AND name != 'alembic_version' ORDER BY name"
            )
        ]
        return {n: list(conn.exec_driver_sql(f'SELECT * FROM "{n}" ORDER BY id')) for n in names}


def _schema(engine: Engine, kind: str) -> dict[str, str]:
    with engine.connect() as conn:
        return dict(
            conn.exec_driver_sql(
                "SELECT name, sql FROM sqlite_master WHERE type = ? AND sql IS NOT NULL", (kind,)
            ).all()
        )


def test_a_sqlite_database_of_0002_keeps_every_row_and_reference_through_0003(
    tmp_path: Path,
) -> None:
    # 0003 rebuilds every SQLite table (AUTOINCREMENT ids). Dropping an old table with foreign
    # keys on would have run the ON DELETE actions that point at it: a user's tokens and
    # sign-ins deleted, the audit trail's users set to NULL
    engine = make_engine(f"sqlite:///{tmp_path / 'old.db'}")
    try:
        upgrade(engine, "0002")
        with Session(engine) as db:
            admin = users.create_user(
                db, actor=None, username="root", password="a long password 1", role=Role.admin
            )
            credentials.create_api_token(db, actor=admin, user=admin, label="ci")
            credentials.start_login_session(db, user=admin, ttl_s=3600)
            first = patients.create_patient(db, actor=admin, code="PD-1")
            patients.create_patient(db, actor=admin, code="PD-2")
            sessions.create_session(db, actor=admin, patient_id=first.id)
            db.commit()
        before = _rows(engine)
        indexes = set(_schema(engine, "index"))
        assert before["api_tokens"] and before["login_sessions"] and before["sessions"]
        assert any(r[2] is not None for r in before["audit_events"])  # user_id, kept below
        upgrade(engine)
        assert current_revision(engine) == head_revision()
        assert _rows(engine) == before  # every row, ids and references included
        assert set(_schema(engine, "index")) == indexes | EXPRESSION_INDEXES  # (0004's)
        tables = _schema(engine, "table")
        for name in before:
            assert "id INTEGER NOT NULL PRIMARY KEY AUTOINCREMENT" in tables[name], name
            assert "_v0003_" not in tables[name]
        assert not [n for n in tables if n.startswith("_v0003_")]
        with engine.connect() as conn:
            assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
            assert conn.exec_driver_sql("PRAGMA foreign_key_check").all() == []
            assert conn.exec_driver_sql("PRAGMA integrity_check").scalar() == "ok"
        assert pending_changes(engine) == []
    finally:
        engine.dispose()


def test_a_deleted_id_never_comes_round_again(store: Store) -> None:
    # before 0003, SQLite gave the next patient the id of the newest one deleted, and the audit
    # trail read "create, delete, create" as one patient's
    with store.session() as db:
        admin = users.create_user(
            db, actor=None, username="root", password="a long password 1", role=Role.admin
        )
        patients.create_patient(db, actor=admin, code="PD-1")
        newest = patients.create_patient(db, actor=admin, code="PD-2")
        gone = newest.id
        deletion.delete_patient(
            db,
            actor=admin,
            patient=newest,
            cascade=False,
            recordings_dir=store.recordings_dir,
            reports_dir=store.reports_dir,
        )
        again = patients.create_patient(db, actor=admin, code="PD-3")
        assert again.id > gone


def test_a_reference_broken_before_does_not_stop_the_server_from_migrating(
    tmp_path: Path,
) -> None:
    # a trial pointing at a session that another tool deleted with foreign keys off: the
    # check after the migrations refuses only what they would break
    engine = make_engine(f"sqlite:///{tmp_path / 'old.db'}")
    try:
        upgrade(engine, "0002")
        with engine.connect() as conn:
            conn.exec_driver_sql("PRAGMA foreign_keys=OFF")
            conn.exec_driver_sql(
                "INSERT INTO trials (session_id, task, condition, created_at, updated_at) "
                "VALUES (99, 'rest', 'baseline', '2026-01-01', '2026-01-01')"
            )
            conn.commit()
            conn.exec_driver_sql("PRAGMA foreign_keys=ON")
            conn.commit()
        upgrade(engine)
        assert current_revision(engine) == head_revision()
        with engine.connect() as conn:
            assert len(conn.exec_driver_sql("PRAGMA foreign_key_check").all()) == 1  # kept
    finally:
        engine.dispose()


def test_an_interrupted_sqlite_migration_leaves_the_revision_it_started_from(
    tmp_path: Path,
) -> None:
    """A failure in a later migration (a full disk, a kill) undoes the earlier ones of the same
    run. Before, pysqlite committed each CREATE and ALTER on its own: an upgrade from 0001 that
    failed in 0003 left 0002's column without its version, and every later start failed with
    'duplicate column name: summary'; a fresh install, with 'table patients already exists'."""
    from sqlalchemy import event

    # (where the run starts, the statement that fails: in 0003's copy, in 0002's column)
    for start, failing in (("0001", "CREATE TABLE _v0003_"), (None, "ADD COLUMN summary")):
        engine = make_engine(f"sqlite:///{tmp_path / f'{start}.db'}")
        try:
            if start:
                upgrade(engine, start)

            def disk_full(
                _conn: Any, _cur: Any, statement: str, *_rest: Any, failing: str = failing
            ) -> None:
                if failing in statement:
                    raise OSError("database or disk is full")

            event.listen(engine, "before_cursor_execute", disk_full)
            with pytest.raises(OSError, match="disk is full"):
                upgrade(engine)
            event.remove(engine, "before_cursor_execute", disk_full)
            assert current_revision(engine) == start
            with engine.connect() as conn:
                tables = {
                    r[0]
                    for r in conn.exec_driver_sql(
                        "SELECT name FROM sqlite_master WHERE type='table'"
                    )
                }
                columns = {r[1] for r in conn.exec_driver_sql("PRAGMA table_info(sessions)")}
            assert ("patients" in tables) is bool(start)
            assert "summary" not in columns  # 0002's, undone
            upgrade(engine)  # the cause mended: the next start migrates
            assert current_revision(engine) == head_revision()
        finally:
            engine.dispose()


def test_a_database_of_a_newer_tremorlab_is_refused_in_one_sentence(tmp_path: Path) -> None:
    """A package rolled back after an upgrade: alembic's 'Can't locate revision' traceback
    before, from serve and every command."""
    from tremorlab.errors import ConfigError

    engine = make_engine(f"sqlite:///{tmp_path / 'new.db'}")
    try:
        upgrade(engine)
        with engine.begin() as conn:
            conn.exec_driver_sql("UPDATE alembic_version SET version_num = '0099'")
        with pytest.raises(
            ConfigError,
            match=r"^the database is at migration 0099, made by a newer TremorLab than this one "
            rf"\(whose newest is {head_revision()}\)",
        ):
            upgrade(engine)
    finally:
        engine.dispose()


def test_0004_leaves_out_an_index_its_rows_break_and_says_so(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    # users admin and Admin could be made before 0004, and nothing renames a user: the
    # installation must still start (a review: refusing it locked the server out for good)
    from tremorlab.store.migrate import missing_expression_indexes

    engine = make_engine(f"sqlite:///{tmp_path / 'old.db'}")
    try:
        upgrade(engine, "0003")
        with Session(engine) as db:
            for name in ("admin", "Admin"):
                db.execute(
                    text(
                        "INSERT INTO users (username, role, password_hash, is_active, "
                        "created_at) VALUES (:n, 'admin', 'x', 1, '2026-01-01')"
                    ),
                    {"n": name},
                )
            db.commit()
        with caplog.at_level("WARNING", logger="tremorlab.store.migrations"):
            upgrade(engine)
        assert current_revision(engine) == head_revision()
        assert missing_expression_indexes(engine) == {"uq_users_lower_username"}
        (warning,) = [
            r.getMessage() for r in caplog.records if "differ only in case" in r.getMessage()
        ]
        assert "'admin' (id 1), 'Admin' (id 2)" in warning, warning
        with engine.connect() as conn:
            assert conn.execute(text("SELECT count(*) FROM users")).scalar() == 2
    finally:
        engine.dispose()
