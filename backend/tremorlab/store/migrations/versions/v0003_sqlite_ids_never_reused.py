"""SQLite never reuses a deleted row's id (AUTOINCREMENT), as PostgreSQL's sequences do not.

Without it SQLite gives a new row the largest id in use plus one: delete the newest patient and
the next one created gets its id, so the audit trail shows its "create, delete, create" as one
patient's, a report cached for a deleted trial's id is found again for a new trial with that id,
and a live recording's file name (``live/<session id>.tlrec``) comes round again.

SQLite cannot add AUTOINCREMENT to a table: each table is rebuilt (its own CREATE statement with
the id declared ``INTEGER PRIMARY KEY AUTOINCREMENT``, its rows copied, ids included, its indexes
made again). Foreign keys must be off while it runs, or dropping the old table would run the ON
DELETE actions that point at it (tokens and sign-ins of users deleted, audit users set to NULL):
:func:`tremorlab.store.migrate.upgrade` turns them off, and checks every reference afterwards,
before the transaction commits. Ids deleted before this migration ran may still come round once;
none after it. PostgreSQL: nothing to do.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-24 03:30:00
"""

import re
from collections.abc import Sequence

from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

TABLES = (
    "users",
    "api_tokens",
    "login_sessions",
    "audit_events",
    "patients",
    "sessions",
    "recordings",
    "trials",
    "reports",
    "tmd_recommendations",
    "stimulation_events",
)


def _with_autoincrement(name: str, create_sql: str) -> str:
    """``create_sql`` (as SQLAlchemy wrote it in 0001) with the id as AUTOINCREMENT and the new
    table's name; anything else in it is kept as written."""
    column = re.compile(r"^(\s*)id INTEGER NOT NULL,", re.MULTILINE)
    pk = re.compile(rf",\s*CONSTRAINT pk_{name} PRIMARY KEY \(id\)")
    head = f"CREATE TABLE {name} ("
    if not (
        create_sql.startswith(head)
        and len(column.findall(create_sql)) == 1
        and len(pk.findall(create_sql)) == 1
    ):
        raise RuntimeError(f"the table {name} is not as migration 0001 made it: not rebuilt")
    sql = column.sub(r"\1id INTEGER NOT NULL PRIMARY KEY AUTOINCREMENT,", create_sql)
    sql = pk.sub("", sql)
    return f"CREATE TABLE _v0003_{name} (" + sql[len(head) :]


def upgrade() -> None:
    bind = op.get_bind()
    if bind.dialect.name != "sqlite":
        return
    if bind.exec_driver_sql("PRAGMA foreign_keys").scalar():
        raise RuntimeError(
            "migration 0003 rebuilds SQLite tables and needs foreign keys off: run it through "
            "tremorlab.store.migrate.upgrade"
        )
    # one transaction for every table and the version's update (pysqlite opens one only
    # before a row is written: it would run each CREATE and DROP on its own)
    if not getattr(bind.connection.dbapi_connection, "in_transaction", True):
        bind.exec_driver_sql("BEGIN")
    for name in TABLES:
        create_sql = bind.exec_driver_sql(
            "SELECT sql FROM sqlite_master WHERE type = 'table' AND name = ?", (name,)
        ).scalar_one()
        if "AUTOINCREMENT" in create_sql:
            continue
        indexes = [
            row[0]
            for row in bind.exec_driver_sql(
                "SELECT sql FROM sqlite_master WHERE type = 'index' AND tbl_name = ? "
                "AND sql IS NOT NULL",
                (name,),
            )
        ]
        columns = ", ".join(
            f'"{row[1]}"' for row in bind.exec_driver_sql(f'PRAGMA table_info("{name}")')
        )
        bind.exec_driver_sql(_with_autoincrement(name, create_sql))
        bind.exec_driver_sql(
            f'INSERT INTO "_v0003_{name}" ({columns}) SELECT {columns} FROM "{name}"'
        )
        bind.exec_driver_sql(f'DROP TABLE "{name}"')
        bind.exec_driver_sql(f'ALTER TABLE "_v0003_{name}" RENAME TO "{name}"')
        for index_sql in indexes:
            bind.exec_driver_sql(index_sql)


def downgrade() -> None:
    """Nothing to undo: the tables of 0002 work the same with AUTOINCREMENT ids."""
