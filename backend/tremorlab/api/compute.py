"""The API's long numerical work (reports, TMD recommendations) off the server's interpreter.

A report holds the GIL for long stretches. Computed in a thread of the server process it takes
the interpreter from the event loop, which then waits for the GIL again after every socket call
(the convoy effect): under ``bench/soak.py``'s load (10 uploaders asking for reports while 20
viewers watch 4 live sessions) a ``GET /health`` took 30 s and a viewer saw no update for 10 s,
and an e-stop request would have waited in the same queue. So, with ``report_isolation =
"process"`` (the default), the work runs in worker processes of their own (``spawn``: a fresh
interpreter, nothing inherited from the server's threads); the thread that asks waits for the
answer without holding the GIL. ``"thread"`` computes in the calling thread, at most
:data:`MAX_CONCURRENT` at once (a machine where processes cannot be started).

The pool is one per server process, started on first use and kept for the process's life (an
app started and stopped many times in one process, as the tests do, reuses it); a normal exit
stops it (``atexit``) and so does :func:`shutdown`; ``tremorlab serve`` calls it when it ends on
SIGTERM (:func:`tremorlab.cli.serve.run_serve`: uvicorn ends a SIGTERMed server by raising the
signal again, and the default action runs no ``atexit``). A server that ends otherwise (SIGKILL
runs nothing) leaves its workers orphaned: each notices within a second and exits. A worker
that dies (killed, out of memory) fails the request with one sentence and the next request gets
a fresh pool.
Only module-level functions and picklable arguments cross into a worker; its
:class:`~tremorlab.errors.TremorLabError` comes back as it was raised.
"""

import atexit
import multiprocessing
import os
import signal
import threading
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Literal, ParamSpec, TypeVar

from tremorlab.errors import AnalysisError

__all__ = ["MAX_CONCURRENT", "Isolation", "run", "shutdown", "start"]

P = ParamSpec("P")
T = TypeVar("T")
Isolation = Literal["process", "thread"]

MAX_CONCURRENT = max(1, (os.cpu_count() or 2) - 1)
"""Computations at once (workers, or threads with ``"thread"``): one core stays for the event
loop and the live sessions; more at once would only slow each down."""

_SLOTS = threading.BoundedSemaphore(MAX_CONCURRENT)

WORKER_DIED = (
    "the worker process computing this stopped before it was done (it may have run out of "
    "memory): nothing was stored, try again"
)


class _Workers:
    """The process's pool, started on first use, replaced when broken."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._pool: ProcessPoolExecutor | None = None

    def get(self) -> ProcessPoolExecutor:
        with self._lock:
            if self._pool is None:
                self._pool = ProcessPoolExecutor(
                    max_workers=MAX_CONCURRENT,
                    mp_context=multiprocessing.get_context("spawn"),
                    initializer=_worker_init,
                    initargs=(os.getpid(),),
                )
            return self._pool

    def discard(self, pool: ProcessPoolExecutor) -> None:
        with self._lock:
            if self._pool is pool:
                self._pool = None
        pool.shutdown(wait=False, cancel_futures=True)

    def shutdown(self, abandon: bool) -> None:
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is None:
            return
        if abandon:  # the workers' work is moot: end them rather than wait for it
            for proc in list((pool._processes or {}).values()):
                proc.terminate()
        pool.shutdown(wait=True, cancel_futures=True)


_WORKERS = _Workers()


def run(fn: Callable[P, T], isolation: Isolation, /, *args: P.args, **kwargs: P.kwargs) -> T:
    """``fn(*args, **kwargs)`` in a worker process (or this thread): blocks until it is done.

    Call it from a worker thread, never from the event loop.

    Raises
    ------
    AnalysisError
        The worker process died before answering.
    """
    if isolation == "thread":
        with _SLOTS:
            return fn(*args, **kwargs)
    pool = _WORKERS.get()
    try:
        return pool.submit(fn, *args, **kwargs).result()
    except BrokenProcessPool:
        _WORKERS.discard(pool)
        raise AnalysisError(WORKER_DIED) from None


def start(isolation: Isolation) -> None:
    """Start the worker processes now, in the background (a server calls this at start-up, so
    that its first report does not wait a second or two for a fresh interpreter)."""
    if isolation == "process":
        pool = _WORKERS.get()
        for _ in range(MAX_CONCURRENT):
            pool.submit(_warm)


def _worker_init(server_pid: int) -> None:
    """In a new worker: yield the CPU to the live sessions and the server (nice +10: a report
    may wait, a sample or an e-stop should not), leave Ctrl-C to the server (it reaches the
    whole process group; the server stops its workers in order), and exit when the server is
    gone."""
    os.nice(10)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # a closed terminal (SIGHUP) and Ctrl-\ (SIGQUIT) reach the whole process group too: the
    # server answers them by stopping and storing its sessions, whose trials' reports these
    # workers make (killed by them, the reports were lost); SIGTERM still ends a worker
    for sig in (signal.SIGHUP, signal.SIGQUIT):
        signal.signal(sig, signal.SIG_IGN)
    threading.Thread(
        target=_exit_with_server, args=(server_pid,), name="server-watch", daemon=True
    ).start()


def _exit_with_server(server_pid: int, period_s: float = 1.0) -> None:
    """An orphan is re-parented (to init or a subreaper): then there is no one to answer."""
    while os.getppid() == server_pid:
        threading.Event().wait(period_s)
    os._exit(0)


def _warm() -> None:
    """In a new worker: import what a report needs (a second or two, once; the TMD
    recommendation's imports wait for the first recommendation, so as not to delay reports)."""
    import tremorlab.reports.build  # noqa: F401


def shutdown(*, abandon: bool = False) -> None:
    """Stop the worker processes (they are started again on the next :func:`run`).

    ``abandon``: the process is ending, so a computation in progress (a report whose caller is
    gone, a worker still importing) is ended (SIGTERM) rather than waited for. Either way the
    pool's queues are closed and their semaphores released (a process that ends without this
    leaves them to multiprocessing's resource tracker, which warns of "leaked semaphore
    objects").
    """
    _WORKERS.shutdown(abandon)


atexit.register(shutdown)
