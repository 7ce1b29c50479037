"""Users: creation, lookup, role and activation changes, passwords.

Users are never deleted (the audit trail names them); an admin deactivates them instead. The last
active admin cannot be demoted or deactivated.
"""

import re
from collections.abc import Mapping
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from tremorlab.store import audit
from tremorlab.store.credentials import (
    end_user_sessions,
    hash_password,
    revoke_user_tokens,
    verify_password,
)
from tremorlab.store.enums import Role
from tremorlab.store.errors import ConflictError, InvalidInputError, NotFoundError
from tremorlab.store.models import LoginSession, User
from tremorlab.store.pagination import Page, paginate

__all__ = [
    "USERNAME_PATTERN",
    "change_password",
    "create_user",
    "get_user",
    "get_user_by_name",
    "list_users",
    "update_user",
]

USERNAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.@-]{1,63}$"
_USERNAME = re.compile(USERNAME_PATTERN)
_UPDATABLE = ("full_name", "role", "is_active")


def _check_username(username: str) -> None:
    if not _USERNAME.match(username):
        raise InvalidInputError(
            f"'{username[:80]}' is not a valid username: use 2-64 letters, digits, '_', '.', "
            "'@' or '-', starting with a letter or digit"
        )


def create_user(
    db: Session,
    *,
    actor: User | None,
    username: str,
    password: str,
    role: Role,
    full_name: str | None = None,
) -> User:
    """Create a user (names are unique).

    Raises
    ------
    InvalidInputError
        A malformed name or a password outside the policy.
    ConflictError
        The name is taken.
    """
    _check_username(username)
    # in any case: two users named admin and Admin make the audit trail ambiguous
    if db.scalar(select(User.id).where(func.lower(User.username) == username.lower())) is not None:
        raise ConflictError(f"the username '{username}' is taken")
    user = User(
        username=username,
        full_name=full_name,
        role=Role(role),
        password_hash=hash_password(password),
        is_active=True,
    )
    db.add(user)
    try:
        db.flush()
    except IntegrityError:  # the same name, created by another request since the check above
        db.rollback()
        raise ConflictError(f"the username '{username}' is taken") from None
    audit.record(
        db,
        actor=actor,
        action="create",
        entity="user",
        entity_id=user.id,
        detail={"username": username, "role": user.role},
    )
    db.commit()
    return user


def get_user(db: Session, user_id: int) -> User:
    user = db.get(User, user_id)
    if user is None:
        raise NotFoundError(f"there is no user {user_id}")
    return user


def get_user_by_name(db: Session, username: str) -> User:
    user = db.scalar(select(User).where(User.username == username))
    if user is None:
        raise NotFoundError(f"there is no user named '{username}'")
    return user


def list_users(
    db: Session,
    *,
    limit: int,
    offset: int,
    role: Role | None = None,
    is_active: bool | None = None,
) -> Page[User]:
    query = select(User).order_by(User.username)
    if role is not None:
        query = query.where(User.role == role)
    if is_active is not None:
        query = query.where(User.is_active == is_active)
    return paginate(db, query, limit=limit, offset=offset)


def _active_admins(db: Session, *, lock: bool = False) -> int:
    """How many active admins there are; ``lock``: their rows locked for this transaction
    (PostgreSQL's ``FOR UPDATE``; SQLite ignores it, and one writer at a time takes its whole
    database), so that two changes that each take an admin away are counted one after the
    other."""
    query = select(User.id).where(User.role == Role.admin, User.is_active.is_(True))
    if lock:
        query = query.order_by(User.id).with_for_update()
    return len(db.scalars(query).all())


def update_user(db: Session, *, actor: User | None, user: User, changes: Mapping[str, Any]) -> User:
    """Change a user's full name, role, activation or password (``password`` key); a new
    password ends the user's browser sessions (whoever signed in with the old one), and a
    deactivation ends them and revokes the user's API tokens.

    Raises
    ------
    ConflictError
        Demoting or deactivating the last active admin.
    """
    unknown = sorted(set(changes) - {*_UPDATABLE, "password"})
    if unknown:
        raise InvalidInputError(f"cannot change {', '.join(unknown)} of a user")
    diff: dict[str, Any] = {}
    losing_admin = user.role == Role.admin and user.is_active
    demoted = "role" in changes and changes["role"] not in (None, Role.admin)
    deactivated = "is_active" in changes and changes["is_active"] is False
    last_admin = f"'{user.username}' is the last active admin: make another admin first"
    losing_admin = losing_admin and (demoted or deactivated)
    if losing_admin and _active_admins(db, lock=True) <= 1:
        raise ConflictError(last_admin)
    for key in _UPDATABLE:
        clearable = key == "full_name"
        if key not in changes or (changes[key] is None and not clearable):
            continue
        if getattr(user, key) != changes[key]:
            value = Role(changes[key]) if key == "role" else changes[key]
            diff[key] = [getattr(user, key), value]
            setattr(user, key, value)
    ended = revoked = 0
    if changes.get("password"):
        user.password_hash = hash_password(str(changes["password"]))
        diff["password"] = "changed"
        ended = end_user_sessions(db, user_id=user.id)
    if "is_active" in diff and not user.is_active:
        # deactivated: the browser sessions end and the API tokens are revoked, so that a
        # reactivation does not bring them back (a departed user's old cookie or token)
        ended += end_user_sessions(db, user_id=user.id)
        revoked = revoke_user_tokens(db, user_id=user.id)
    if losing_admin:
        # counted again with the change written: on SQLite the write takes the database, so
        # another admin's demotion committed since the count above is seen here (before, two
        # admins demoting each other at once both counted two and left none)
        db.flush()
        if _active_admins(db) == 0:
            db.rollback()
            raise ConflictError(last_admin)
    if diff:
        audit.record(
            db,
            actor=actor,
            action="update",
            entity="user",
            entity_id=user.id,
            detail={
                "changes": {k: _plain(v) for k, v in diff.items()},
                **({"sessions_ended": ended} if ended else {}),
                **({"tokens_revoked": revoked} if revoked else {}),
            },
        )
    db.commit()
    return user


def _plain(value: Any) -> Any:
    if isinstance(value, list):
        return [v.value if isinstance(v, Role) else v for v in value]
    return value


def change_password(
    db: Session,
    *,
    user: User,
    current_password: str,
    new_password: str,
    keep: LoginSession | None = None,
) -> User:
    """A user changes their own password (the current one is checked); their other browser
    sessions end, all but ``keep`` (the session that made the change, if it was one).

    Raises
    ------
    InvalidInputError
        The current password is wrong, or the new one is outside the policy.
    """
    if not verify_password(user.password_hash, current_password):
        raise InvalidInputError("the current password is wrong")
    user.password_hash = hash_password(new_password)
    ended = end_user_sessions(db, user_id=user.id, keep=keep)
    audit.record(
        db,
        actor=user,
        action="update",
        entity="user",
        entity_id=user.id,
        detail={"changes": {"password": "changed"}, **({"sessions_ended": ended} if ended else {})},
    )
    db.commit()
    return user
