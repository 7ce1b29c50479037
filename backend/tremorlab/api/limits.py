"""How many HTTP requests the server serves at once; the stop paths are never held.

FastAPI runs a request's synchronous dependencies, its handler and the validation of its
answer on anyio's worker threads, one hop after another, and a request keeps its database
connection from its authentication to its end. With more requests at once than worker threads,
every thread could wait for a connection while every connection waited for a thread: nothing
moved until the pool's timeout (a hundred requests at once: 60 s, 80 answered 503). So at most
:data:`REQUEST_LIMIT` requests run at once, the others wait their turn on the event loop
(holding neither a thread nor a connection), and anyio has :data:`WORKER_THREADS`, more than
that: a running request's next hop always finds a thread. The database pools hold more
connections than that too (``tremorlab.store.db.POOL_CONNECTIONS``).

Not held: an e-stop and an FES disable (:data:`STOP_PATHS`), whose handlers and dependencies
are asynchronous and use threads and connections of their own. A WebSocket is not a request
here (its sign-in checks run on asyncio's own threads).
"""

import asyncio
import re
from typing import Any

import anyio.to_thread

__all__ = ["REQUEST_LIMIT", "STOP_PATHS", "WORKER_THREADS", "RequestLimit", "use_worker_threads"]

REQUEST_LIMIT = 32
WORKER_THREADS = REQUEST_LIMIT + 8
STOP_PATHS = re.compile(r"^/api/v1/live/sessions/[0-9]+/(estop|fes/disable)$")
"""The stop paths (POST): never waiting for a turn."""


def use_worker_threads() -> None:
    """Give anyio at least :data:`WORKER_THREADS` worker threads (call on the event loop)."""
    limiter = anyio.to_thread.current_default_thread_limiter()
    limiter.total_tokens = max(limiter.total_tokens, WORKER_THREADS)


class RequestLimit:
    """ASGI middleware: at most ``limit`` HTTP requests at once, but the stop paths."""

    def __init__(self, app: Any, *, limit: int = REQUEST_LIMIT) -> None:
        self.app = app
        self.limit = limit
        self._turns: asyncio.Semaphore | None = None
        self.waiting = 0  # requests waiting for their turn now

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http" or (
            scope["method"] == "POST" and STOP_PATHS.match(scope["path"])
        ):
            await self.app(scope, receive, send)
            return
        if self._turns is None:  # made on the serving loop
            self._turns = asyncio.Semaphore(self.limit)
        self.waiting += 1
        try:
            await self._turns.acquire()
        finally:
            self.waiting -= 1
        try:
            await self.app(scope, receive, send)
        finally:
            self._turns.release()
