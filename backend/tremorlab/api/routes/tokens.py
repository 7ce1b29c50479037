"""API tokens for other tools: create (shown once), list, revoke."""

from typing import Annotated

from fastapi import APIRouter, Query, status

from tremorlab.api.deps import (
    CurrentUser,
    IdPath,
    PageDep,
    SessionDep,
    StopCredentialsDep,
    WriterUser,
)
from tremorlab.api.errors import AUTH_ERRORS, error_responses
from tremorlab.api.schemas import Page, TokenCreate, TokenCreated, TokenPublic
from tremorlab.api.schemas.common import MAX_ID
from tremorlab.store import NotFoundError, PermissionDeniedError, Role, credentials, users

__all__ = ["router"]

router = APIRouter(prefix="/tokens", tags=["tokens"], responses=AUTH_ERRORS)


@router.get("", response_model=Page[TokenPublic], summary="List API tokens")
def list_tokens(
    db: SessionDep,
    user: CurrentUser,
    page: PageDep,
    user_id: Annotated[
        int | None, Query(ge=1, le=MAX_ID, description="Admins: another user's.")
    ] = None,
) -> Page[TokenPublic]:
    """One's own tokens; admins see everyone's, or one user's with ``user_id``."""
    if user.role != Role.admin:
        if user_id not in (None, user.id):
            raise PermissionDeniedError("only admins can list another user's tokens")
        user_id = user.id
    found = credentials.list_api_tokens(db, user_id=user_id, limit=page.limit, offset=page.offset)
    return Page[TokenPublic].model_validate(found)


@router.post(
    "",
    response_model=TokenCreated,
    status_code=status.HTTP_201_CREATED,
    responses=error_responses(404),
    summary="Create an API token (the token is in the answer, once)",
)
def create_token(body: TokenCreate, db: SessionDep, user: WriterUser) -> TokenCreated:
    owner = user
    if body.user_id is not None and body.user_id != user.id:
        if user.role != Role.admin:
            raise PermissionDeniedError("only admins can make tokens for another user")
        owner = users.get_user(db, body.user_id)
    token, secret = credentials.create_api_token(
        db, actor=user, user=owner, label=body.label, expires_at=body.expires_at
    )
    return TokenCreated.model_validate(
        {**TokenPublic.model_validate(token).model_dump(), "token": secret}
    )


@router.delete(
    "/{token_id}",
    response_model=TokenPublic,
    responses=error_responses(404),
    summary="Revoke an API token",
)
def revoke_token(
    token_id: IdPath, db: SessionDep, user: CurrentUser, remembered: StopCredentialsDep
) -> TokenPublic:
    """Revoke one of one's own tokens (admins: anyone's). Revoking twice is harmless."""
    token = credentials.get_api_token(db, token_id)
    if token.user_id != user.id and user.role != Role.admin:
        # the same answer as for no token: another user's token ids are not to be probed
        raise NotFoundError(f"there is no API token {token_id}")
    revoked = credentials.revoke_api_token(db, actor=user, token=token)
    remembered.forget_hash(revoked.token_hash)
    return TokenPublic.model_validate(revoked)
