"""A user's name and a patient's code are unique in any case (``admin``/``Admin``,
``PD-a``/``pd-A``), by a unique index on ``lower()`` of each.

The store checked it before each insert, which two requests at once could both pass. Names and
codes are ASCII (their patterns), so SQLite's ``lower()`` and TremorLab's Unicode one (see
``tremorlab.store.db``) agree on them. Where the database already holds two that differ only in
case (possible before; nothing renames a user), that index is left out, with a warning naming
them, and the store's own check goes on guarding it: an installation is never refused for it.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-24 16:10:00
"""

import logging
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

INDEXES = (
    ("uq_users_lower_username", "users", "username", "users' names"),
    ("uq_patients_lower_code", "patients", "code", "patients' codes"),
)

log = logging.getLogger("tremorlab.store.migrations")


def upgrade() -> None:
    connection = op.get_bind()
    for name, table, column, what in INDEXES:
        clashes = connection.execute(
            sa.text(
                f"SELECT id, {column} FROM {table} WHERE lower({column}) IN (SELECT lower("
                f"{column}) FROM {table} GROUP BY lower({column}) HAVING count(*) > 1) "
                f"ORDER BY lower({column}), id"
            )
        ).all()
        if clashes:
            shown = ", ".join(f"{v!r} (id {i})" for i, v in clashes[:10])
            log.warning(
                "%s that differ only in case: %s; the database's index %s is left out, and "
                "TremorLab's own check goes on refusing new ones",
                what,
                shown,
                name,
            )
            continue
        op.create_index(name, table, [sa.text(f"lower({column})")], unique=True)


def downgrade() -> None:
    for name, table, _column, _what in INDEXES:
        op.drop_index(name, table_name=table, if_exists=True)
