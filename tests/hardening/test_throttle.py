"""Sign-in throttling: per username and per client address, 429 with one sentence and a
Retry-After that tells the truth; a throttled attempt never reaches the password check."""

import pytest
from fastapi import FastAPI

from tests.api.conftest import PASSWORD, TestClient
from tremorlab.api.throttle import LoginThrottle
from tremorlab.config import Settings
from tremorlab.store.errors import TooManyAttemptsError

LOGIN = "/api/v1/auth/login"


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def clock(app: FastAPI) -> Clock:
    c = Clock()
    app.state.login_throttle = LoginThrottle(
        max_per_user=3, max_per_address=5, window_s=60, clock=c
    )
    return c


def _login(client: TestClient, username: str, password: str) -> tuple[int, dict[str, str], str]:
    r = client.post(LOGIN, json={"username": username, "password": password})
    return r.status_code, dict(r.headers), r.json().get("detail", "")


@pytest.mark.usefixtures("actors")
def test_a_username_is_locked_after_repeated_failures(client: TestClient, clock: Clock) -> None:
    for _ in range(3):
        assert _login(client, "clinician", "wrong password")[0] == 401
        clock.t += 10  # failures at 1000, 1010, 1020
    clock.t = 1025.0
    status, headers, detail = _login(client, "clinician", PASSWORD)  # even the right password
    assert status == 429
    assert detail == "too many failed sign-ins for this account (3 within 60 s): try again in 35 s"
    assert headers["retry-after"] == "35"  # the first failure leaves the window at 1060
    assert "tremorlab_session" not in client.cookies
    clock.t = 1059.5
    assert _login(client, "clinician", PASSWORD)[0] == 429
    clock.t = 1060.0
    assert _login(client, "clinician", PASSWORD)[0] == 200


@pytest.mark.usefixtures("actors")
def test_the_username_lock_holds_from_every_address(app: FastAPI, clock: Clock) -> None:
    with TestClient(app, client=("10.0.0.1", 1)) as a, TestClient(app, client=("10.0.0.2", 1)) as b:
        for _ in range(3):
            assert _login(a, "admin", "wrong password")[0] == 401
        assert _login(b, "admin", PASSWORD)[0] == 429
        assert _login(b, "viewer", PASSWORD)[0] == 200  # other accounts are not affected


@pytest.mark.usefixtures("actors")
def test_an_address_is_locked_after_failures_over_many_usernames(
    app: FastAPI, clock: Clock
) -> None:
    with TestClient(app, client=("10.0.0.9", 1)) as a, TestClient(app, client=("10.0.0.8", 1)) as b:
        for k in range(5):
            assert _login(a, f"guess{k}", "wrong password")[0] == 401
        status, headers, detail = _login(a, "viewer", PASSWORD)
        assert status == 429 and headers["retry-after"] == "60"
        assert detail.startswith("too many failed sign-ins for this address (5 within 60 s)")
        assert _login(b, "viewer", PASSWORD)[0] == 200  # another address signs in as usual


@pytest.mark.usefixtures("actors")
def test_a_success_forgets_the_usernames_failures(client: TestClient, clock: Clock) -> None:
    for _ in range(2):
        assert _login(client, "viewer", "wrong password")[0] == 401
    assert _login(client, "viewer", PASSWORD)[0] == 200
    for _ in range(2):
        assert _login(client, "viewer", "wrong password")[0] == 401
    assert _login(client, "viewer", PASSWORD)[0] == 200


@pytest.mark.usefixtures("actors")
def test_throttled_attempts_are_not_checked_nor_counted(
    client: TestClient, clock: Clock, admin: object
) -> None:
    for _ in range(3):
        _login(client, "clinician", "wrong password")
    for _ in range(10):  # hammering while locked does not extend the lock
        assert _login(client, "clinician", "wrong password")[0] == 429
    clock.t += 60
    assert _login(client, "clinician", PASSWORD)[0] == 200
    headers = {"Authorization": f"Bearer {admin.token}"}  # type: ignore[attr-defined]
    audit = client.get("/api/v1/audit", params={"action": "login_failed"}, headers=headers)
    assert audit.json()["total"] == 3  # only the real checks are audited


def test_the_throttle_follows_the_settings(store: object) -> None:
    from tests.api.conftest import make_settings
    from tremorlab.api.app import create_app

    settings = make_settings(store, login_max_failures=7, login_window_s=42)  # type: ignore[arg-type]
    throttle = create_app(settings, store=store).state.login_throttle  # type: ignore[arg-type]
    assert (throttle.max_per_user, throttle.max_per_address, throttle.window_s) == (7, 20, 42)
    assert Settings().login_max_failures == 5


def test_the_window_slides_and_the_table_stays_bounded() -> None:
    clock = Clock()
    t = LoginThrottle(max_per_user=2, max_per_address=1000, window_s=10, clock=clock, max_keys=50)
    t.failed("u", "a")
    clock.t += 6
    t.failed("u", "a")
    with pytest.raises(TooManyAttemptsError) as err:
        t.check("u", "b")
    assert err.value.retry_after_s == 4
    clock.t += 4
    t.check("u", "b")  # the first failure aged out: one left in the window
    for k in range(500):
        t.failed(f"random-{k}", f"addr-{k}")
    assert len(t._failures) <= 50


def test_attempts_in_flight_count_against_the_limit() -> None:
    """Sign-ins sent at once all passed the check before the first failure was counted (80 at
    once: 44 passwords tried where the limit is 5): a checked attempt counts until decided."""
    clock = Clock()
    t = LoginThrottle(max_per_user=3, max_per_address=100, window_s=60, clock=clock)
    for _ in range(3):
        t.check("u", "a")  # three passwords being verified at once
    with pytest.raises(TooManyAttemptsError, match="at once: try again in 1 s"):
        t.check("u", "a")
    t.abandoned("u", "a")  # one ended undecided (the database): its place is free again
    t.check("u", "a")
    for _ in range(3):
        t.failed("u", "a")
    with pytest.raises(TooManyAttemptsError, match="this account"):  # locked, as before
        t.check("u", "a")
    assert t._pending == {}
    t.check("v", "a")
    t.succeeded("v", "a")
    assert t._pending == {}
