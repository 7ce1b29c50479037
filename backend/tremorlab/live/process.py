"""A live session in its own process: the same :class:`LiveSession`, behind a pipe.

Why: the per-sample work is Python; in one server process, every session's threads and the
API's requests share one interpreter lock, and under load a frame waits for it (bench/live.py
measured tens of ms at p99). In its own process a session has its interpreter to itself: its
reader, ticker, recorder and safety monitor, plus, for a virtual patient, the patient and the
emulated stimulator — a whole rig per process, as separate hardware would be.

The server keeps a :class:`ProcessSession` per session with LiveSession's methods. Commands go
as requests over a pipe and come back as results or as the same project exception; updates and
events come back as JSON text (encoded once, in the child) and are handed to the server's
:class:`~tremorlab.live.hub.Hub`; the status is pushed ten times a second, and before each event
(a page asks for it when one comes), so REST reads never wait for the child.

Safety across the process boundary:

- the child owns the stimulator and its safety layer; an e-stop (and FES disable) travels on its
  own pipe to its own thread in the child, so it never waits behind another command;
- nothing in the child waits for the server to read its updates: they are queued and written
  by a thread of their own (a stop's announcement once waited there while the server was busy);
- if the server process dies, the child's pipe closes, and the child stops the session
  (stimulation first) and exits;
- if the child dies or hangs, nothing sends keep-alives any more and the stimulator's own
  watchdog stops it (1.2 s on a RehaStim 2); an e-stop request the child does not answer within
  ``estop_timeout_s`` kills it, which closes its ports so nothing more can be sent;
- with a ``stop_socket`` path, the child also serves e-stop and FES disable on a Unix socket
  there (in a directory only the server's user can enter), on a thread of its own at the stop
  paths' priority: the stop listener (:mod:`tremorlab.api.stoplistener`), a process of its own,
  reaches the session through it without going through the server process
  (:func:`tremorlab.live.stopsocket.stop_through_socket`, one JSON line each way).
"""

import contextlib
import errno
import json
import logging
import multiprocessing
import multiprocessing.connection
import os
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tremorlab.errors import (
    AnalysisError,
    ConfigError,
    DeviceError,
    RecordingError,
    TremorLabError,
)
from tremorlab.fes.safety import InterlockError, SiteLimitError
from tremorlab.fes.stimulators.guard import answered_signals, signal_reason
from tremorlab.live.hub import Hub, encode
from tremorlab.live.journal import (
    closed_log,
    hold_session_files,
    journal_path,
    read_journal,
    session_lock_path,
)
from tremorlab.live.session import LiveConfig, LiveOutcome, LiveSession, TrialMark
from tremorlab.scheduling import try_realtime

__all__ = ["STOP_METHODS", "ProcessSession"]

log = logging.getLogger(__name__)

_ERRORS: dict[str, type[TremorLabError]] = {
    cls.__name__: cls
    for cls in (ConfigError, DeviceError, RecordingError, AnalysisError, InterlockError)
}
_UPDATE, _STATUS, _EVENT = b"U", b"S", b"E"  # an event: never dropped, here or by the hub
STOP_METHODS = ("estop", "disable_fes")
_MAX_STOP_REQUEST = 4096  # bytes: one short JSON line
URGENT_ANSWER_S = 1.0
"""How long an urgent call (e-stop, FES disable) waits for the session process before it is
killed. Longer than the process's own stop can take with a stimulator slow to acknowledge: the
stimulator's lock, held by an update awaiting its acknowledgement (200 ms on a RehaStim 2),
then the stop, sent up to twice, each awaited as long (0.6 s in all; 0.8 s when the update's
acknowledgement never came, its step's own two stops before the e-stop's one resent: then the
stimulator has stopped answering, and a kill is no loss). Before, 0.5 s: a routine
FES disable on such a device killed a healthy process, which stored the session as failed, lost
its recording's last flush and said the stop unconfirmed. A hung process sends no keep-alives,
so the device's own watchdog (1.2 s) ends the output whenever the kill comes."""
_STOP_HALT_TIMEOUT_S = 2.0  # a stop's urgent halt: longer than an e-stop's before a kill
_SIGTERM_GRACE_S = 10.0  # after SIGTERM, how long a session process waits for the server's stop


class _PipeHub:
    """The child's side of the hub: every update goes down the pipe as JSON text.

    An event goes after the status of the moment (``status``, once the session runs): a page
    answers an event by asking the server for the status, and the server's copy, pushed every
    0.1 s otherwise, could predate what the event says (a ``rate_mismatch`` read with
    ``source.rate_warning`` still null: no banner). The server reads the pipe in order, so its
    copy is fresh before any viewer sees the event. Every status is made and queued under one
    lock (:meth:`push_status`), so that none made before another goes out after it.

    Nobody waits for the server to read: messages are queued and a thread of their own writes
    them to the pipe. The server reads it on one ordinary thread, and a busy server leaves it
    unread; before, a full pipe held every publisher, an e-stop's announcement among them (the
    stop socket's thread then served no other stop, and the server killed a process whose
    urgent answer waited behind it). While the server does not read, past ``backlog`` queued
    messages the oldest plain update is dropped for each new one (a viewer loses updates, as a
    slow one does) and a status replaces one queued since the last event; events are never
    dropped.
    """

    def __init__(self, conn: multiprocessing.connection.Connection, *, backlog: int = 64) -> None:
        self._conn = conn
        self._backlog = backlog
        self._cond = threading.Condition()
        self._queue: deque[tuple[bytes, str, bool]] = deque()  # (kind, text, is an event)
        self._sending = False
        self._closed = False
        self._status_lock = threading.Lock()  # taken before _cond, never inside it
        self.published = 0
        self.dropped = 0  # updates the server was too slow to take
        # known to the server only: it fills the number into its status; the updates say null
        # (they said 0, however many watched)
        self.viewers: int | None = None
        self.status: Callable[[], str] | None = None  # the session's status as JSON text
        self._writer = threading.Thread(target=self._write_loop, name="live-pipe", daemon=True)
        self._writer.start()

    def publish(self, update: dict[str, Any]) -> None:
        status = self.status
        event = update.get("type") == "event"
        if status is not None and event:
            with contextlib.suppress(Exception):  # the event goes out whatever happens here
                self.push_status(status)
        self._put(_EVENT if event else _UPDATE, encode(update), event=event)
        self.published += 1

    def push_status(self, status: Callable[[], str]) -> None:
        """Make a status (its JSON text) and queue it for the server's copy, in order."""
        with self._status_lock:
            self._put(_STATUS, status())

    def _put(self, kind: bytes, text: str, *, event: bool = False) -> None:
        with self._cond:
            if self._closed:
                return
            q = self._queue
            q.append((kind, text, event))
            if len(q) > self._backlog:  # the server is not reading: the oldest update goes
                old = next((i for i, m in enumerate(q) if m[0] == _UPDATE and not m[2]), None)
                if old is not None:
                    del q[old]
                    self.dropped += 1
                if kind == _STATUS:  # and a status queued since the last event is outdated
                    for i in range(len(q) - 2, -1, -1):
                        if q[i][2]:
                            break
                        if q[i][0] == _STATUS:
                            del q[i]
                            break
            self._cond.notify_all()

    def _write_loop(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._queue or self._closed)
                if not self._queue:
                    return  # closed, and all sent
                kind, text, _event = self._queue.popleft()
                self._sending = True
            try:
                self._conn.send_bytes(kind + text.encode())
            except (OSError, ValueError, TypeError):  # the server is gone: nothing more goes
                with self._cond:
                    self._closed = True
                    self._queue.clear()
                    self._sending = False
                    self._cond.notify_all()
                return
            with self._cond:
                self._sending = False
                self._cond.notify_all()

    def close(self, timeout_s: float = 5.0) -> None:
        """Send what is queued (waiting at most ``timeout_s`` for the server to take it), then
        nothing more; before the process ends (its writer is a daemon thread)."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
            self._cond.wait_for(lambda: not self._queue and not self._sending, timeout_s)


def _child(
    commands: multiprocessing.connection.Connection,
    urgent: multiprocessing.connection.Connection,
    out: multiprocessing.connection.Connection,
    config: LiveConfig,
    session_id: int,
    tracker: tuple[str, dict[str, Any]],
    stop_socket: str | None = None,
    sigterm_grace_s: float = _SIGTERM_GRACE_S,
) -> None:
    """The session process: start, then serve requests until "stop" or the server goes away.

    Signals: Ctrl-C in a terminal reaches the whole process group; SIGINT is ignored here, since
    the server answers it by stopping every session in order, stimulation first. SIGTERM (a
    service manager stopping the whole service, ``kill`` by hand), SIGHUP (the terminal closed)
    and SIGQUIT (:data:`~tremorlab.fes.stimulators.guard.ENDING_SIGNALS`) end this session's
    stimulation at once, for good (:meth:`LiveSession.halt_stimulation`); the session goes on
    recording until the server stops it (its own SIGTERM brings that) or goes away, or, after
    ``sigterm_grace_s`` (10 s) without a stop, stops its session and ends by itself.
    """
    import signal
    import sys

    from tremorlab.tracking.registry import make_tracker

    signal.signal(signal.SIGINT, signal.SIG_IGN)

    sys.setswitchinterval(0.001)  # a waiting reader gets the interpreter within 1 ms
    try:  # held until this process ends: a server started again waits for that
        hold_session_files(config.recording_path)
    except OSError as err:
        log.error("live session %s: its files could not be locked: %s", session_id, err)
    name, options = tracker
    hub = _PipeHub(out)
    session = LiveSession(
        config, hub, lambda fs: make_tracker(name, fs, **options), session_id=session_id
    )
    try:
        session.start()
    except Exception as err:
        # nothing is left of a session that did not start, its lock neither (held: ours), nor
        # the directory it made (empty: every running session holds a lock there)
        lock = session_lock_path(config.recording_path)
        with contextlib.suppress(OSError):
            lock.unlink(missing_ok=True)
            lock.parent.rmdir()
        if isinstance(err, TremorLabError):
            commands.send(("err", _described(err)))
        else:
            commands.send(("err", ("TremorLabError", f"the session could not start: {err}")))
        return
    commands.send(("ok", json.loads(encode(session.status()))))  # the first status

    def make_status() -> str:
        return encode(session.status())

    hub.status = make_status  # from now on, before each event

    halt = threading.Event()  # set once the server's stop is done
    sigterm = threading.Event()
    received: list[int] = []  # which ending signal came first

    def after_sigterm() -> None:
        # Waits on a thread started beforehand: the handler runs on the main thread between
        # two of its statements, which may hold the session's or the stimulator's lock (or
        # threading's own, which starting a thread there would need), so it only sets an event.
        sigterm.wait()
        session.halt_stimulation(signal_reason(received[0] if received else signal.SIGTERM))
        # the server's stop normally follows (a service manager's SIGTERM reaches it too); a
        # process nobody stops (multiprocessing's exit hook terminates its children, then
        # waits for them) stops its session and ends by itself
        if not halt.wait(sigterm_grace_s):
            # its stop's events go without a status: the server's last copy must not say
            # "completed" (a process that ended without the server's stop is read as failed,
            # and its session stored as interrupted)
            hub.status = None
            with contextlib.suppress(Exception):
                session.stop()
            hub.close()  # its last events, as far as the server takes them
            os._exit(0)

    threading.Thread(target=after_sigterm, name="live-sigterm", daemon=True).start()

    def on_signal(signum: int, _frame: object) -> None:
        received.append(signum)
        sigterm.set()

    # SIGHUP (the terminal or ssh session of a foreground server closed: it reaches the whole
    # process group) and SIGQUIT (Ctrl-\) as SIGTERM; their default action had ended the
    # process with the output on until the device's watchdog, and no stop in its log
    for signum in answered_signals():  # (SIGHUP under nohup stays ignored)
        signal.signal(signum, on_signal)

    def push_status() -> None:
        while not halt.wait(0.1):
            with contextlib.suppress(Exception):
                hub.push_status(make_status)

    def serve_urgent() -> None:  # e-stop and FES disable: never queued behind other commands
        try_realtime(session.stop_path_priority)  # ahead of the sample work; never raises
        while True:
            try:
                method, kwargs = urgent.recv()
            except (EOFError, OSError):
                return
            try:
                getattr(session, method)(**kwargs)
                urgent.send(("ok", (None, json.loads(encode(session.status())))))
            except Exception as err:
                urgent.send(("err", _described(err)))

    pusher = threading.Thread(target=push_status, name="live-status", daemon=True)
    pusher.start()
    threading.Thread(target=serve_urgent, name="live-urgent", daemon=True).start()
    if stop_socket is not None:
        try:
            listener = _bind_stop_socket(stop_socket)
        except OSError as err:  # the session runs on: its stops go through the server only
            log.error("live session %s: no stop socket at %s: %s", session_id, stop_socket, err)
        else:
            threading.Thread(
                target=_serve_stop_socket,
                args=(
                    listener,
                    session,
                    # the status its answer carried, not a second one made for the server
                    lambda text: hub.push_status(lambda: text),
                ),
                name="live-stop-socket",
                daemon=True,
            ).start()
    try:
        while True:
            try:
                method, kwargs = commands.recv()
            except (EOFError, OSError):  # the server died: stop, stimulation first
                session.stop()
                return
            if method == "stop":
                outcome = session.stop()
                halt.set()
                with contextlib.suppress(
                    OSError
                ):  # (the server gone meanwhile: stopped all the same)
                    commands.send(("ok", outcome))
                return
            try:
                answer = _answer(session, method, kwargs, session_id)
                commands.send(answer)
            except OSError:  # the server died while the command ran: as its end, a stop
                # (before, the answer's BrokenPipeError ended this process without one: the
                # exit hook stopped the device, but the journal never had that stop)
                session.stop()
                return
    finally:
        halt.set()
        with contextlib.suppress(Exception):
            hub.push_status(make_status)
        hub.close()  # what is queued goes before the process ends (the server reads to EOF)


def _answer(
    session: LiveSession, method: str, kwargs: dict[str, Any], session_id: int
) -> tuple[str, Any]:
    """The answer to one command: its result with the status after it (the pushed one may
    lag), or its error described."""
    try:
        result = getattr(session, method)(**kwargs)
        return ("ok", (result, json.loads(encode(session.status()))))
    except TremorLabError as err:
        return ("err", _described(err))
    except Exception as err:
        log.exception("live session %s: %s failed", session_id, method)
        return ("err", ("TremorLabError", f"{method} failed: {err}"))


def _bind_stop_socket(path: str) -> socket.socket:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(path)
    os.chmod(path, 0o600)
    listener.listen(8)
    return listener


def _serve_stop_socket(
    listener: socket.socket, session: LiveSession, push: Callable[[str], None] = lambda _t: None
) -> None:
    """E-stop and FES disable from the stop listener: one JSON line in, one out, per connection
    (``{"method": "estop"}`` -> ``{"ok": true, "status": {...}}`` or ``{"ok": false, "error":
    "..."}``); nothing else is served.

    The status after a stop is also pushed to the server (``push``, once the answer is sent, so
    that a slow pipe never delays it): the server's copy, pushed every 0.1 s otherwise, said
    "armed" to a page that asked the main port right after the listener's answer."""
    try_realtime(session.stop_path_priority)  # as the urgent pipe's thread; never raises
    while True:
        try:
            conn, _ = listener.accept()
        except OSError as err:
            if err.errno in (errno.EBADF, errno.EINVAL):  # the socket was closed: the end
                return
            time.sleep(0.01)  # out of descriptors or memory for a moment: try again
            continue
        with conn:
            try:
                conn.settimeout(1.0)
                request = json.loads(_read_line(conn))
                method = request.get("method") if isinstance(request, dict) else None
                if method not in STOP_METHODS:
                    raise ValueError(f"only {' and '.join(STOP_METHODS)} are served here")
                getattr(session, method)()
                status = encode(session.status())
                reply = {"ok": True, "status": json.loads(status)}
            except Exception as err:
                status, reply = None, {"ok": False, "error": str(err)}
            with contextlib.suppress(OSError):
                conn.sendall(encode(reply).encode() + b"\n")
            if status is not None:
                with contextlib.suppress(Exception):
                    push(status)


def _read_line(conn: socket.socket) -> bytes:
    data = b""
    while not data.endswith(b"\n"):
        chunk = conn.recv(_MAX_STOP_REQUEST)
        if not chunk:
            break
        data += chunk
        if len(data) > _MAX_STOP_REQUEST:
            raise ValueError("the request is too long")
    return data


class ProcessSession:
    """A :class:`LiveSession` run in a child process (see the module docstring).

    Parameters mirror LiveSession's; ``tracker`` is a name and options for
    :func:`tremorlab.tracking.registry.make_tracker` (a factory cannot cross processes);
    ``sigterm_grace_s``: how long the process waits for a stop after SIGTERM before it stops its
    session and ends by itself (see ``_child``).
    """

    def __init__(
        self,
        config: LiveConfig,
        hub: Hub,
        *,
        session_id: int,
        tracker: tuple[str, dict[str, Any]] = ("ekf", {"engine": "fast"}),
        start_timeout_s: float = 60.0,
        call_timeout_s: float = 30.0,
        estop_timeout_s: float = URGENT_ANSWER_S,
        stop_socket: Path | None = None,
        sigterm_grace_s: float = _SIGTERM_GRACE_S,
    ) -> None:
        self.config = config
        self.stop_socket = stop_socket
        self.hub = hub
        self.session_id = session_id
        self.tracker = tracker
        self.start_timeout_s = start_timeout_s
        self.call_timeout_s = call_timeout_s
        self.estop_timeout_s = estop_timeout_s
        self.sigterm_grace_s = sigterm_grace_s
        self._ctx = multiprocessing.get_context("spawn")
        self._proc: Any = None
        self._commands: multiprocessing.connection.Connection | None = None
        self._urgent: multiprocessing.connection.Connection | None = None
        self._out: multiprocessing.connection.Connection | None = None
        self._reader: threading.Thread | None = None
        self._call_lock = threading.Lock()
        self._urgent_lock = threading.Lock()
        self._lock = threading.Lock()  # the status
        # one thread at a time asks whether the process runs (and reaps it): multiprocessing's
        # is_alive() and join() are no safer than waitpid, and the loser of two threads' waitpid
        # calls gets ECHILD, reads a reaped process as running and may signal its pid
        self._reap_lock = threading.Lock()
        self._status: dict[str, Any] = {"session_id": session_id, "state": "starting"}
        self._ended = False
        self._ended_why: str | None = None  # why this server ended the process, if it did
        self._late_answers = 0  # answers owed to commands that timed out (non-urgent pipe)

    # -- life cycle ----------------------------------------------------------------------------
    def start(self) -> None:
        """Spawn the session process and wait until its ports are open.

        Raises
        ------
        TremorLabError
            The child's own error (a port that cannot be opened, ...), or a start that timed out.
        """
        parent_cmd, child_cmd = self._ctx.Pipe(duplex=True)
        parent_urgent, child_urgent = self._ctx.Pipe(duplex=True)
        parent_out, child_out = self._ctx.Pipe(duplex=False)
        self._proc = self._ctx.Process(
            target=_child,
            args=(
                child_cmd,
                child_urgent,
                child_out,
                self.config,
                self.session_id,
                self.tracker,
                None if self.stop_socket is None else str(self.stop_socket),
                self.sigterm_grace_s,
            ),
            name=f"tremorlab-live-{self.session_id}",
            daemon=True,
        )
        self._proc.start()
        child_cmd.close()
        child_urgent.close()
        child_out.close()
        self._commands, self._urgent, self._out = parent_cmd, parent_urgent, parent_out
        if not parent_cmd.poll(self.start_timeout_s):
            self._kill()
            raise DeviceError(
                f"the live session process did not start within {self.start_timeout_s:g} s"
            )
        try:
            status, payload = parent_cmd.recv()
        except EOFError:
            self._kill()
            raise DeviceError("the live session process died while starting") from None
        if status != "ok":
            self._join(5)
            raise _rebuild(payload)
        with self._lock:
            self._status = payload
        self._reader = threading.Thread(
            target=self._read, name=f"live-{self.session_id}-pipe", daemon=True
        )
        self._reader.start()

    def stop(self) -> LiveOutcome:
        """Stop the session in its process and return what it leaves; the process exits.

        Stimulation first, by an urgent halt (its own pipe, never queued behind another
        command; a process that does not answer it within 2 s is killed), then the stop
        itself, which closes the recording. A process that has died leaves what
        :meth:`_outcome_of_the_dead` finds.
        """
        if not self._ended and self._proc is not None and not self._alive():
            return self._outcome_of_the_dead()
        if not self._ended:
            # a stop, not an emergency: a process slow to answer (its stimulator slow to
            # confirm, say) gets 2 s before it is killed (and its recording's tail with it)
            with contextlib.suppress(TremorLabError):  # killed, or gone: the stop says so
                self.halt_stimulation(
                    "the session is stopping", timeout_s=_STOP_HALT_TIMEOUT_S, orderly=True
                )
        try:
            outcome: LiveOutcome = self._call("stop")
        except DeviceError:
            if self._proc is not None and not self._alive():
                return self._outcome_of_the_dead()  # it died meanwhile
            raise
        self._ended = True
        if self._proc is not None:
            self._join(10)
            if self._alive():
                self._kill()
        if self._reader is not None:
            self._reader.join(timeout=5)
        self._remove_stop_socket()
        return outcome

    def _outcome_of_the_dead(self) -> LiveOutcome:
        """What a session whose process died leaves: its recording (written as it went, up to
        the last flush), its trials as its last status gave them (an open one ends where the
        recording did), its stimulation log as its journal holds it."""
        status = self.status()
        self._ended = True
        self._join(5)
        if self._reader is not None:
            self._reader.join(timeout=5)
        self._remove_stop_socket()
        recorded_s = float((status.get("recording") or {}).get("duration_s") or 0.0)
        # with their power sums and stimulated counts: the attenuation figures are made too
        trials = [TrialMark.from_dict(t, open_end_s=recorded_s) for t in status.get("trials") or ()]
        path = self.config.recording_path
        journal = journal_path(path)
        header, stimulation = read_journal(journal)
        why = self._ended_why
        stimulation = closed_log(
            stimulation,
            header,
            why=f"the session's process was ended by the server ({why})"
            if why
            else "the session's process died",
            ended_unix_s=journal.stat().st_mtime if journal.exists() else None,
        )
        return LiveOutcome(
            recording_path=path if path.exists() else None,
            trials=tuple(trials),
            stimulation=stimulation,
            stimulation_header=header,
            status=status,
        )

    def _kill(self, why: str | None = None) -> None:
        """End the process (``why``, when given, goes into its status and its stored session)."""
        if self._proc is not None:
            with self._reap_lock:
                if self._proc.is_alive():  # not reaped: its pid is still its own
                    if why is not None and self._ended_why is None:
                        self._ended_why = why
                    self._proc.kill()
            self._join(5)
        self._remove_stop_socket()

    def _alive(self) -> bool:
        """Whether the session process runs (any thread; reaps it once it has ended)."""
        if self._proc is None:
            return False
        with self._reap_lock:
            return bool(self._proc.is_alive())

    def _join(self, timeout_s: float) -> None:
        """Wait at most ``timeout_s`` for the process to end, and reap it if it did (any thread;
        the wait itself holds no lock, so status() is not held up)."""
        proc = self._proc
        if proc is None:
            return
        if multiprocessing.connection.wait([proc.sentinel], timeout_s):
            with self._reap_lock:  # ending: its sentinel closed, its exit a moment away
                proc.join(timeout=5)

    def _remove_stop_socket(self) -> None:
        if self.stop_socket is not None:
            with contextlib.suppress(OSError):
                self.stop_socket.unlink()

    # -- commands ----------------------------------------------------------------------------
    def record(self) -> None:
        self._call("record")

    def start_trial(self, *, task: str, side: str | None, condition: str) -> TrialMark:
        mark: TrialMark = self._call("start_trial", task=task, side=side, condition=condition)
        return mark

    def end_trial(self) -> TrialMark | None:
        mark: TrialMark | None = self._call("end_trial")
        return mark

    def enable_fes(self) -> None:
        self._call("enable_fes")

    def disable_fes(self) -> None:
        self._call("disable_fes", urgent=True)

    def halt_stimulation(
        self, reason: str, *, timeout_s: float | None = None, orderly: bool = False
    ) -> None:
        """:meth:`LiveSession.halt_stimulation` in the process (urgent; killed if it does not
        answer within ``timeout_s``, by default the e-stop's)."""
        self._call(
            "halt_stimulation", urgent=True, reason=reason, timeout_s=timeout_s, orderly=orderly
        )

    def estop(self, reason: str = "e-stop pressed") -> None:
        """Never raises: an unanswered e-stop kills the session process (closing its ports)."""
        try:
            self._call("estop", reason=reason, urgent=True)
        except TremorLabError as err:
            log.error("live session %s: e-stop: %s", self.session_id, err)

    def reset_estop(self) -> None:
        self._call("reset_estop")

    def virtual_unplug(self) -> None:
        self._call("virtual_unplug")

    def virtual_replug(self) -> None:
        self._call("virtual_replug")

    def status(self, *, latency: bool = True) -> dict[str, Any]:
        """The latest status the process pushed (at most ~0.1 s old), with the viewer count."""
        with self._lock:
            status = dict(self._status)
        counters = dict(status.get("counters") or {})
        counters["viewers"] = self.hub.viewers
        counters["updates_published"] = self.hub.published
        status["counters"] = counters
        if not latency:
            status.pop("latency", None)
        alive = self._alive()
        status["process"] = {"pid": self._proc.pid if self._proc else None, "alive": alive}
        if not alive and not self._ended and status.get("state") not in ("completed",):
            status["state"] = "failed"
            why = self._ended_why
            ended = f"was ended by the server ({why})" if why else "ended"
            # (before, a process ended for an e-stop it did not answer was said to have died)
            status["error"] = status.get("error") or (
                f"the live session process was ended by the server: {why}"
                if why
                else "the live session process died"
            )
            # what it last said of its stimulation no longer holds: its stimulator's port
            # closed with it, and the device's own watchdog ends any output
            if isinstance(status.get("fes"), dict):
                was = status["fes"]
                # unconfirmed only if it may have been stimulating (armed): a session that
                # never armed, or had stopped, said so (the dashboard's "did not confirm the
                # stop ... remove the electrodes" had shown for a session that never stimulated)
                # A process the server ended because it did not answer a stop (within
                # URGENT_ANSWER_S) had not confirmed it, whatever its last status said: the
                # safety layer says e-stopped before the device's acknowledgement comes (a
                # clinician review saw a green "E-stop sent" in 2 of 5 such e-stops)
                confirmed = was.get("state") == "disarmed" or (
                    why is None and was.get("state") != "armed" and was.get("stop_confirmed", True)
                )
                status["fes"] = {
                    **was,
                    "enabled": False,
                    "state": "stopped",
                    "controller": "off",
                    "stop_reason": f"the session's process {ended}: its stimulator's port "
                    "closed, and the device's own watchdog ends any output within 1.2 s",
                    "stop_requested": False,
                    "stop_confirmed": bool(confirmed),
                }
            if isinstance(status.get("emulator"), dict):  # it ran in that process
                status["emulator"] = {**status["emulator"], "active": False}
            if isinstance(status.get("source"), dict):  # its ports closed with it
                status["source"] = {**status["source"], "state": "closed"}
        return status

    @property
    def state(self) -> str:
        return str(self.status().get("state"))

    # -- plumbing ------------------------------------------------------------------------------
    def _call(
        self, method: str, *, urgent: bool = False, timeout_s: float | None = None, **kwargs: Any
    ) -> Any:
        """A request to the child; ``urgent`` ones (stops) use their own pipe, time out after
        ``timeout_s`` (default ``estop_timeout_s``) and then kill the child so it can send
        nothing more."""
        conn = self._urgent if urgent else self._commands
        if conn is None or self._ended:
            raise ConfigError(f"the live session {self.session_id} is not running")
        if timeout_s is not None:
            wait = timeout_s
        else:
            wait = self.estop_timeout_s if urgent else self.call_timeout_s
        with self._urgent_lock if urgent else self._call_lock:
            answer = self._exchange(conn, method, kwargs, wait, urgent=urgent)
        if answer is None:  # (raised here: a DeviceError is an OSError, which said "ended")
            raise DeviceError(
                f"the live session process did not answer '{method}' within {wait:g} s"
                + ("; it was stopped" if urgent else "")
            )
        status, payload = answer
        if status != "ok":
            raise _rebuild(payload)
        if method == "stop":
            return payload
        result, fresh = payload
        with self._lock:
            self._status = fresh
        return result

    def _exchange(
        self,
        conn: multiprocessing.connection.Connection,
        method: str,
        kwargs: dict[str, Any],
        wait: float,
        *,
        urgent: bool,
    ) -> tuple[str, Any] | None:
        """Send one command and take its answer; None when none came within ``wait`` (an
        urgent one's process is then killed; another's answer, when it comes, is skipped by the
        next command: the child answers in order). Before, a late answer was taken for the next
        command's."""
        try:
            conn.send((method, kwargs))
            deadline = time.monotonic() + wait
            while True:
                if not conn.poll(max(deadline - time.monotonic(), 0.0)):
                    if urgent:
                        self._kill(f"it did not answer '{method}' within {wait:g} s")
                    else:
                        self._late_answers += 1
                    return None
                answer: tuple[str, Any] = conn.recv()
                if urgent or not self._late_answers:
                    return answer
                self._late_answers -= 1  # an earlier command's, that timed out
        except (EOFError, OSError):
            raise DeviceError("the live session process has ended") from None

    def _read(self) -> None:
        conn = self._out
        if conn is None:
            return
        while True:
            try:
                data = conn.recv_bytes()
            except (EOFError, OSError):
                break
            kind, body = data[:1], data[1:].decode()
            if kind == _STATUS:
                with contextlib.suppress(ValueError):
                    status = json.loads(body)
                    with self._lock:
                        self._status = status
            else:  # the server's queue keeps an event too
                self.hub.publish_text(body, event=kind == _EVENT)
        if not self._ended:
            log.error("live session %s: its process ended unexpectedly", self.session_id)
            self.hub.publish(
                {
                    "type": "event",
                    "kind": "stimulation_stopped",
                    "message": "The session's process ended; stimulation is off (the "
                    "stimulator's own watchdog stops it).",
                    "t_s": 0.0,
                }
            )
        self._join(2)  # reap it, so status() can say it died


def _described(err: Exception) -> tuple[str, ...]:
    """An error as the pipe carries it: its class's name and its sentence (and which ceiling,
    for a site's limit)."""
    if isinstance(err, SiteLimitError):
        return (SiteLimitError.__name__, str(err), err.ceiling)
    return (type(err).__name__, str(err))


def _rebuild(payload: tuple[str, ...]) -> TremorLabError:
    name, message, *more = payload
    if name == SiteLimitError.__name__ and more:
        return SiteLimitError(message, more[0])
    return _ERRORS.get(name, TremorLabError)(message)
