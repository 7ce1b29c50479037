"""Sign-in throttling: repeated failed logins are refused for a while, per username and address.

Password guessing against ``POST /auth/login`` is slowed twice over: after ``max_per_user``
failures for one username within ``window_s`` seconds, and after ``max_per_address`` failures
from one client address (whatever the usernames), further sign-ins for that name or from that
address are refused with 429 and a ``Retry-After`` until enough failures have aged out of the
window. A refused attempt is not checked against the password at all and does not count as
another failure (so ``Retry-After`` tells the truth). A successful sign-in forgets the
username's failures, not the address's: one person's success must not reopen the door for an
address that tried many names.

The counts live in this process's memory (one server process per data directory, as the live
sessions assume); a restart forgets them. Keys are bounded (``max_keys``), so random usernames
cannot grow the table without limit. Behind a reverse proxy the client address is the proxy's
unless uvicorn is told to trust its ``X-Forwarded-For`` (docs/deployment.md).
"""

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable

from tremorlab.store.errors import TooManyAttemptsError

__all__ = ["LoginThrottle"]

log = logging.getLogger(__name__)

_MAX_NAME_CHARS = 128


class LoginThrottle:
    """Failed sign-ins per username and per client address in a sliding window.

    Parameters
    ----------
    max_per_user : int
        Failures of one username within the window that lock it.
    max_per_address : int
        Failures from one address within the window that lock it.
    window_s : float, s
        How long a failure counts.
    clock : callable, monotonic seconds
    max_keys : int
        Most usernames and addresses remembered at once (the oldest are forgotten first).
    """

    def __init__(
        self,
        *,
        max_per_user: int,
        max_per_address: int,
        window_s: float,
        clock: Callable[[], float] = time.monotonic,
        max_keys: int = 10_000,
    ) -> None:
        self.max_per_user = max_per_user
        self.max_per_address = max_per_address
        self.window_s = float(window_s)
        self.clock = clock
        self.max_keys = max_keys
        self._failures: dict[tuple[str, str], deque[float]] = {}
        # sign-ins checked and not yet decided (their password being verified, 0.1-0.3 s):
        # they count against the limit, so that attempts sent at once cannot all pass the check
        # before the first failure is counted (80 at once had 44 passwords tried, limit 5)
        self._pending: dict[tuple[str, str], int] = {}
        self._lock = threading.Lock()

    @staticmethod
    def _keys(username: str, address: str | None) -> tuple[tuple[str, str], tuple[str, str]]:
        return ("user", username[:_MAX_NAME_CHARS]), ("address", address or "unknown")

    def _recent(self, key: tuple[str, str], now: float) -> deque[float]:
        times = self._failures.get(key)
        if times is None:
            return deque()
        while times and times[0] <= now - self.window_s:
            times.popleft()
        if not times:
            del self._failures[key]
        return times

    def _wait_s(self, times: deque[float], limit: int, now: float) -> float:
        """Seconds until fewer than ``limit`` failures remain in the window (0: not locked)."""
        if len(times) < limit:
            return 0.0
        return times[len(times) - limit] + self.window_s - now

    def check(self, username: str, address: str | None) -> None:
        """Refuse a sign-in while the username or the address is locked.

        Raises
        ------
        TooManyAttemptsError
            With the seconds to wait (``retry_after_s``).
        """
        user_key, address_key = self._keys(username, address)
        with self._lock:
            now = self.clock()
            wait_user = self._wait_s(self._recent(user_key, now), self.max_per_user, now)
            wait_address = self._wait_s(self._recent(address_key, now), self.max_per_address, now)
            if wait_user <= 0 and wait_address <= 0:
                full = any(
                    self._pending.get(key, 0) + len(self._recent(key, now)) >= limit
                    for key, limit in (
                        (user_key, self.max_per_user),
                        (address_key, self.max_per_address),
                    )
                )
                if not full:
                    for key in (user_key, address_key):  # until failed/succeeded/abandoned
                        self._pending[key] = self._pending.get(key, 0) + 1
                    return
                # as many attempts in flight as the limit allows: this one waits for them
                raise TooManyAttemptsError(
                    "too many sign-ins of this account or address at once: try again in 1 s",
                    retry_after_s=1,
                )
        retry = max(1, math.ceil(max(wait_user, wait_address)))
        if wait_user >= wait_address:
            what = f"this account ({self.max_per_user} within {self.window_s:g} s)"
        else:
            what = f"this address ({self.max_per_address} within {self.window_s:g} s)"
        raise TooManyAttemptsError(
            f"too many failed sign-ins for {what}: try again in {retry} s",
            retry_after_s=retry,
        )

    def _settle(self, *keys: tuple[str, str]) -> None:  # under the lock: one attempt decided
        for key in keys:
            left = self._pending.get(key, 0) - 1
            if left > 0:
                self._pending[key] = left
            else:
                self._pending.pop(key, None)

    def abandoned(self, username: str, address: str | None) -> None:
        """A checked sign-in that ended undecided (the database unavailable)."""
        with self._lock:
            self._settle(*self._keys(username, address))

    def failed(self, username: str, address: str | None) -> None:
        """Count a failed sign-in of ``username`` from ``address``."""
        user_key, address_key = self._keys(username, address)
        with self._lock:
            self._settle(user_key, address_key)
            now = self.clock()
            n_user = len(self._recent(user_key, now)) + 1
            n_address = len(self._recent(address_key, now)) + 1
            for key in (user_key, address_key):
                self._failures.setdefault(key, deque()).append(now)
            self._bound(now)
        # the username is not logged: people type passwords into the name field
        if n_user == self.max_per_user:
            log.warning("sign-ins of one account locked after %d failures", n_user)
        if n_address == self.max_per_address:
            log.warning("sign-ins from %s locked after %d failures", address_key[1], n_address)

    def succeeded(self, username: str, address: str | None) -> None:
        """Forget the failures of ``username`` (a correct password was given)."""
        user_key, address_key = self._keys(username, address)
        with self._lock:
            self._settle(user_key, address_key)
            self._failures.pop(user_key, None)

    def _bound(self, now: float) -> None:
        if len(self._failures) <= self.max_keys:
            return
        for key in list(self._failures):
            self._recent(key, now)  # drops keys whose failures all aged out
        while len(self._failures) > self.max_keys:
            del self._failures[next(iter(self._failures))]  # the oldest inserted
