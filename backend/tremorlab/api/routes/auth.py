"""Browser sign-in: ``POST /auth/login`` sets the session cookie; ``/auth/logout`` ends it."""

from datetime import datetime

from fastapi import APIRouter, Request, Response, status

from tremorlab.api.deps import (
    CSRF_COOKIE,
    SESSION_COOKIE,
    PrincipalDep,
    SessionDep,
    SettingsDep,
    StopCredentialsDep,
)
from tremorlab.api.errors import AUTH_ERRORS, error_responses
from tremorlab.api.schemas import LoginRequest, LoginResponse, MeResponse, UserPublic
from tremorlab.api.throttle import LoginThrottle
from tremorlab.config import Settings
from tremorlab.store import credentials
from tremorlab.store.errors import AuthenticationError

__all__ = ["router"]

router = APIRouter(prefix="/auth", tags=["auth"])


def _set_cookies(
    response: Response, settings: Settings, secret: str, csrf: str, expires_at: datetime
) -> None:
    common = {
        "max_age": settings.session_ttl_s,
        "expires": expires_at,
        "path": "/",
        "secure": settings.secure_cookies,
        "samesite": "strict",
    }
    response.set_cookie(SESSION_COOKIE, secret, httponly=True, **common)  # type: ignore[arg-type]
    response.set_cookie(CSRF_COOKIE, csrf, httponly=False, **common)  # type: ignore[arg-type]


@router.post(
    "/login",
    response_model=LoginResponse,
    responses=error_responses(401, 422, 429, 503),
    summary="Sign in: sets the HttpOnly session cookie and returns the CSRF token",
)
def login(
    body: LoginRequest,
    request: Request,
    response: Response,
    db: SessionDep,
    settings: SettingsDep,
) -> LoginResponse:
    """Repeated failures lock the username and the client address for a while (429 with
    ``Retry-After``; TREMORLAB_LOGIN_MAX_FAILURES, ..._PER_ADDRESS, TREMORLAB_LOGIN_WINDOW_S)."""
    throttle: LoginThrottle = request.app.state.login_throttle
    address = request.client.host if request.client else None
    throttle.check(body.username, address)  # counted as in flight until decided below
    try:
        user = credentials.authenticate_password(db, username=body.username, password=body.password)
    except AuthenticationError:
        throttle.failed(body.username, address)
        raise
    except BaseException:
        throttle.abandoned(body.username, address)
        raise
    throttle.succeeded(body.username, address)
    login_session, secret = credentials.start_login_session(
        db, user=user, ttl_s=settings.session_ttl_s, user_agent=request.headers.get("user-agent")
    )
    csrf = credentials.csrf_token(settings.session_secret.get_secret_value(), secret)
    _set_cookies(response, settings, secret, csrf, login_session.expires_at)
    return LoginResponse(
        user=UserPublic.model_validate(user), csrf_token=csrf, expires_at=login_session.expires_at
    )


@router.post(
    "/logout",
    status_code=status.HTTP_204_NO_CONTENT,
    response_class=Response,
    responses=AUTH_ERRORS,
    summary="Sign out: ends the browser session and clears its cookies",
)
def logout(
    principal: PrincipalDep,
    db: SessionDep,
    settings: SettingsDep,
    remembered: StopCredentialsDep,
) -> Response:
    if principal.login is not None:
        credentials.end_login_session(db, login=principal.login)
        remembered.forget_hash(principal.login.token_hash)
    response = Response(status_code=status.HTTP_204_NO_CONTENT)
    for name in (SESSION_COOKIE, CSRF_COOKIE):
        response.delete_cookie(name, path="/", secure=settings.secure_cookies, samesite="strict")
    return response


@router.get(
    "/me",
    response_model=MeResponse,
    responses=AUTH_ERRORS,
    summary="Who the request is authenticated as",
)
def me(principal: PrincipalDep, settings: SettingsDep) -> MeResponse:
    csrf = None
    if principal.session_secret is not None:
        csrf = credentials.csrf_token(
            settings.session_secret.get_secret_value(), principal.session_secret
        )
    return MeResponse(
        user=UserPublic.model_validate(principal.user), auth=principal.via, csrf_token=csrf
    )
