"""The stop listener: e-stop and FES disable on a port of their own, in a process of their own.

Why: under load the server process is busy (its event loop sends every viewer's updates, its
threads relay every session's), and it runs under the normal scheduler while the sessions'
readers run real-time, so a stop request sent to the main port waits for it: bench/live.py
measured e-stops of up to 99 ms beside 16 x 100 Hz with 20 viewers on two cores (target 50).
The stop listener is a small process whose event loop runs under SCHED_FIFO just below the
sessions' readers (9: ahead of the server and everything else under the normal scheduler, never
ahead of the per-sample work) and serves only

    POST /api/v1/live/sessions/{id}/estop
    POST /api/v1/live/sessions/{id}/fes/disable

(the main port's paths), reaching each session's process directly through its stop socket
(:func:`tremorlab.live.stopsocket.stop_through_socket`), not through the server process.

Who may stop: as on the main port, any signed-in user, with an API token or the browser
session (and its CSRF token), or the holder of one of the session's stop keys (in
``X-TremorLab-Stop-Key``). The listener has no database: the server mirrors to it every
credential it has verified and every one it forgets, and every stop key with its end
(:class:`~tremorlab.api.stopauth.StopCredentials`), and it accepts a credential the server has
checked within the last ``MIRROR_MAX_AGE_S`` (the dashboard's session is checked every few
seconds) and a stop key the server holds; any other gets 401 and should use the main port, as
should a stop the session's process does not answer (503: the main port then ends that
process). Pages of the server itself may call it across ports:
preflights and answers carry CORS headers for an origin on the listener's host with the
server's own port (or a default port, behind a proxy), no other; the CSRF token still guards
every cookie-borne stop.

The dashboard sends each e-stop here and to the main port at once; API clients may do the same
(``GET /api/v1/live/stop-listener`` says the port). If the listener cannot start (its port
taken), the server logs it and runs without it.
"""

import asyncio
import contextlib
import json
import logging
import multiprocessing
import multiprocessing.connection
import queue
import signal
import socket
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal
from urllib.parse import urlsplit

from starlette.requests import cookie_parser

from tremorlab.api.cookies import CSRF_HEADER, SESSION_COOKIE, STOP_KEY_HEADER
from tremorlab.api.stopauth import StopCredentials
from tremorlab.digests import csrf_matches
from tremorlab.errors import DeviceError
from tremorlab.live.stopsocket import stop_through_socket
from tremorlab.scheduling import try_realtime

__all__ = ["StopListener"]

log = logging.getLogger(__name__)

API = "/api/v1/live/sessions/"
MIRROR_MAX_AGE_S = 600.0  # a mirrored credential the server has not checked for longer: refused
_ACTIONS: dict[str, Literal["estop", "disable_fes"]] = {
    "estop": "estop",
    "fes/disable": "disable_fes",
}


class StopListener:
    """The listener's process, from the server's side: start, mirror credentials, stop.

    Parameters
    ----------
    host, port : where it listens (the server's host; by default the server's port + 1)
    page_port : the server's own port: CORS is for its pages (and a proxy's default ports)
    socket_dir : the live sessions' stop sockets (``<session id>.sock``)
    session_secret : the key CSRF tokens are checked with
    priority : SCHED_FIFO priority of its event loop (0: normal)
    credentials : the server's remembered credentials, mirrored from now on
    """

    def __init__(
        self,
        *,
        host: str,
        port: int,
        socket_dir: Path,
        session_secret: str,
        priority: int,
        credentials: StopCredentials,
        page_port: int | None = None,
        start_timeout_s: float = 30.0,
    ) -> None:
        self.host, self.port = host, port
        self.page_port = page_port
        self.socket_dir = socket_dir
        self._secret = session_secret
        self.priority = priority
        self.credentials = credentials
        self.start_timeout_s = start_timeout_s
        self._proc: Any = None
        self._conn: multiprocessing.connection.Connection | None = None
        # credential changes, queued in order under the credentials' lock, sent by _sender
        self._queue: queue.SimpleQueue[tuple[Any, ...] | None] = queue.SimpleQueue()
        self._waiter: threading.Thread | None = None
        self._stopping = False
        # orders stop() against the waiter taking up a listener that has just started
        self._state_lock = threading.Lock()

    def start(self) -> None:
        """Spawn the process; a thread waits for it to listen, then starts the mirror (the
        server does not wait: until then, and if it cannot listen, stops use the main port)."""
        ctx = multiprocessing.get_context("spawn")
        ours, theirs = ctx.Pipe(duplex=True)
        self._proc = ctx.Process(
            target=_listener_main,
            args=(
                theirs,
                self.host,
                self.port,
                str(self.socket_dir),
                self._secret,
                self.priority,
                self.page_port,
            ),
            name="tremorlab-stop-listener",
            daemon=True,
        )
        self._proc.start()
        theirs.close()
        self._waiter = threading.Thread(
            target=self._until_ready, args=(ours,), name="stop-listener-start", daemon=True
        )
        self._waiter.start()

    def _until_ready(self, ours: multiprocessing.connection.Connection) -> None:
        try:
            ready = ours.poll(self.start_timeout_s)
            answer = ours.recv() if ready else ("error", "it did not start in time")
        except (EOFError, OSError):
            answer = ("error", "its process ended")
        with self._state_lock:
            if self._stopping:  # stopped before it listened (or before this thread saw it)
                ours.close()
                return
            if answer[0] == "ready":
                self.port = int(answer[1])
                self._conn = ours
        if answer[0] != "ready":
            log.warning(
                "the stop listener is off (%s:%s): %s; stops use the main port",
                self.host,
                self.port,
                answer[1],
            )
            ours.close()
            return
        threading.Thread(
            target=self._sender, args=(ours,), name="stop-listener-mirror", daemon=True
        ).start()
        self.credentials.start_mirror(self._queue.put)  # what is remembered, then each change
        log.info("stop listener on %s:%s", self.host, self.port)

    def _sender(self, conn: multiprocessing.connection.Connection) -> None:
        while (message := self._queue.get()) is not None:
            try:
                conn.send(message)
            except (OSError, ValueError):  # the listener has gone: stop mirroring to it
                if not self._stopping:  # (during stop(): its pipe has just been closed)
                    log.error("the stop listener has ended; stops use the main port")
                self.credentials.stop_mirror()
                return

    @property
    def running(self) -> bool:
        return self._conn is not None and self._proc is not None and self._proc.is_alive()

    def stop(self) -> None:
        with self._state_lock:
            self._stopping = True
            taken_up = self._conn is not None
        if self._proc is not None and not taken_up and self._proc.is_alive():
            # not taken up yet (its process still imports, seconds on a slow machine): no stop
            # can have reached it through the server's mirror, so it ends now rather than
            # after it has started
            self._proc.kill()
        if self._waiter is not None:
            self._waiter.join(self.start_timeout_s)
        self.credentials.stop_mirror()
        self._queue.put(None)
        conn, self._conn = self._conn, None
        if conn is not None:
            conn.close()  # the listener ends when its pipe closes
        if self._proc is not None:
            self._proc.join(timeout=5)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(timeout=5)


# --- the listener's process ---------------------------------------------------------------------
def _listener_main(
    conn: multiprocessing.connection.Connection,
    host: str,
    port: int,
    socket_dir: str,
    session_secret: str,
    priority: int,
    page_port: int | None,
) -> None:
    import uvicorn

    # Ctrl-C in a terminal reaches the whole process group: the listener serves on until the
    # server, which stops every session first, ends it (uvicorn would otherwise shut it down
    # and re-raise the signal). SIGTERM ends it at once, as the default does.
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    class Server(uvicorn.Server):
        @contextlib.contextmanager
        def capture_signals(self) -> Iterator[None]:
            yield

    try:
        sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        sock.listen(32)  # from here connections queue, while uvicorn loads what it needs
    except OSError as err:
        conn.send(("error", f"cannot listen there ({err.strerror or err})"))
        return
    credentials = StopCredentials()
    app = _StopApp(credentials, Path(socket_dir), session_secret, page_port)
    server = Server(
        uvicorn.Config(
            app,
            log_level="warning",
            lifespan="off",
            access_log=False,
            # uvicorn counts open connections here, not requests: idle ones are closed by
            # _timed_protocol within 2 HEAD_TIMEOUT_S, so only many at once can fill it
            limit_concurrency=LISTENER_CONNECTIONS,
            timeout_keep_alive=HEAD_TIMEOUT_S,
            http=_timed_protocol(),
            ws="none",  # HTTP stops only
        )
    )

    def mirror() -> None:  # the server's credential changes; its pipe's end ends the listener
        while True:
            try:
                credentials.apply(conn.recv())
            except (EOFError, OSError):
                server.should_exit = True
                return

    try_realtime(priority)  # this thread runs the event loop; never raises
    threading.Thread(target=mirror, name="stop-listener-mirror", daemon=True).start()
    conn.send(("ready", sock.getsockname()[1]))
    server.run(sockets=[sock])


HEAD_TIMEOUT_S = 2
"""How often the listener checks that each connection has sent a whole request (its headers and
body) since the last check, closing it if not (so within 2 to 4 s), and how long a kept-alive
one may stay idle. Before, 31 connections that sent part of a
request and nothing more (a port scanner, a monitoring probe) filled the listener's 32 and
every e-stop through it answered 503, for as long as they stayed open."""

LISTENER_CONNECTIONS = 256
"""The most connections the listener keeps open at once."""


def _timed_protocol() -> type[asyncio.Protocol]:
    """uvicorn's h11 protocol, which closes a connection that has sent no whole request between
    two checks :data:`HEAD_TIMEOUT_S` apart (uvicorn has no such timeout: a request begun and never
    finished held its connection for ever)."""
    from uvicorn.protocols.http.h11_impl import H11Protocol

    class TimedH11(H11Protocol):
        _timer: asyncio.TimerHandle | None = None

        def connection_made(self, transport: Any) -> None:
            super().connection_made(transport)
            self._arm()

        def _arm(self) -> None:
            self._timer = self.loop.call_later(HEAD_TIMEOUT_S, self._check, self.cycle)

        def _check(self, cycle_then: Any) -> None:
            if self.transport.is_closing():
                return
            cycle = self.cycle
            if cycle is not None and not cycle.response_complete and not cycle.more_body:
                self._arm()  # a whole request the app answers: its own time
            elif cycle is cycle_then:  # no request begun, or its body unfinished, for 2 s
                self.transport.close()
            else:
                self._arm()

        def connection_lost(self, exc: Exception | None) -> None:
            if self._timer is not None:
                self._timer.cancel()
            super().connection_lost(exc)

    return TimedH11


class _StopApp:
    """A bare ASGI app: the two stop routes, their CORS preflights, nothing else."""

    def __init__(
        self, credentials: StopCredentials, socket_dir: Path, secret: str, page_port: int | None
    ) -> None:
        self.credentials = credentials
        self.socket_dir = socket_dir
        self.secret = secret
        self.page_port = page_port

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        cors = _cors(headers, self.page_port)
        route = _route(scope["path"])
        method = scope["method"]
        if route is None:
            status, body = 404, {"detail": "this port serves only e-stop and FES disable"}
        elif method == "OPTIONS":
            if not cors:
                status, body = 403, {"detail": "this origin may not call the stop listener"}
            else:
                await _answer(send, 204, None, {**cors, **_PREFLIGHT})
                return
        elif method != "POST":
            status, body = 405, {"detail": "stops are POST requests"}
        else:
            status, body = await self._stop(route, headers)
        await _answer(send, status, body, cors)

    async def _stop(self, route: tuple[int, str], headers: dict[str, str]) -> tuple[int, Any]:
        session_id, action = route
        stop_key = headers.get(STOP_KEY_HEADER.lower(), "").strip()
        holder = self.credentials.stop_key_holder(session_id, stop_key) if stop_key else None
        who = holder if holder is not None else self._user(headers)
        if not isinstance(who, str):
            return who
        path = self.socket_dir / f"{session_id}.sock"
        try:
            status = await stop_through_socket(path, _ACTIONS[action])
        except FileNotFoundError:
            return 404, {"detail": f"there is no running live session {session_id}"}
        except (DeviceError, OSError, ValueError) as err:  # refused, reset, a garbled answer
            return 503, {"detail": f"{err}: send the stop to the server's main port"}
        how = " with a stop key" if holder is not None else ""
        log.warning("session %s: %s by %s%s via the stop listener", session_id, action, who, how)
        return 200, status

    def _user(self, headers: dict[str, str]) -> str | tuple[int, Any]:
        """The signed-in user a stop's credential names, or the refusal (status, body)."""
        auth = headers.get("authorization", "")
        cookie = cookie_parser(headers.get("cookie", "")).get(SESSION_COOKIE)
        if auth.lower().startswith("bearer ") and auth[7:].strip():
            secret, via = auth[7:].strip(), "token"
        elif cookie:
            secret, via = cookie, "session"
        elif headers.get(STOP_KEY_HEADER.lower()):
            return 401, {
                "detail": "this stop key is not one of the session's (or it has ended): send "
                "the stop to the server's main port"
            }
        else:
            return 401, {"detail": "a stop needs a signed-in user's session or API token"}
        entry = self.credentials.get(secret, max_age_s=MIRROR_MAX_AGE_S)
        if entry is None or entry.via != via:
            return 401, {
                "detail": "the server has not checked this credential lately (or it has "
                "ended): send the stop to the server's main port"
            }
        csrf = headers.get(CSRF_HEADER.lower())
        if via == "session" and not csrf_matches(self.secret, secret, csrf):
            return 403, {"detail": "this stop needs the session's CSRF token in X-CSRF-Token"}
        return entry.username


_PREFLIGHT = {
    "access-control-allow-methods": "POST",
    "access-control-allow-headers": (
        f"Authorization, Content-Type, {CSRF_HEADER}, {STOP_KEY_HEADER}"
    ),
    "access-control-max-age": "600",
}


def _route(path: str) -> tuple[int, str] | None:
    if not path.startswith(API):
        return None
    sid, _, action = path[len(API) :].partition("/")
    if not (sid.isascii() and sid.isdigit() and len(sid) <= 18 and action in _ACTIONS):
        return None
    return int(sid), action


def _cors(headers: dict[str, str], page_port: int | None) -> dict[str, str]:
    """CORS headers for a page of the server itself: an origin on the listener's host with the
    server's port, or with no port (80/443 behind a proxy); else none."""
    origin, host = headers.get("origin"), headers.get("host")
    if not origin or not host:
        return {}
    try:
        page, here = urlsplit(origin), urlsplit(f"//{host}")
        ok = page.hostname == here.hostname and page.port in (None, page_port)
    except ValueError:  # a port that is not a number
        return {}
    if not ok:
        return {}
    return {
        "access-control-allow-origin": origin,
        "access-control-allow-credentials": "true",
        "vary": "Origin",
    }


async def _answer(send: Any, status: int, body: Any, headers: dict[str, str]) -> None:
    data = b"" if body is None else json.dumps(body).encode()
    raw = [(k.encode("latin-1"), v.encode("latin-1")) for k, v in headers.items()]
    if body is not None:
        raw += [(b"content-type", b"application/json")]
    raw += [(b"content-length", str(len(data)).encode()), (b"cache-control", b"no-store")]
    await send({"type": "http.response.start", "status": status, "headers": raw})
    await send({"type": "http.response.body", "body": data})
