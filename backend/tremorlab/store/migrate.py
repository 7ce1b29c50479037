"""Alembic migrations, applied programmatically (the scripts ship inside the package).

Every start-up runs :func:`upgrade` (``alembic upgrade head``) on the configured database. A
developer adding a column writes the model, then generates the next script against a database
at head::

    python -m tremorlab.store.migrate revision "add trial notes"

and reviews it before committing (``tests/store/test_migrations.py`` checks that the scripts and
the models agree on SQLite and PostgreSQL).
"""

import sys
from typing import Any

from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.config import Config
from alembic.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Connection, Engine

from tremorlab.errors import ConfigError

__all__ = [
    "SCRIPT_LOCATION",
    "current_revision",
    "head_revision",
    "known_revision",
    "pending_changes",
    "upgrade",
]

SCRIPT_LOCATION = "tremorlab.store:migrations"


def _config(connection: Connection | None = None) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", SCRIPT_LOCATION)
    # Module names must not start with a digit (mypy checks the scripts as part of the package).
    cfg.set_main_option("file_template", "v%%(rev)s_%%(slug)s")
    if connection is not None:
        cfg.attributes["connection"] = connection
    return cfg


def upgrade(engine: Engine, revision: str = "head") -> None:
    """Bring the schema of ``engine``'s database to ``revision`` (default: the newest).

    On SQLite the foreign keys are off while the migrations run (a table is changed by building
    it anew and dropping the old one, whose ON DELETE actions would otherwise run: 0003), every
    reference is checked before the transaction commits, and the whole run is one transaction
    (as on PostgreSQL): a failure leaves the revision it started from.

    Raises
    ------
    ConfigError
        A migration would leave a reference to a row that does not exist (nothing is
        committed).
    """
    at = current_revision(engine)
    if at is not None and not known_revision(at):  # a rollback of the package after an upgrade
        raise ConfigError(
            f"the database is at migration {at}, made by a newer TremorLab than this one (whose "
            f"newest is {head_revision()}): run the newer TremorLab, or restore a backup made "
            "with this version (tremorlab restore)"
        )
    if engine.dialect.name != "sqlite":
        with engine.begin() as connection:
            command.upgrade(_config(connection), revision)
        return
    with engine.connect() as connection:
        # outside a transaction: SQLite ignores this pragma inside one
        connection.exec_driver_sql("PRAGMA foreign_keys=OFF")
        connection.commit()
        try:
            with connection.begin():
                # One SQLite transaction for every migration of the run and the version's
                # update: pysqlite opens one only before a row is written, so each CREATE and
                # ALTER would commit on its own, and a failure later (a full disk, a kill)
                # would leave tables or columns without their version, refused at every start.
                if not connection.connection.dbapi_connection.in_transaction:  # type: ignore[union-attr]
                    connection.exec_driver_sql("BEGIN")
                # references broken before (by another tool) are not the migrations' to mend
                before = set(connection.exec_driver_sql("PRAGMA foreign_key_check").all())
                command.upgrade(_config(connection), revision)
                after = connection.exec_driver_sql("PRAGMA foreign_key_check").all()
                broken = [tuple(row) for row in after if row not in before]
                if broken:
                    raise ConfigError(
                        f"the database's migration would leave {len(broken)} reference(s) to "
                        f"missing rows (first: {broken[0]}): nothing was changed"
                    )
        finally:
            connection.rollback()  # what a failure left open, before the pragma
            connection.exec_driver_sql("PRAGMA foreign_keys=ON")
            connection.commit()


def head_revision() -> str | None:
    """The newest migration shipped with this version of TremorLab."""
    return ScriptDirectory.from_config(_config()).get_current_head()


def known_revision(revision: str) -> bool:
    """Whether ``revision`` is one of the migrations shipped with this version (a database at
    a revision it does not know was made by a newer TremorLab, which it cannot migrate)."""
    from alembic.util import CommandError

    try:
        return ScriptDirectory.from_config(_config()).get_revision(revision) is not None
    except CommandError:
        return False


def current_revision(engine: Engine) -> str | None:
    """The migration the database is at (``None``: an empty database)."""
    with engine.connect() as connection:
        return MigrationContext.configure(connection).get_current_revision()


EXPRESSION_INDEXES = frozenset({"uq_users_lower_username", "uq_patients_lower_code"})
"""Indexes on an expression (``lower(name)``), which SQLAlchemy cannot reflect from SQLite:
:func:`pending_changes` leaves them out there, and :func:`missing_expression_indexes` looks
for them by name."""


def pending_changes(engine: Engine) -> list[Any]:
    """Differences between the database schema and the models (empty when they agree); on
    SQLite without the :data:`EXPRESSION_INDEXES` (see :func:`missing_expression_indexes`)."""
    import warnings

    from sqlalchemy.exc import SAWarning

    from tremorlab.store.models import Base

    sqlite = engine.dialect.name == "sqlite"

    def include(obj: Any, name: str | None, type_: str, _reflected: bool, _other: Any) -> bool:
        return not (sqlite and type_ == "index" and name in EXPRESSION_INDEXES)

    with engine.connect() as connection, warnings.catch_warnings():
        if sqlite:
            warnings.filterwarnings(
                "ignore", "Skipped unsupported reflection of expression-based index", SAWarning
            )
            warnings.filterwarnings(
                "ignore", "autogenerate skipping metadata-specified expression-based index"
            )
        context = MigrationContext.configure(
            connection,
            opts={"compare_type": True, "render_as_batch": True, "include_object": include},
        )
        return list(compare_metadata(context, Base.metadata))


def missing_expression_indexes(engine: Engine) -> set[str]:
    """The :data:`EXPRESSION_INDEXES` the database lacks (by name; any dialect)."""
    from sqlalchemy import text

    query = (
        "SELECT name FROM sqlite_master WHERE type = 'index'"
        if engine.dialect.name == "sqlite"
        else "SELECT indexname FROM pg_indexes WHERE schemaname = current_schema()"
    )
    with engine.connect() as connection:
        names = set(connection.execute(text(query)).scalars())
    return set(EXPRESSION_INDEXES - names)


def main(argv: list[str] | None = None) -> int:
    """``python -m tremorlab.store.migrate revision MESSAGE``: autogenerate the next script."""
    from tremorlab.config import get_settings
    from tremorlab.store.db import make_engine

    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2 or args[0] != "revision":
        print("usage: python -m tremorlab.store.migrate revision MESSAGE", file=sys.stderr)
        return 2
    engine = make_engine(get_settings().resolved_database_url)
    try:
        upgrade(engine)
        with engine.begin() as connection:
            command.revision(_config(connection), message=args[1], autogenerate=True)
    finally:
        engine.dispose()
    return 0


if __name__ == "__main__":
    sys.exit(main())
