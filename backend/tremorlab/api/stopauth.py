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
understands, in the order the changes were made (it is called under the lock, so it must only
queue the message); a credential checked again unchanged is sent again at most once a minute,
so that the mirror can refuse one the server has not checked for ``max_age_s``.

A remembered credential is forgotten when a check finds it no longer valid, when this server
logs it out, revokes it or changes its user (role, activation, password), and when its own
expiry passes. A check that read the database before such a forget cannot bring it back (a
forget is remembered for an hour, and a check says when it began). A credential revoked
elsewhere (``tremorlab tokens revoke``) while the database is down can still stop stimulation
on the main port until the database answers again, and on the stop listener for at most its
``max_age_s`` after the server last checked it: a stop only ever makes things safer, and can
start nothing.

The running sessions' stop keys (``LiveManager.issue_stop_key``: a key that stops one session
without a sign-in) are mirrored the same way, by their SHA-256 with their session and holder,
so that the stop listener takes them too: :meth:`remember_stop_key` when one is issued,
:meth:`forget_stop_keys` when one is dropped or its session ends. They need no recent check: a
key is valid exactly as long as the server keeps it.
"""

import logging
import math
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from datetime import datetime
from typing import Any, Literal, TypeVar

from tremorlab.clock import as_utc, utcnow
from tremorlab.digests import secret_hash

__all__ = ["StopCredential", "StopCredentials"]

T = TypeVar("T")
log = logging.getLogger(__name__)
_REFRESH_S = 60.0  # an unchanged entry is sent to the mirror again at most this often
_TOMBSTONE_S = 3600.0  # a forget outlives any check that began before it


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
        self._sent_at: dict[str, float] = {}  # when each entry was last handed to on_change
        # forgets (time.monotonic()) that a check begun earlier must not undo
        self._forgotten: dict[str, float] = {}
        self._forgotten_users: dict[int, float] = {}
        # the running sessions' stop keys: SHA-256 of the key -> (session id, holder's name)
        self._stop_keys: dict[str, tuple[int, str]] = {}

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
        checked_from_s: float,
    ) -> StopCredential | None:
        """Remember a credential a check found valid; ``checked_from_s`` is when the check
        began (``time.monotonic()``). None if it was forgotten after that (not remembered)."""
        now = time.monotonic()
        entry = StopCredential(
            user_id=user_id,
            username=username,
            via=via,
            expires_at=None if expires_at is None else as_utc(expires_at),
            verified_at_s=now,
        )
        key = secret_hash(secret)
        with self._lock:
            if (
                max(
                    self._forgotten.get(key, -math.inf),
                    self._forgotten_users.get(user_id, -math.inf),
                )
                >= checked_from_s
            ):
                return None
            before = self._by_hash.get(key)
            self._by_hash[key] = entry
            changed = before is None or replace(before, verified_at_s=0.0) != replace(
                entry, verified_at_s=0.0
            )
            if changed or now - self._sent_at.get(key, -math.inf) > _REFRESH_S:
                self._sent_at[key] = now
                self._changed(("remember", key, entry))
        return entry

    def start_mirror(self, send: Callable[[tuple[Any, ...]], None]) -> None:
        """Hand every remembered credential, then every change, to ``send`` (in order; it is
        called under the lock, so it must only queue)."""
        with self._lock:
            self.on_change = send
            now = time.monotonic()
            for key, entry in self._by_hash.items():
                self._sent_at[key] = now
                self._changed(("remember", key, entry))
            for key, (session_id, holder) in self._stop_keys.items():
                self._changed(("stop_key", key, session_id, holder))

    def stop_mirror(self) -> None:
        with self._lock:
            self.on_change = None

    def apply(self, message: tuple[Any, ...]) -> None:
        """A change :attr:`on_change` was given, made here (the mirror's side)."""
        kind = message[0]
        if kind == "remember":
            with self._lock:
                self._by_hash[message[1]] = message[2]
        elif kind == "forget_hash":
            with self._lock:
                self._by_hash.pop(message[1], None)
        elif kind == "forget_user":
            with self._lock:
                self._drop_user(message[1])
        elif kind == "stop_key":
            with self._lock:
                self._stop_keys[message[1]] = (message[2], message[3])
        elif kind == "forget_stop_keys":
            with self._lock:
                for key in message[1]:
                    self._stop_keys.pop(key, None)

    # -- stop keys ------------------------------------------------------------------------------
    def remember_stop_key(self, key_hash: str, *, session_id: int, holder: str) -> None:
        """A stop key of ``session_id`` issued to ``holder`` (by its SHA-256)."""
        with self._lock:
            self._stop_keys[key_hash] = (session_id, holder)
            self._changed(("stop_key", key_hash, session_id, holder))

    def forget_stop_keys(self, key_hashes: Iterable[str]) -> None:
        """Stop keys dropped, or of a session that has ended (by their SHA-256)."""
        hashes = tuple(key_hashes)
        if not hashes:
            return
        with self._lock:
            for key in hashes:
                self._stop_keys.pop(key, None)
            self._changed(("forget_stop_keys", hashes))

    def stop_key_holder(self, session_id: int, key: str) -> str | None:
        """Whom ``key`` was issued to, if it is a stop key of the running ``session_id``."""
        with self._lock:
            entry = self._stop_keys.get(secret_hash(key))
        return entry[1] if entry is not None and entry[0] == session_id else None

    def _changed(self, message: tuple[Any, ...]) -> None:  # under the lock
        if self.on_change is not None:
            try:
                self.on_change(message)
            except Exception:  # the mirror's loss is the mirror's: the server goes on
                log.exception("the stop listener could not be told of a credential change")

    def get(self, secret: str, *, max_age_s: float | None = None) -> StopCredential | None:
        """The remembered credential, or None (never seen, forgotten, past its expiry, or,
        with ``max_age_s``, not checked by the server for that long)."""
        key = secret_hash(secret)
        with self._lock:
            entry = self._by_hash.get(key)
            if entry is not None and entry.expires_at is not None and entry.expires_at <= utcnow():
                del self._by_hash[key]
                return None
        if entry is None or max_age_s is None:
            return entry
        return entry if time.monotonic() - entry.verified_at_s <= max_age_s else None

    def forget(self, secret: str) -> None:
        self.forget_hash(secret_hash(secret))

    def forget_hash(self, token_hash: str) -> None:
        with self._lock:
            self._by_hash.pop(token_hash, None)
            self._sent_at.pop(token_hash, None)
            self._forgotten[token_hash] = self._tombstone()
            self._changed(("forget_hash", token_hash))

    def forget_user(self, user_id: int) -> None:
        """Forget every credential of one user (their role, activation or password changed)."""
        with self._lock:
            self._drop_user(user_id)
            self._forgotten_users[user_id] = self._tombstone()
            self._changed(("forget_user", user_id))

    def _drop_user(self, user_id: int) -> None:  # under the lock
        for key in [k for k, e in self._by_hash.items() if e.user_id == user_id]:
            del self._by_hash[key]
            self._sent_at.pop(key, None)

    def _tombstone(self) -> float:  # under the lock: now, after dropping those over an hour old
        now = time.monotonic()
        self._forgotten = {k: t for k, t in self._forgotten.items() if now - t <= _TOMBSTONE_S}
        self._forgotten_users = {
            k: t for k, t in self._forgotten_users.items() if now - t <= _TOMBSTONE_S
        }
        return now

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
