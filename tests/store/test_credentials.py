"""Users, argon2 passwords, login sessions, API tokens and CSRF tokens."""

from datetime import timedelta
from typing import Any

import pytest
from sqlalchemy import select, text
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session

from tremorlab.store import (
    AuthenticationError,
    ConflictError,
    InvalidInputError,
    Role,
    Store,
    credentials,
    users,
)
from tremorlab.store.models import ApiToken, AuditEvent, LoginSession, User
from tremorlab.store.types import utcnow


def _user(db: Session, name: str = "ana", role: Role = Role.clinician) -> User:
    return users.create_user(db, actor=None, username=name, password="correct horse", role=role)


def test_passwords_are_stored_as_argon2id_hashes(db: Session) -> None:
    user = _user(db)
    assert user.password_hash.startswith("$argon2id$")
    assert "correct horse" not in user.password_hash
    assert credentials.verify_password(user.password_hash, "correct horse")
    assert not credentials.verify_password(user.password_hash, "wrong horse")
    assert not credentials.verify_password("not a hash", "correct horse")


def test_user_names_are_unique_and_checked(db: Session) -> None:
    _user(db)
    with pytest.raises(ConflictError, match="the username 'ana' is taken"):
        _user(db)
    with pytest.raises(InvalidInputError, match="not a valid username"):
        _user(db, name="no spaces please")
    with pytest.raises(InvalidInputError, match="at least 8 characters but this one has 5"):
        users.create_user(db, actor=None, username="bob", password="short", role=Role.viewer)


def test_login_checks_the_password_and_audits_failures(db: Session) -> None:
    user = _user(db)
    assert credentials.authenticate_password(db, username="ana", password="correct horse") is user
    for name, password in (("ana", "wrong horse"), ("nobody", "correct horse")):
        with pytest.raises(AuthenticationError, match="^wrong username or password$"):
            credentials.authenticate_password(db, username=name, password=password)
    failed = db.scalars(
        select(AuditEvent).where(AuditEvent.action == "login_failed").order_by(AuditEvent.id)
    ).all()
    # a name that is no user's (often a password typed in the wrong field) is not kept
    assert [e.detail for e in failed] == [{"username": "ana"}, {"unknown_user": True}]
    users.update_user(db, actor=None, user=user, changes={"is_active": False})
    with pytest.raises(AuthenticationError):
        credentials.authenticate_password(db, username="ana", password="correct horse")


def test_login_sessions_expire_and_end(db: Session) -> None:
    user = _user(db)
    login, secret = credentials.start_login_session(db, user=user, ttl_s=3600)
    stored = db.scalar(select(LoginSession))
    assert stored is not None and stored.token_hash != secret and len(stored.token_hash) == 64
    assert credentials.user_for_session(db, secret)[0] is user
    with pytest.raises(AuthenticationError, match="session has ended"):
        credentials.user_for_session(db, secret + "x")
    login.expires_at = utcnow() - timedelta(seconds=1)
    db.commit()
    with pytest.raises(AuthenticationError, match="expired"):
        credentials.user_for_session(db, secret)
    login2, secret2 = credentials.start_login_session(db, user=user, ttl_s=3600)
    credentials.end_login_session(db, login=login2)
    with pytest.raises(AuthenticationError, match="ended"):
        credentials.user_for_session(db, secret2)


def test_api_tokens_are_hashed_revocable_and_record_their_last_use(db: Session) -> None:
    user = _user(db)
    token, secret = credentials.create_api_token(db, actor=None, user=user, label="pipeline")
    assert secret.startswith(credentials.TOKEN_PREFIX) and len(secret) > 40
    row = db.scalar(select(ApiToken))
    assert row is not None and secret not in (row.token_hash, row.prefix)
    assert secret.startswith(row.prefix)
    assert token.last_used_at is None
    found, _ = credentials.user_for_api_token(db, secret)
    assert found is user
    assert token.last_used_at is not None
    credentials.revoke_api_token(db, actor=None, token=token)
    with pytest.raises(AuthenticationError, match="has been revoked"):
        credentials.user_for_api_token(db, secret)
    with pytest.raises(AuthenticationError, match="not valid"):
        credentials.user_for_api_token(db, "tlk_made-up")


def test_expired_tokens_are_refused(db: Session) -> None:
    user = _user(db)
    with pytest.raises(InvalidInputError, match="expiry must be in the future"):
        credentials.create_api_token(
            db, actor=None, user=user, expires_at=utcnow() - timedelta(days=1)
        )
    token, secret = credentials.create_api_token(
        db, actor=None, user=user, expires_at=utcnow() + timedelta(days=1)
    )
    token.expires_at = utcnow() - timedelta(seconds=1)
    db.commit()
    with pytest.raises(AuthenticationError, match="has expired"):
        credentials.user_for_api_token(db, secret)


def test_csrf_token_is_an_hmac_of_the_session() -> None:
    token = credentials.csrf_token("server secret", "session one")
    assert len(token) == 64
    assert credentials.csrf_matches("server secret", "session one", token)
    assert not credentials.csrf_matches("server secret", "session two", token)
    assert not credentials.csrf_matches("other secret", "session one", token)
    assert not credentials.csrf_matches("server secret", "session one", None)


def test_the_last_admin_cannot_be_demoted_or_deactivated(db: Session) -> None:
    admin = _user(db, "root", Role.admin)
    for change in ({"role": Role.viewer}, {"is_active": False}):
        with pytest.raises(ConflictError, match="last active admin"):
            users.update_user(db, actor=admin, user=admin, changes=change)
    second = _user(db, "root2", Role.admin)
    users.update_user(db, actor=second, user=admin, changes={"role": Role.viewer})
    assert admin.role == Role.viewer


def test_changing_a_password_needs_the_current_one(db: Session) -> None:
    user = _user(db)
    with pytest.raises(InvalidInputError, match="current password is wrong"):
        users.change_password(db, user=user, current_password="nope", new_password="new secret")
    users.change_password(
        db, user=user, current_password="correct horse", new_password="new secret"
    )
    assert credentials.verify_password(user.password_hash, "new secret")


def test_a_deactivated_user_gets_no_token(db: Session) -> None:
    # before, the token was made and shown once, and its every use refused with 401
    admin = _user(db, "root", Role.admin)
    ana = _user(db)
    users.update_user(db, actor=admin, user=ana, changes={"is_active": False})
    with pytest.raises(InvalidInputError, match="the user ana is deactivated"):
        credentials.create_api_token(db, actor=admin, user=ana, label="matlab")
    assert db.scalars(select(ApiToken).where(ApiToken.user_id == ana.id)).all() == []


def test_a_deactivation_ends_the_sign_ins_and_tokens_a_reactivation_does_not_bring_back(
    db: Session,
) -> None:
    """Before, a deactivated user's cookie and token were refused while deactivated and worked
    again on reactivation (a departed clinician's old browser session, a script's token)."""
    admin = _user(db, "root", Role.admin)
    ana = _user(db)
    _login, cookie = credentials.start_login_session(db, user=ana, ttl_s=3600)
    _token, secret = credentials.create_api_token(db, actor=admin, user=ana, label="matlab")
    users.update_user(db, actor=admin, user=ana, changes={"is_active": False})
    users.update_user(db, actor=admin, user=ana, changes={"is_active": True})
    with pytest.raises(AuthenticationError):
        credentials.user_for_session(db, cookie)
    with pytest.raises(AuthenticationError):
        credentials.user_for_api_token(db, secret)
    detail = db.scalars(
        select(AuditEvent.detail).where(AuditEvent.entity == "user").order_by(AuditEvent.id)
    ).all()[-2]
    assert detail["sessions_ended"] == 1 and detail["tokens_revoked"] == 1


def test_a_username_taken_by_a_concurrent_request_is_a_conflict(
    db: Session, store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    hashed = credentials.hash_password

    def hash_while_another_request_takes_the_name(password: str) -> str:
        monkeypatch.setattr(users, "hash_password", hashed)
        with store.session() as other:  # after this request checked the name was free
            _user(other, name="bo")
        return hashed(password)

    monkeypatch.setattr(users, "hash_password", hash_while_another_request_takes_the_name)
    # before: the insert failed the unique name and the IntegrityError was a 500
    with pytest.raises(ConflictError, match="the username 'bo' is taken"):
        _user(db, name="bo")
    assert list(db.scalars(select(User.username))) == ["bo"]


def test_two_admins_demoting_each_other_at_once_leave_one_admin(
    db: Session, store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each counted two active admins before the other's change was committed; both changes
    went through and no admin was left (write skew)."""
    ana, bo = _user(db, "ana", Role.admin), _user(db, "bo", Role.admin)
    counting = users._active_admins
    refused: list[str] = []

    def counted_then_the_other_demotes(session: Session, *args: Any, **kwargs: Any) -> int:
        found = counting(session, *args, **kwargs)
        if not refused and session is db:  # once: bo demotes ana, in another request
            refused.append("")
            with store.session() as other:
                if store.dialect == "postgresql":  # not to wait for this request's locks
                    other.execute(text("SET LOCAL lock_timeout = '200ms'"))
                try:
                    users.update_user(
                        other,
                        actor=None,
                        user=users.get_user(other, ana.id),
                        changes={"is_active": False},
                    )
                except (ConflictError, OperationalError) as err:
                    refused[0] = type(err).__name__
        return found

    monkeypatch.setattr(users, "_active_admins", counted_then_the_other_demotes)
    try:
        users.update_user(db, actor=None, user=bo, changes={"is_active": False})
    except ConflictError:
        refused.append("this one")
    db.rollback()
    active = list(
        db.scalars(select(User.username).where(User.role == Role.admin, User.is_active.is_(True)))
    )
    # one of the two changes was refused (which one depends on the database's locking), and
    # one admin is left
    assert len(active) == 1, (active, refused)
