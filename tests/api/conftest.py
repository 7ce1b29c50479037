"""Fixtures of the API tests: the real app on a real (SQLite) store, and three users.

Each test gets a clean database and an admin, a clinician and a viewer, each with an API token.
"""

import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import pytest
from fastapi import FastAPI

from tests.store.dbfixtures import (  # noqa: F401  (fixtures)
    _cheap_password_hashing,
    open_test_store,
    postgres_schema_url,
    wipe,
)
from tremorlab.api.app import create_app
from tremorlab.config import Settings
from tremorlab.store import Role, Store, credentials, users
from tremorlab.store.models import User

with warnings.catch_warnings():  # starlette asks for httpx2, which is not a dependency
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

PASSWORD = "a long password"
SECRET = "test-secret-" + "x" * 32


@dataclass(frozen=True)
class Actor:
    user: User
    token: str

    @property
    def headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"}


@pytest.fixture(scope="session")
def api_store(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Store:
    return open_test_store("sqlite", tmp_path_factory.mktemp("api"), request)


def make_settings(store: Store, **overrides: Any) -> Settings:
    return Settings(
        data_dir=store.recordings_dir.parent,
        session_secret=SECRET,  # type: ignore[arg-type]
        **overrides,
    )


@pytest.fixture
def store(api_store: Store) -> Store:
    wipe(api_store)
    return api_store


@pytest.fixture
def app(store: Store) -> FastAPI:
    return create_app(make_settings(store), store=store)


@pytest.fixture
def client(app: FastAPI) -> Iterator[TestClient]:
    with TestClient(app) as c:
        yield c


@pytest.fixture
def actors(store: Store) -> dict[str, Actor]:
    out = {}
    with store.session() as db:
        for role in Role:
            user = users.create_user(
                db, actor=None, username=role.value, password=PASSWORD, role=role
            )
            _, token = credentials.create_api_token(db, actor=None, user=user, label="tests")
            out[role.value] = Actor(user, token)
    return out


@pytest.fixture
def admin(actors: dict[str, Actor]) -> Actor:
    return actors["admin"]


@pytest.fixture
def clinician(actors: dict[str, Actor]) -> Actor:
    return actors["clinician"]


@pytest.fixture
def viewer(actors: dict[str, Actor]) -> Actor:
    return actors["viewer"]
