"""Passwords, browser login sessions, API tokens and CSRF tokens.

- Passwords are hashed with argon2id (argon2-cffi's defaults); a hash made with older
  parameters is upgraded at the next successful login.
- Login sessions and API tokens are random secrets (256 bits) given to the client once; only
  their SHA-256 is stored, so a copy of the database grants nothing. Both can be revoked and
  both expire (sessions always, tokens when given an expiry).
- The CSRF token of a browser session is ``HMAC-SHA256(server secret, session secret)``: the
  page reads it from a non-HttpOnly cookie and echoes it in ``X-CSRF-Token``, which another
  site cannot do (double-submit, bound to the session).
"""

import functools
import secrets
from datetime import datetime, timedelta

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from sqlalchemy import select
from sqlalchemy.orm import Session

from tremorlab.digests import csrf_matches, csrf_token, secret_hash
from tremorlab.store import audit
from tremorlab.store.errors import AuthenticationError, InvalidInputError, NotFoundError
from tremorlab.store.models import ApiToken, LoginSession, User
from tremorlab.store.pagination import Page, paginate
from tremorlab.store.types import as_utc, utcnow

__all__ = [
    "MIN_PASSWORD_CHARS",
    "TOKEN_PREFIX",
    "authenticate_password",
    "check_password_policy",
    "create_api_token",
    "csrf_matches",
    "csrf_token",
    "end_login_session",
    "end_user_sessions",
    "get_api_token",
    "hash_password",
    "list_api_tokens",
    "prepare_password_checks",
    "revoke_api_token",
    "secret_hash",
    "start_login_session",
    "user_for_api_token",
    "user_for_session",
    "verify_password",
]

MIN_PASSWORD_CHARS = 8
MAX_PASSWORD_CHARS = 1024
TOKEN_PREFIX = "tlk_"
_LAST_USED_RESOLUTION = timedelta(seconds=60)
_hasher = PasswordHasher()


@functools.cache
def _dummy_hash() -> str:
    """A hash to check an unknown user's password against (same time as a wrong password);
    made on first use, not at import: a hash costs 0.1-0.3 s, and every CLI command and
    spawned process imports this module."""
    return _hasher.hash(secrets.token_urlsafe(16))


def prepare_password_checks() -> None:
    """Make the unknown user's hash now (a server calls this at start-up), so that the first
    login with an unknown name takes no longer than one with a wrong password."""
    _dummy_hash()


_BAD_LOGIN = "wrong username or password"


# --- passwords ----------------------------------------------------------------------------------
def check_password_policy(password: str) -> None:
    """Refuse passwords too short or too long (one sentence).

    Raises
    ------
    InvalidInputError
    """
    if len(password) < MIN_PASSWORD_CHARS:
        raise InvalidInputError(
            f"a password needs at least {MIN_PASSWORD_CHARS} characters but this one has "
            f"{len(password)}"
        )
    if len(password) > MAX_PASSWORD_CHARS:
        raise InvalidInputError(f"a password may have at most {MAX_PASSWORD_CHARS} characters")


def hash_password(password: str) -> str:
    """The argon2id hash of ``password`` (after :func:`check_password_policy`)."""
    check_password_policy(password)
    return _hasher.hash(password)


def verify_password(password_hash: str, password: str) -> bool:
    """Whether ``password`` matches ``password_hash`` (never raises for a wrong one)."""
    try:
        return _hasher.verify(password_hash, password)
    except (VerificationError, InvalidHashError):
        return False


def authenticate_password(db: Session, *, username: str, password: str) -> User:
    """The active user with this name and password; failed attempts are audited.

    Raises
    ------
    AuthenticationError
        The same sentence whether the name or the password is wrong.
    """
    user = db.scalar(select(User).where(User.username == username))
    if user is None:
        verify_password(_dummy_hash(), password)  # same time as a wrong password
        ok = False
    else:
        ok = verify_password(user.password_hash, password) and user.is_active
    if not ok or user is None:
        audit.record(
            db,
            actor=user,
            action="login_failed",
            entity="user",
            entity_id=user.id if user else None,
            # a name that is no user's is not kept: people type passwords into the name field,
            # and the audit trail keeps what it holds for good
            detail={"username": username[:64]} if user is not None else {"unknown_user": True},
        )
        db.commit()
        raise AuthenticationError(_BAD_LOGIN)
    if _hasher.check_needs_rehash(user.password_hash):
        user.password_hash = _hasher.hash(password)
    return user


# --- browser sessions ---------------------------------------------------------------------------
def start_login_session(
    db: Session, *, user: User, ttl_s: int, user_agent: str | None = None
) -> tuple[LoginSession, str]:
    """Open a browser session for ``user``; returns it and its secret (for the cookie)."""
    secret = secrets.token_urlsafe(32)
    now = utcnow()
    login = LoginSession(
        user_id=user.id,
        token_hash=secret_hash(secret),
        created_at=now,
        expires_at=now + timedelta(seconds=ttl_s),
        last_seen_at=now,
        user_agent=(user_agent or "")[:300] or None,
    )
    user.last_login_at = now
    db.add(login)
    db.flush()
    audit.record(db, actor=user, action="login", entity="user", entity_id=user.id)
    db.commit()
    return login, secret


def user_for_session(db: Session, secret: str) -> tuple[User, LoginSession]:
    """The user of an open, unexpired browser session.

    Raises
    ------
    AuthenticationError
    """
    login = db.scalar(select(LoginSession).where(LoginSession.token_hash == secret_hash(secret)))
    now = utcnow()
    if login is None or login.revoked_at is not None:
        raise AuthenticationError("the session has ended: sign in again")
    if as_utc(login.expires_at) <= now:
        raise AuthenticationError("the session has expired: sign in again")
    if not login.user.is_active:
        raise AuthenticationError("this account is deactivated")
    if login.last_seen_at is None or now - as_utc(login.last_seen_at) > _LAST_USED_RESOLUTION:
        login.last_seen_at = now
        db.commit()
    return login.user, login


def end_login_session(db: Session, *, login: LoginSession) -> None:
    """Revoke a browser session (logout)."""
    login.revoked_at = utcnow()
    audit.record(db, actor=login.user, action="logout", entity="user", entity_id=login.user_id)
    db.commit()


def end_user_sessions(db: Session, *, user_id: int, keep: LoginSession | None = None) -> int:
    """Revoke every open browser session of a user but ``keep`` (a new password's holder);
    returns how many ended. Nothing is committed here."""
    query = select(LoginSession).where(
        LoginSession.user_id == user_id, LoginSession.revoked_at.is_(None)
    )
    if keep is not None:
        query = query.where(LoginSession.id != keep.id)
    now = utcnow()
    ended = db.scalars(query).all()
    for login in ended:
        login.revoked_at = now
    return len(ended)


def revoke_user_tokens(db: Session, *, user_id: int) -> int:
    """Revoke every API token of a user that is not revoked yet; returns how many. Nothing is
    committed here."""
    now = utcnow()
    tokens = db.scalars(
        select(ApiToken).where(ApiToken.user_id == user_id, ApiToken.revoked_at.is_(None))
    ).all()
    for token in tokens:
        token.revoked_at = now
    return len(tokens)


# --- API tokens ---------------------------------------------------------------------------------
def create_api_token(
    db: Session,
    *,
    actor: User | None,
    user: User,
    label: str | None = None,
    expires_at: datetime | None = None,
) -> tuple[ApiToken, str]:
    """A new API token for ``user``; returns the row and the token (shown once, never stored)."""
    if expires_at is not None and as_utc(expires_at) <= utcnow():
        raise InvalidInputError("a token's expiry must be in the future")
    if not user.is_active:  # its every use would be refused (401)
        raise InvalidInputError(
            f"the user {user.username} is deactivated: activate it before giving it a token"
        )
    secret = TOKEN_PREFIX + secrets.token_urlsafe(32)
    token = ApiToken(
        user_id=user.id,
        label=label,
        prefix=secret[:12],
        token_hash=secret_hash(secret),
        expires_at=expires_at,
    )
    db.add(token)
    db.flush()
    audit.record(
        db,
        actor=actor,
        action="create",
        entity="api_token",
        entity_id=token.id,
        detail={"user": user.username, "label": label},
    )
    db.commit()
    return token, secret


def user_for_api_token(db: Session, secret: str) -> tuple[User, ApiToken]:
    """The user of a valid API token; records its last use (at most once a minute).

    Raises
    ------
    AuthenticationError
    """
    token = db.scalar(select(ApiToken).where(ApiToken.token_hash == secret_hash(secret)))
    now = utcnow()
    if token is None:
        raise AuthenticationError("the API token is not valid")
    if token.revoked_at is not None:
        raise AuthenticationError("the API token has been revoked")
    if token.expires_at is not None and as_utc(token.expires_at) <= now:
        raise AuthenticationError("the API token has expired")
    if not token.user.is_active:
        raise AuthenticationError("the API token's account is deactivated")
    if token.last_used_at is None or now - as_utc(token.last_used_at) > _LAST_USED_RESOLUTION:
        token.last_used_at = now
        db.commit()
    return token.user, token


def list_api_tokens(db: Session, *, user_id: int | None, limit: int, offset: int) -> Page[ApiToken]:
    """API tokens (of one user, or all), newest first."""
    query = select(ApiToken).order_by(ApiToken.id.desc())
    if user_id is not None:
        query = query.where(ApiToken.user_id == user_id)
    return paginate(db, query, limit=limit, offset=offset)


def get_api_token(db: Session, token_id: int) -> ApiToken:
    token = db.get(ApiToken, token_id)
    if token is None:
        raise NotFoundError(f"there is no API token {token_id}")
    return token


def revoke_api_token(db: Session, *, actor: User | None, token: ApiToken) -> ApiToken:
    """Revoke ``token`` (idempotent: revoking twice keeps the first time)."""
    if token.revoked_at is None:
        token.revoked_at = utcnow()
        audit.record(
            db,
            actor=actor,
            action="revoke",
            entity="api_token",
            entity_id=token.id,
            detail={"user": token.user.username, "label": token.label},
        )
        db.commit()
    return token
