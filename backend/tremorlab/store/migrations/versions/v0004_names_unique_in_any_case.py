"""A user's name and a patient's code are unique in any case (``admin``/``Admin``,
``PD-a``/``pd-A``), by a unique index on ``lower()`` of each.

The store checked it before each insert, which two requests at once could both pass. Names and
codes are ASCII (their patterns), so SQLite's ``lower()`` and TremorLab's Unicode one (see
``tremorlab.store.db``) agree on them. A database that already holds two that differ only in
case is refused, naming them, and nothing is changed.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-24 16:10:00
"""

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


def upgrade() -> None:
    connection = op.get_bind()
    for name, table, column, what in INDEXES:
        clash = connection.execute(
            sa.text(
                f"SELECT lower({column}), count(*) FROM {table} GROUP BY lower({column}) "
                "HAVING count(*) > 1 ORDER BY 1 LIMIT 1"
            )
        ).first()
        if clash is not None:
            raise RuntimeError(
                f"{clash[1]} {what} differ only in case ('{clash[0]}' in some case): change "
                "all but one (the API's PATCH), then start the server again; nothing was changed"
            )
        op.create_index(name, table, [sa.text(f"lower({column})")], unique=True)


def downgrade() -> None:
    for name, table, _column, _what in INDEXES:
        op.drop_index(name, table_name=table)
