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

A request holds its turn only while it works, not while it waits for the network: it gives
the turn back while it waits for its body to arrive and for the client to take its answer,
and takes one again after. Before, 32 connections that sent a POST's headers and a byte of its
body held every turn for as long as they stayed open (a slow upload over a VPN too), and
``/health`` and every page waited.

Not held: an e-stop and an FES disable (:data:`STOP_PATHS`), whose handlers and dependencies
are asynchronous and use threads and connections of their own; a session's stop ("Stop and
save": stimulation first) and ``/health`` (:data:`UNHELD_PATHS`), a few requests beside the
limit (anyio's 8 spare threads). A WebSocket is not a request here (its sign-in checks run on
asyncio's own threads).
"""

import asyncio
import re
from typing import Any

import anyio.to_thread

__all__ = [
    "REQUEST_LIMIT",
    "STOP_PATHS",
    "UNHELD_PATHS",
    "WORKER_THREADS",
    "RequestLimit",
    "use_worker_threads",
]

REQUEST_LIMIT = 32
WORKER_THREADS = REQUEST_LIMIT + 8
STOP_PATHS = re.compile(r"^/api/v1/live/sessions/[0-9]+/(estop|fes/disable)$")
"""The stop paths (POST): never waiting for a turn."""
UNHELD_PATHS = re.compile(r"^(/health|/api/v1/live/sessions/[0-9]+/stop)$")
"""Also never waiting for a turn: a session's stop (POST) and the health check (GET)."""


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

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        path = scope.get("path", "")
        if scope["type"] != "http" or (
            (scope["method"] == "POST" and STOP_PATHS.match(path)) or UNHELD_PATHS.match(path)
        ):
            await self.app(scope, receive, send)
            return
        if self._turns is None:  # made on the serving loop
            self._turns = asyncio.Semaphore(self.limit)
        turns = self._turns
        held = False

        async def take() -> None:
            nonlocal held
            await turns.acquire()
            held = True

        def give_back() -> None:
            nonlocal held
            if held:
                held = False
                turns.release()

        async def receiving() -> Any:  # the body's next part: no turn while it comes
            give_back()
            try:
                return await receive()
            finally:
                await take()

        async def sending(message: dict[str, Any]) -> None:  # the client takes it: no turn
            if message["type"] != "http.response.body":
                await send(message)
                return
            give_back()
            try:
                await send(message)
            finally:
                if message.get("more_body"):
                    await take()

        await take()
        try:
            await self.app(scope, receiving, sending)
        finally:
            give_back()
