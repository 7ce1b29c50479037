"""The credentials a stop can be authorised with when the database cannot be waited for.

An e-stop or an FES disable must work while the database does not answer (a PostgreSQL server
restarting or unreachable, an SQLite file held by a long write). So every credential the server
verifies against the database (an API token, a browser session) is remembered here by its
SHA-256 (the secret itself is never kept), with its user and its own expiry. A stop's
credential is still checked against the database first, on this object's own threads (so it
never queues behind the worker threads the other requests share); only if the database cannot
be reached, or has not answered within ``Settings.stop_auth_wait_s``, is a remembered
credential accepted instead (``tremorlab.api.deps.get_stop_user``).

Every change is also handed to ``on_change`` (the stop listener's mirror, which keeps the same
entries in its own process: :mod:`tremorlab.api.stoplistener`) as a message :meth:`apply`
understands; nothing is sent for a credential checked again unchanged.

A remembered credential is forgotten when a check finds it no longer valid, when this server
logs it out, revokes it or changes its user (role, activation, password), and when its own
expiry passes. A credential revoked elsewhere (``tremorlab tokens revoke``) while the database
is down can therefore still stop stimulation until the database answers again: a stop only
ever makes things safer, and can start nothing.
"""

import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from datetime import datetime
from typing import Any, Literal, TypeVar

from tremorlab.store.credentials import secret_hash
from tremorlab.store.types import as_utc, utcnow

__all__ = ["StopCredential", "StopCredentials"]

T = TypeVar("T")
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class StopCredential:
    """A credential the server has verified: whose, how, until when, and when it was checked."""

    user_id: int
    username: str
    via: Literal["session", "token"]
    expires_at: datetime | None  # the credential's own expiry (UTC); None: none
    verified_at_s: float  # time.monotonic() of the last check against the database


class StopCredentials:
    """Verified credentials by the SHA-256 of their secret (thread-safe; see the module), and
    the threads stops check credentials on (:meth:`submit`; four, so that checks stuck on an
    unresponsive database leave room for more)."""

    def __init__(self) -> None:
        self._by_hash: dict[str, StopCredential] = {}
        self._lock = threading.Lock()
        self._threads: ThreadPoolExecutor | None = None
        self.on_change: Callable[[tuple[Any, ...]], None] | None = None

    def submit(self, fn: Callable[..., T], *args: Any) -> "Future[T]":
        """Run a credential check on the stops' own threads (started on first use)."""
        with self._lock:
            if self._threads is None:
                self._threads = ThreadPoolExecutor(max_workers=4, thread_name_prefix="stop-auth")
            return self._threads.submit(fn, *args)

    def remember(
        self,
        secret: str,
        *,
        user_id: int,
        username: str,
        via: Literal["session", "token"],
        expires_at: datetime | None,
    ) -> StopCredential:
        entry = StopCredential(
            user_id=user_id,
            username=username,
            via=via,
            expires_at=None if expires_at is None else as_utc(expires_at),
            verified_at_s=time.monotonic(),
        )
        key = secret_hash(secret)
        with self._lock:
            before = self._by_hash.get(key)
            self._by_hash[key] = entry
        if before is None or replace(before, verified_at_s=0.0) != replace(
            entry, verified_at_s=0.0
        ):
            self._changed(("remember", key, entry))
        return entry

    def entries(self) -> list[tuple[str, StopCredential]]:
        """Every remembered credential by its hash (to start a mirror)."""
        with self._lock:
            return list(self._by_hash.items())

    def apply(self, message: tuple[Any, ...]) -> None:
        """A change :attr:`on_change` was given, made here (the mirror's side)."""
        kind = message[0]
        if kind == "remember":
            with self._lock:
                self._by_hash[message[1]] = message[2]
        elif kind == "forget_hash":
            self._forget(lambda key, _e: key == message[1])
        elif kind == "forget_user":
            self._forget(lambda _key, e: e.user_id == message[1])

    def _changed(self, message: tuple[Any, ...]) -> None:
        if self.on_change is not None:
            try:
                self.on_change(message)
            except Exception:  # the mirror's loss is the mirror's: the server goes on
                log.exception("the stop listener could not be told of a credential change")

    def get(self, secret: str) -> StopCredential | None:
        """The remembered credential, or None (never seen, forgotten, or past its expiry)."""
        key = secret_hash(secret)
        with self._lock:
            entry = self._by_hash.get(key)
            if entry is not None and entry.expires_at is not None and entry.expires_at <= utcnow():
                del self._by_hash[key]
                return None
        return entry

    def forget(self, secret: str) -> None:
        self.forget_hash(secret_hash(secret))

    def forget_hash(self, token_hash: str) -> None:
        self._forget(lambda key, _e: key == token_hash)
        self._changed(("forget_hash", token_hash))

    def forget_user(self, user_id: int) -> None:
        """Forget every credential of one user (their role, activation or password changed)."""
        self._forget(lambda _key, e: e.user_id == user_id)
        self._changed(("forget_user", user_id))

    def _forget(self, which: Callable[[str, StopCredential], bool]) -> None:
        with self._lock:
            for key in [k for k, e in self._by_hash.items() if which(k, e)]:
                del self._by_hash[key]

    def close(self) -> None:
        """End the check threads (one stuck on the database is not waited for); the next
        :meth:`submit` starts new ones."""
        with self._lock:
            threads, self._threads = self._threads, None
        if threads is not None:
            threads.shutdown(wait=False, cancel_futures=True)

    def __len__(self) -> int:
        with self._lock:
            return len(self._by_hash)
