"""``tremorlab serve``: the API (and later the dashboard) on a local port, with uvicorn."""

import argparse
import contextlib
import ctypes
import errno
import logging
import os
import resource
import secrets
import signal
import socket
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

from tremorlab.config import get_settings

if TYPE_CHECKING:
    import uvicorn
    from fastapi import FastAPI

    from tremorlab.config import Settings
    from tremorlab.store import Store
    from tremorlab.store.db import ServerLock

__all__ = [
    "DEMO_PATIENT",
    "DEMO_USERNAME",
    "cannot_listen",
    "ensure_demo_clinician",
    "limit_malloc_arenas",
    "register",
    "run_serve",
]

log = logging.getLogger(__name__)
GRACEFUL_SHUTDOWN_S = 5  # s: open requests are waited for this long at a stop

DEMO_USERNAME = "demo"
DEMO_PATIENT = "DEMO-001"


def register(sub: Any) -> None:
    p = sub.add_parser(
        "serve",
        help="run the TremorLab server (REST API under /api/v1, OpenAPI at /docs)",
        description="Run the TremorLab server. Data: TREMORLAB_DATA_DIR; database: "
        "TREMORLAB_DATABASE_URL (default SQLite in the data directory).",
    )
    p.add_argument("--host", default="127.0.0.1", help="interface to listen on (127.0.0.1)")
    p.add_argument("--port", type=int, help="TCP port (default: TREMORLAB_SERVER_PORT, else 8000)")
    p.add_argument(
        "--demo",
        action="store_true",
        help=f"create the demo clinician '{DEMO_USERNAME}' and patient {DEMO_PATIENT} if absent, "
        "give the clinician a new password at every start and print it (never on a server "
        "with real patients)",
    )
    p.set_defaults(handler=run_serve)


def ensure_demo_clinician(store: "Store | None" = None) -> str:
    """Create the demo clinician, or give it a new password; returns the new one-time password
    (in ``store``, by default one opened from the settings).

    Also creates the demo patient ``DEMO-001`` (75.4 kg, 1.75 m: the paper's 3.77 kg arm) so a
    new user can start a virtual-patient session at once. Demo only: never run with --demo on a
    server holding real patients.
    """
    from tremorlab.store import open_store

    password = secrets.token_urlsafe(12)
    with contextlib.ExitStack() as stack:
        if store is None:
            store = stack.enter_context(open_store(get_settings()))
        _set_up_demo(store, password)
    return password


def _set_up_demo(store: "Store", password: str) -> None:
    from tremorlab.store import Role, patients, users
    from tremorlab.store.errors import ConflictError, NotFoundError

    with store.session() as db:
        try:
            user = users.get_user_by_name(db, DEMO_USERNAME)
            users.update_user(db, actor=None, user=user, changes={"password": password})
        except NotFoundError:
            users.create_user(
                db,
                actor=None,
                username=DEMO_USERNAME,
                password=password,
                role=Role.clinician,
                full_name="Demo clinician",
            )
        try:
            patients.create_patient(
                db,
                actor=None,
                code=DEMO_PATIENT,
                body_mass_kg=75.4,
                height_m=1.75,
                diagnosis="virtual patient (simulated tremor)",
            )
        except ConflictError:
            db.rollback()


def run_serve(args: argparse.Namespace) -> int:
    settings = get_settings()
    # before anything else allocates from many threads (numpy's, the demo's database work)
    limit_malloc_arenas(settings.malloc_arena_max)

    if args.port is None:  # a container's environment may set it (it did nothing before)
        args.port = settings.server_port or 8000
    if not 0 < args.port < 65536:
        print(f"tremorlab: --port must be 1-65535, not {args.port}", file=sys.stderr)
        return 2
    held = hold_data_dir(settings.data_dir)
    if held is not None:
        print(f"tremorlab: {held}", file=sys.stderr)
        return 2
    built = (settings.dashboard_dir / "index.html").is_file()
    if not built and "dashboard_dir" in settings.model_fields_set:  # a path given, and wrong
        print(
            f"tremorlab: TREMORLAB_DASHBOARD_DIR: {settings.dashboard_dir} holds no built "
            "dashboard (index.html); build it (cd frontend && npm ci && npm run build) or "
            "unset the setting",
            file=sys.stderr,
        )
        return 2
    unavailable = cannot_listen(args.host, args.port)
    if unavailable is not None:  # before the database is opened and the app started
        print(f"tremorlab: {unavailable}", file=sys.stderr)
        return 2
    # the 3D view's address: viser, given one it cannot bind (not this machine's, a name that
    # does not resolve), tries a thousand ports and then waits for ever, deaf to SIGTERM (any
    # port of the address will do here: viser moves on from a taken one itself)
    viser_unavailable = (
        cannot_listen(settings.viser_host, 0, any_port=True) if settings.viser_enabled else None
    )
    if viser_unavailable is not None:
        print(
            f"tremorlab: TREMORLAB_VISER_HOST: the 3D arm view {viser_unavailable} (give an "
            "address of this machine, or TREMORLAB_VISER_ENABLED=false)",
            file=sys.stderr,
        )
        return 2
    from tremorlab.errors import TremorLabError
    from tremorlab.store import open_store

    with contextlib.ExitStack() as stack:
        try:  # one store for the server's life: reachable, ours, migrated, or one sentence
            store = stack.enter_context(open_store(settings, hold=True))
        except TremorLabError as err:
            print(f"tremorlab: {err}", file=sys.stderr)
            return 2
        return _serve(args, settings, store)


def _serve(args: argparse.Namespace, settings: "Settings", store: "Store") -> int:
    """The server on ``store`` (open, migrated; its data directory held)."""
    import uvicorn

    from tremorlab.api.app import create_app

    if args.demo:
        password = ensure_demo_clinician(store)
        print(
            f"Demo clinician: user '{DEMO_USERNAME}', password '{password}' (a new one at every "
            f"demo start); demo patient {DEMO_PATIENT}: start a virtual-patient session.",
            flush=True,
        )
    print(
        f"TremorLab on http://{args.host}:{args.port}  (API docs: /docs; data: "
        f"{settings.data_dir.resolve()})",
        flush=True,
    )
    if not (settings.dashboard_dir / "index.html").is_file():  # the default, not built
        print(
            f"tremorlab: the dashboard is not built ({settings.dashboard_dir} has no "
            "index.html): / says so and the API works; build it with make run, or "
            "cd frontend && npm ci && npm run build",
            file=sys.stderr,
            flush=True,
        )
    if settings.stop_listener_port is None:  # the stop listener beside the main port
        settings = settings.model_copy(
            update={"stop_listener_port": args.port + 1 if args.port < 65535 else 0}
        )
    if settings.stop_listener_host is None:
        settings = settings.model_copy(update={"stop_listener_host": args.host})
    settings = settings.model_copy(update={"server_port": args.port})
    # Live sessions run their per-sample work on threads; a CPU-bound thread keeps the GIL for
    # the switch interval (5 ms by default) before a waiting reader can run. 1 ms bounds that
    # wait for the sample path at a small cost in throughput (bench/live.py measures both).
    sys.setswitchinterval(0.001)
    _release_workers_on_sigterm()
    app = create_app(settings, store=store)
    config = uvicorn.Config(
        app,
        host=args.host,
        port=args.port,
        log_level="info",
        ws_per_message_deflate=settings.websocket_compression,
        # a client that keeps a request open (an upload stalled halfway) must not hold the
        # shutdown for ever: after this, its connection is cut and the lifespan stops and
        # stores the live sessions, well within docker stop's 10 s (stimulation has stopped
        # at the signal already)
        timeout_graceful_shutdown=GRACEFUL_SHUTDOWN_S,
        log_config=log_config(),
    )
    server = _stopping_server(config, app)
    done = threading.Event()
    taken: list[str] = []  # why the database was lost to another server, if it was
    monitor = None
    if store.server_lock is not None:
        monitor = threading.Thread(
            target=_watch_database,
            args=(store.server_lock, settings.database_lock_check_s, app, server, done, taken),
            name="database-lock",
            daemon=True,
        )
        monitor.start()
    try:
        with contextlib.suppress(KeyboardInterrupt):  # a second Ctrl-C: uvicorn's forced exit
            server.run()
    finally:
        done.set()
        if monitor is not None:  # a check in progress may yet find the lock taken
            monitor.join(timeout=15.0)
    if taken:
        print(f"tremorlab: {taken[0]}", file=sys.stderr)
        return 2
    return 0 if server.started else 3  # 3: uvicorn's own code for a failed start


def _watch_database(
    lock: "ServerLock",
    interval_s: float,
    app: "FastAPI",
    server: "uvicorn.Server",
    done: threading.Event,
    taken: list[str],
) -> None:
    """Every ``interval_s`` until ``done``: check that this server still holds its database
    (:meth:`ServerLock.check`: a lock lost with its connection is taken again). If another
    server took it meanwhile, that server has marked this one's live sessions interrupted and
    will take them for a dead server's: this one ends every stimulation at once, says why in
    ``taken`` and stops (its sessions are stopped and stored as at any stop)."""
    from tremorlab.store.db import DatabaseTakenError

    while not done.wait(interval_s):
        try:
            lock.check()
        except DatabaseTakenError as err:
            reason = f"this server lost its database lock and {err}"
            log.error("%s; stopping", reason)
            live = getattr(app.state, "live", None)
            if live is not None:
                live.stop_all_stimulation("another server took the database")
            taken.append(reason)
            server.should_exit = True  # not handle_exit: uvicorn would re-raise its signal
            return
        except Exception:  # the monitor must not die of a surprise: logged, asked again
            log.exception("checking the database lock failed")


def _stopping_server(config: "uvicorn.Config", app: "FastAPI") -> "uvicorn.Server":
    """A uvicorn server that ends every live session's stimulation as soon as it is told to
    stop (SIGTERM, Ctrl-C), on a thread of its own.

    uvicorn's graceful shutdown first waits for the open connections to close, however long a
    request takes, and only then runs the lifespan's end, which stops the sessions; meanwhile
    the main port accepts nothing, so no e-stop could reach a session run as a thread of the
    server. The lifespan still stops and stores every session after.
    """
    import uvicorn

    from tremorlab.fes.stimulators.guard import answered_signals

    told = threading.Event()

    def halt() -> None:  # started now: a signal handler must not start a thread (see below)
        told.wait()
        live = getattr(app.state, "live", None)
        if live is not None:
            live.stop_all_stimulation("the server is shutting down")

    threading.Thread(target=halt, name="halt-stimulation", daemon=True).start()

    class StoppingServer(uvicorn.Server):
        def handle_exit(self, sig: int, frame: FrameType | None) -> None:
            # runs on the main thread between two of its statements, which may hold
            # threading's own lock (the event loop starts worker threads): only an event here
            told.set()
            super().handle_exit(sig, frame)

        @contextlib.contextmanager
        def capture_signals(self) -> Iterator[None]:
            # uvicorn answers SIGINT and SIGTERM only; SIGHUP (the terminal or ssh session of
            # a foreground server closed) and SIGQUIT (Ctrl-\) ended the process at once, with
            # sessions run as its threads stimulating until their device's watchdog. Inside
            # uvicorn's own capture, so that it raises them again after the shutdown, with
            # their previous handlers back
            with super().capture_signals():
                extra = {}
                if threading.current_thread() is threading.main_thread():
                    for sig in answered_signals():  # (SIGHUP under nohup stays ignored)
                        if sig not in uvicorn.server.HANDLED_SIGNALS:
                            extra[sig] = signal.signal(sig, self.handle_exit)
                try:
                    yield
                finally:
                    for sig, handler in extra.items():
                        signal.signal(sig, handler)

    return StoppingServer(config)


def _release_workers_on_sigterm() -> None:
    """Stop the report workers when the server ends on SIGTERM, then end as SIGTERM would.

    uvicorn answers SIGTERM with its graceful shutdown (the lifespan stops every live session
    and its stimulation first), then puts back the handler it found and raises the signal
    again. The default action ends the process at once: no ``atexit`` runs, and the report
    workers' queues leave five semaphores to multiprocessing's resource tracker, which warned
    of "leaked semaphore objects" at every stop. The handler installed here is the one uvicorn
    finds: it ends the workers (:func:`tremorlab.api.compute.shutdown`), then restores the
    default action and raises the signal again, so the process still ends by SIGTERM (exit
    status 143 for a shell; a clean stop for a service manager). Before uvicorn takes over
    (while the app is imported) it ends the process the same way.
    """
    from tremorlab.api import compute
    from tremorlab.fes.stimulators.guard import answered_signals

    def on_sigterm(signum: int, _frame: FrameType | None) -> None:
        compute.shutdown(abandon=True)
        if signum == signal.SIGQUIT:  # its default action dumps core: the session secret in it
            with contextlib.suppress(ValueError, OSError):
                resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
        signal.signal(signum, signal.SIG_DFL)
        signal.raise_signal(signum)

    for signum in answered_signals():  # SIGHUP, SIGQUIT too: uvicorn raises them again as well
        signal.signal(signum, on_sigterm)


def log_config() -> dict[str, Any]:
    """uvicorn's logging, with the time on every line, and TremorLab's own loggers on it at
    INFO (before, nothing configured them: their INFO lines, such as a stop by a stop key,
    were dropped, and their warnings were printed bare, without time, level or source)."""
    import copy

    from uvicorn.config import LOGGING_CONFIG

    config: dict[str, Any] = copy.deepcopy(LOGGING_CONFIG)
    for formatter in config["formatters"].values():
        formatter["fmt"] = "%(asctime)s " + formatter["fmt"]
    config["formatters"]["tremorlab"] = {
        "format": "%(asctime)s %(levelname)s %(name)s: %(message)s"
    }
    config["handlers"]["tremorlab"] = {
        "formatter": "tremorlab",
        "class": "logging.StreamHandler",
        "stream": "ext://sys.stderr",
    }
    config["loggers"]["tremorlab"] = {
        "handlers": ["tremorlab"],
        "level": "INFO",
        "propagate": False,
    }
    return config


def cannot_listen(host: str, port: int, *, any_port: bool = False) -> str | None:
    """Why the server could not listen on ``host:port`` (the port in use, an address not of
    this machine, a name that does not resolve), in one sentence; None if it can.

    Binds and closes a socket for every address ``host`` resolves to, as asyncio's
    ``create_server`` (uvicorn's) will (``SO_REUSEADDR``; IPv6 only on IPv6 sockets).
    Otherwise the refusal would come from uvicorn after the database was migrated and the app
    started, as log lines among its start and shutdown ones, and exit code 3. With
    ``any_port``, only the address is checked (``port`` is ignored).
    """
    if any_port:
        port = 0
    where = host if any_port else f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
    try:
        infos = socket.getaddrinfo(
            host or None, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE
        )
        for family, kind, proto, _name, address in infos:
            with socket.socket(family, kind, proto) as probe:
                probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                if family == socket.AF_INET6:
                    probe.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)
                probe.bind(address)
    except OSError as err:
        if err.errno == errno.EADDRINUSE:
            return f"cannot listen on {where}: the port is in use (give --port another one)"
        return f"cannot listen on {where}: {err.strerror or err}"
    return None


_HELD: list[Any] = []  # the data directory's lock, held for the process's life


def hold_data_dir(data_dir: Path) -> str | None:
    """Take the data directory for this server (an exclusive ``flock`` on
    ``<data_dir>/.server.lock``, held until the process ends, whatever ends it); None, or why
    not, in one sentence.

    A second server on the same directory would take its sessions for a dead server's (it
    marks every live session interrupted at start) and store their partial recordings under
    them; it is refused before it touches the database.
    """
    from tremorlab.cli._common import take_data_dir

    f, why = take_data_dir(data_dir)
    if f is None:
        return why
    _HELD.append(f)
    return None


_M_ARENA_MAX = -8  # glibc's malloc.h


def limit_malloc_arenas(arenas: int) -> bool:
    """At most ``arenas`` glibc malloc arenas in this process (``mallopt``) and, through
    ``MALLOC_ARENA_MAX``, in the processes it spawns; True if the limit was set.

    Call it before the server's threads start. Nothing is changed for 0, when the environment
    already sets MALLOC_ARENA_MAX or the glibc.malloc.arena_max tunable (the operator's choice
    wins), or off glibc (musl, macOS).
    """
    chosen = os.environ.get("MALLOC_ARENA_MAX") or "malloc.arena_max" in os.environ.get(
        "GLIBC_TUNABLES", ""
    )
    if arenas <= 0 or chosen or not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    if mallopt(_M_ARENA_MAX, arenas) != 1:
        return False
    os.environ["MALLOC_ARENA_MAX"] = str(arenas)  # the session and report processes
    return True
