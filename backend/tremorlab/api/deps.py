"""Dependencies of the handlers, as ``Annotated`` aliases that read like a sentence.

``SessionDep`` is a unit of work (a SQLAlchemy session closed after the request, rolling back
whatever was not committed); ``CurrentUser`` is whoever the request authenticates as (an API
token in ``Authorization: Bearer``, else the browser's session cookie, which must come with its
``X-CSRF-Token`` on anything but GET/HEAD/OPTIONS); ``WriterUser`` may change data (admins and
clinicians); ``AdminUser`` may manage users. ``StopUser`` authorises an e-stop or FES disable:
the same credentials, checked on threads of their own, and while the database is down one this
server has verified before is accepted from memory (:mod:`tremorlab.api.stopauth`). Tests swap
any of them through ``app.dependency_overrides``.
"""

import asyncio
import logging
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Annotated, Literal

from fastapi import Depends, HTTPException, Path, Query, Request
from fastapi.requests import HTTPConnection
from fastapi.security import APIKeyCookie, HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from tremorlab.api.cookies import CSRF_COOKIE, CSRF_HEADER, SESSION_COOKIE
from tremorlab.api.schemas.common import MAX_ID
from tremorlab.api.stopauth import StopCredential, StopCredentials
from tremorlab.config import Settings
from tremorlab.store import Role, Store
from tremorlab.store.credentials import csrf_matches, user_for_api_token, user_for_session
from tremorlab.store.errors import AuthenticationError, PermissionDeniedError
from tremorlab.store.models import ApiToken, LoginSession, User
from tremorlab.store.pagination import MAX_PAGE_SIZE

__all__ = [
    "CSRF_COOKIE",
    "CSRF_HEADER",
    "SESSION_COOKIE",
    "AdminUser",
    "CurrentUser",
    "IdPath",
    "LiveSessionIds",
    "PageDep",
    "PageParams",
    "Principal",
    "PrincipalDep",
    "SessionDep",
    "SettingsDep",
    "StopCredentialsDep",
    "StopUser",
    "StoreDep",
    "WriterUser",
]

log = logging.getLogger(__name__)

_SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
STOP_FIRST_CHECK_S = 5.0
"""The longest a stop waits for the database to check a credential this server has never
verified (before: the shared pool's 30 s timeout, then a 503 that stopped nothing)."""

bearer_scheme = HTTPBearer(
    auto_error=False,
    scheme_name="token",
    description="An API token (`tremorlab tokens create`, or POST /api/v1/tokens).",
)
cookie_scheme = APIKeyCookie(
    name=SESSION_COOKIE,
    auto_error=False,
    scheme_name="session",
    description=(
        "The browser session set by POST /api/v1/auth/login. Requests other than GET, HEAD "
        f"and OPTIONS must also send the session's CSRF token in the {CSRF_HEADER} header."
    ),
)


async def get_settings(request: Request) -> Settings:
    """The app's settings. Async, so that it runs on the event loop: a dependency of the stop
    paths must never wait for anyio's shared worker threads (as a plain function it did, and an
    e-stop on the main port waited 27 s behind 70 ordinary requests)."""
    settings: Settings = request.app.state.settings
    return settings


def get_store(request: Request) -> Store:
    store: Store = request.app.state.store
    return store


SettingsDep = Annotated[Settings, Depends(get_settings)]
StoreDep = Annotated[Store, Depends(get_store)]


def live_session_ids(request: Request) -> frozenset[int]:
    """The ids of the sessions running live on this server (none before its start-up)."""
    live = getattr(request.app.state, "live", None)
    return frozenset() if live is None else frozenset(live.running_ids())


LiveSessionIds = Annotated[frozenset[int], Depends(live_session_ids)]


def get_db(store: StoreDep) -> Iterator[Session]:
    with store.session() as db:
        yield db


SessionDep = Annotated[Session, Depends(get_db)]


@dataclass(frozen=True)
class Principal:
    """Who sent the request and how."""

    user: User
    via: Literal["session", "token"]
    login: LoginSession | None = None
    token: ApiToken | None = None
    session_secret: str | None = None


def get_principal(
    request: Request,
    db: SessionDep,
    settings: SettingsDep,
    bearer: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer_scheme)],
    cookie: Annotated[str | None, Depends(cookie_scheme)],
) -> Principal:
    """Authenticate the request (token first, then the cookie with its CSRF check).

    Raises
    ------
    AuthenticationError
        No credentials, or credentials that are wrong, expired or revoked (401).
    PermissionDeniedError
        A cookie-authenticated change without the session's CSRF token (403).
    """
    if bearer is not None and bearer.credentials:
        return verify_credential(request, db, bearer.credentials, "token")
    if cookie:
        principal = verify_credential(request, db, cookie, "session")
        check_csrf(request, settings, cookie)
        return principal
    raise AuthenticationError(_NO_CREDENTIALS)


_NO_CREDENTIALS = (
    "this endpoint needs authentication: sign in (POST /api/v1/auth/login) or send "
    "an API token as 'Authorization: Bearer <token>'"
)


def check_csrf(request: Request, settings: Settings, cookie: str) -> None:
    """A cookie-authenticated change must carry the session's CSRF token (403 otherwise)."""
    if request.method in _SAFE_METHODS:
        return
    secret = settings.session_secret.get_secret_value()
    if not csrf_matches(secret, cookie, request.headers.get(CSRF_HEADER)):
        raise PermissionDeniedError(
            f"this change needs the session's CSRF token in the {CSRF_HEADER} header "
            "(it is returned by login and kept in the tremorlab_csrf cookie)"
        )


def verify_credential(
    conn: HTTPConnection, db: Session, secret: str, via: Literal["session", "token"]
) -> Principal:
    """Check a credential against the database and remember it for stops (see StopUser)."""
    checked_from_s = time.monotonic()
    if via == "token":
        user, token = user_for_api_token(db, secret)
        principal = Principal(user=user, via="token", token=token)
        expires = token.expires_at
    else:
        user, login = user_for_session(db, secret)
        principal = Principal(user=user, via="session", login=login, session_secret=secret)
        expires = login.expires_at
    stop_credentials(conn).remember(
        secret,
        user_id=user.id,
        username=user.username,
        via=via,
        expires_at=expires,
        checked_from_s=checked_from_s,
    )
    return principal


PrincipalDep = Annotated[Principal, Depends(get_principal)]


def get_current_user(principal: PrincipalDep) -> User:
    return principal.user


CurrentUser = Annotated[User, Depends(get_current_user)]


def stop_credentials(conn: HTTPConnection) -> StopCredentials:
    """The app's remembered credentials (``app.state.stop_credentials``)."""
    remembered: StopCredentials = conn.app.state.stop_credentials
    return remembered


async def get_stop_user(
    request: Request,
    settings: SettingsDep,
    bearer: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer_scheme)],
    cookie: Annotated[str | None, Depends(cookie_scheme)],
) -> StopCredential:
    """Whoever may stop stimulation: any signed-in user, viewers included.

    The credential is checked against the database as for every request, on the stop
    credentials' own threads (never queued behind the shared worker threads). When the
    database does not answer within ``stop_auth_wait_s`` or cannot be reached, a credential
    this server has verified before is accepted from memory: a stop works while the database
    is down. A credential the server has never seen needs the database.
    """
    via: Literal["session", "token"]
    if bearer is not None and bearer.credentials:
        secret, via = bearer.credentials, "token"
    elif cookie:
        secret, via = cookie, "session"
    else:
        raise AuthenticationError(_NO_CREDENTIALS)
    remembered = stop_credentials(request)
    entry = remembered.get(secret)
    check = asyncio.wrap_future(remembered.submit(_verify_for_stop, request, secret, via))
    check.add_done_callback(_retrieved)  # a check left running after the wait may still fail
    if entry is None or entry.via != via:
        # a credential this server has not verified: the database must say (on the stops'
        # own connections, so in milliseconds), but a stop never waits long to be refused
        try:
            result = await asyncio.wait_for(asyncio.shield(check), STOP_FIRST_CHECK_S)
        except TimeoutError:
            raise HTTPException(
                503,
                f"the database did not confirm this credential within {STOP_FIRST_CHECK_S:g} "
                "s, and this server has not verified it before: send the stop again, or use "
                "the dashboard's STOP STIMULATION (it holds a stop key, which needs no "
                "database)",
            ) from None
    else:
        try:
            result = await asyncio.wait_for(asyncio.shield(check), settings.stop_auth_wait_s)
        except (AuthenticationError, PermissionDeniedError):
            raise
        except Exception as err:  # no answer in time, or none at all: a stop must not wait
            log.warning(
                "a stop authorised by a credential verified %.0f s ago: the database %s (%s)",
                time.monotonic() - entry.verified_at_s,
                "did not answer in time" if isinstance(err, TimeoutError) else "failed",
                type(err).__name__,
            )
            result = entry
    if via == "session":
        check_csrf(request, settings, secret)
    return result


def _retrieved(check: "asyncio.Future[StopCredential]") -> None:
    if not check.cancelled():
        check.exception()


def _verify_for_stop(
    request: Request, secret: str, via: Literal["session", "token"]
) -> StopCredential:
    """Check a stop's credential (forgetting it if it is no longer valid)."""
    remembered = stop_credentials(request)
    try:
        with get_store(request).stop_session() as db:
            verify_credential(request, db, secret, via)
    except AuthenticationError:
        remembered.forget(secret)
        raise
    entry = remembered.get(secret)
    if entry is None:  # expired between the check and now
        raise AuthenticationError("the credential has just expired: sign in again")
    return entry


StopUser = Annotated[StopCredential, Depends(get_stop_user)]
StopCredentialsDep = Annotated[StopCredentials, Depends(stop_credentials)]


def require_writer(user: CurrentUser) -> User:
    """Admins and clinicians may change data; viewers may not (403)."""
    if user.role not in (Role.admin, Role.clinician):
        raise PermissionDeniedError(
            f"'{user.username}' is a {user.role.value}: viewers can read but not change anything"
        )
    return user


def require_admin(user: CurrentUser) -> User:
    """Only admins manage users (403)."""
    if user.role != Role.admin:
        raise PermissionDeniedError(
            f"'{user.username}' is a {user.role.value}: only admins can do this"
        )
    return user


WriterUser = Annotated[User, Depends(require_writer)]
AdminUser = Annotated[User, Depends(require_admin)]


@dataclass(frozen=True)
class PageParams:
    limit: int
    offset: int


def page_params(
    limit: Annotated[int, Query(ge=1, le=MAX_PAGE_SIZE, description="Items per page.")] = 50,
    offset: Annotated[int, Query(ge=0, le=MAX_ID, description="Items to skip.")] = 0,
) -> PageParams:
    return PageParams(limit=limit, offset=offset)


PageDep = Annotated[PageParams, Depends(page_params)]
IdPath = Annotated[int, Path(ge=1, le=MAX_ID, description="A record id.")]
