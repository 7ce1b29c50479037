"""Users (admins only) and one's own password."""

from typing import Annotated

from fastapi import APIRouter, Query, status

from tremorlab.api.deps import (
    AdminUser,
    IdPath,
    PageDep,
    PrincipalDep,
    SessionDep,
    StopCredentialsDep,
)
from tremorlab.api.errors import AUTH_ERRORS, error_responses
from tremorlab.api.schemas import (
    Page,
    PasswordChange,
    UserCreate,
    UserPublic,
    UserUpdate,
)
from tremorlab.store import Role, users

__all__ = ["router"]

router = APIRouter(prefix="/users", tags=["users"], responses=AUTH_ERRORS)


@router.get("", response_model=Page[UserPublic], summary="List users")
def list_users(
    db: SessionDep,
    _admin: AdminUser,
    page: PageDep,
    role: Annotated[Role | None, Query()] = None,
    is_active: Annotated[bool | None, Query()] = None,
) -> Page[UserPublic]:
    found = users.list_users(
        db, limit=page.limit, offset=page.offset, role=role, is_active=is_active
    )
    return Page[UserPublic].model_validate(found)


@router.post(
    "",
    response_model=UserPublic,
    status_code=status.HTTP_201_CREATED,
    responses=error_responses(409),
    summary="Create a user",
)
def create_user(body: UserCreate, db: SessionDep, admin: AdminUser) -> UserPublic:
    user = users.create_user(
        db,
        actor=admin,
        username=body.username,
        password=body.password,
        role=body.role,
        full_name=body.full_name,
    )
    return UserPublic.model_validate(user)


@router.post(
    "/me/password",
    response_model=UserPublic,
    summary="Change one's own password (one's other browser sessions end)",
)
def change_password(
    body: PasswordChange, db: SessionDep, principal: PrincipalDep, remembered: StopCredentialsDep
) -> UserPublic:
    user = principal.user
    changed = users.change_password(
        db,
        user=user,
        current_password=body.current_password,
        new_password=body.new_password,
        keep=principal.login,
    )
    remembered.forget_user(user.id)
    return UserPublic.model_validate(changed)


@router.get(
    "/{user_id}", response_model=UserPublic, responses=error_responses(404), summary="A user"
)
def get_user(user_id: IdPath, db: SessionDep, _admin: AdminUser) -> UserPublic:
    return UserPublic.model_validate(users.get_user(db, user_id))


@router.patch(
    "/{user_id}",
    response_model=UserPublic,
    responses=error_responses(404, 409),
    summary="Change a user's name, role, activation or password",
)
def update_user(
    user_id: IdPath,
    body: UserUpdate,
    db: SessionDep,
    admin: AdminUser,
    remembered: StopCredentialsDep,
) -> UserPublic:
    user = users.get_user(db, user_id)
    changed = users.update_user(
        db, actor=admin, user=user, changes=body.model_dump(exclude_unset=True)
    )
    remembered.forget_user(user_id)  # a stop checks the new role and activation afresh
    return UserPublic.model_validate(changed)
