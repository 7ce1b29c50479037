"""``SerialSource``: frames from any pyserial URL, on one reader thread, surviving unplugs.

The transport is ``serial.serial_for_url`` (a device path, ``/dev/serial/by-id/...``,
``socket://host:port``, ``loop://``), the protocol a
:class:`~tremorlab.devices.frames.FrameProtocol` (pyserial's ``serial.threaded`` split). One
thread owns the read loop (``read(in_waiting or 1)`` with a short timeout, so it also notices
silence); port errors and user-callback errors are caught apart; writes are serialised by a
lock; every time is ``time.monotonic()``.

States, each change timestamped and sent to the listeners:

- ``idle``: built, not started;
- ``connecting``: opening the port, or open and no frame yet;
- ``streaming``: frames arrive;
- ``stale``: the port is open but no frame came for ``stale_after_s``;
- ``lost``: the port failed (``SerialException`` / ``OSError``: an unplug) or cannot be opened;
  the source retries with exponential backoff, finding the device again by its path (or its
  ``/dev/serial/by-id`` link) or by its USB serial number, and goes back to ``connecting``;
- ``closed``: stopped by :meth:`SerialSource.close` (or after a loss with ``reconnect=False``).
"""

import contextlib
import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass
from types import TracebackType
from typing import Any, Literal, NamedTuple

import serial

from tremorlab.devices.frames import Frame, FrameProtocol, ParserStats
from tremorlab.devices.ports import SERIAL_ERRORS, find_port, port_trouble
from tremorlab.devices.protocols import make_protocol
from tremorlab.errors import DeviceError, first_line
from tremorlab.scheduling import check_priority, try_realtime

__all__ = ["SerialSource", "SourceState", "SourceStats", "StateChange"]

_OPEN_ERRORS: tuple[type[Exception], ...] = (*SERIAL_ERRORS, ValueError)  # (a bad setting)
log = logging.getLogger(__name__)

SourceState = Literal["idle", "connecting", "streaming", "stale", "lost", "closed"]


class StateChange(NamedTuple):
    """A state the source entered, when (``time.monotonic()``, s) and why."""

    state: SourceState
    time_s: float
    reason: str


@dataclass(slots=True)
class SourceStats:
    """Counters of a source (the parser's own are in :attr:`SerialSource.parser_stats`).

    Attributes
    ----------
    frames_delivered : frames handed to the callback or queue
    queue_dropped : oldest frames dropped from a full queue
    callback_errors, listener_errors : exceptions raised by user code (caught, logged)
    connects : successful opens; open_failures : failed ones
    losses : times an open port failed
    bytes_read : bytes read from the port
    parser_errors : times the parser raised on the bytes read (a bug met by hostile bytes): the
        source is ``lost`` for a moment, the parser's partial frame is dropped, reading goes on
    """

    frames_delivered: int = 0
    queue_dropped: int = 0
    callback_errors: int = 0
    listener_errors: int = 0
    connects: int = 0
    open_failures: int = 0
    losses: int = 0
    bytes_read: int = 0
    parser_errors: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


FrameCallback = Callable[[Frame], None]
StateListener = Callable[[StateChange], None]


class SerialSource:
    """Read IMU frames from a serial URL on one thread (a context manager).

    Parameters
    ----------
    url : str, optional
        Any pyserial URL or device path. May be omitted when ``serial_number`` is given.
    protocol : {"csv", "tlb", "witmotion"} or FrameProtocol
        A name (a new parser with default options) or a parser instance.
    baudrate : int, baud
    serial_number : str, optional
        Find the port by this USB serial number at every (re)connect (the URL is then only a
        fallback), so the device is found again on whatever ``/dev/ttyUSBn`` it reappears.
    on_frame : callable, optional
        Called on the reader thread with each frame; must be quick. Without it, frames go to
        :attr:`frames`, a queue of at most ``queue_size`` frames that drops its oldest when full.
    stale_after_s : float, s
        Silence after which the state becomes ``stale``.
    reconnect : bool
        Retry after a loss (backoff from ``backoff_initial_s`` doubling to ``backoff_max_s``);
        without it the source closes.
    serial_options : mapping, optional
        More keyword arguments of ``serial.serial_for_url`` (``parity``, ``exclusive``, ...).
    realtime_priority : int
        Run the reader thread (and so ``on_frame``) under ``SCHED_FIFO`` at this priority
        (1-98; 0: the normal scheduler); see :mod:`tremorlab.scheduling`. Not permitted: it
        stays normal, and :attr:`scheduling` says why.
    """

    def __init__(
        self,
        url: str | None = None,
        *,
        protocol: str | FrameProtocol = "tlb",
        baudrate: int = 921_600,
        serial_number: str | None = None,
        on_frame: FrameCallback | None = None,
        queue_size: int = 100_000,
        stale_after_s: float = 0.5,
        reconnect: bool = True,
        backoff_initial_s: float = 0.05,
        backoff_max_s: float = 2.0,
        serial_options: Mapping[str, Any] | None = None,
        history_size: int = 1000,
        realtime_priority: int = 0,
    ) -> None:
        if url is None and serial_number is None:
            raise DeviceError("a serial source needs a port URL or a USB serial number")
        if not stale_after_s > 0:
            raise DeviceError(f"stale_after_s must be a positive number of s, not {stale_after_s}")
        try:
            check_priority(realtime_priority)
        except ValueError as err:
            raise DeviceError(str(err)) from None
        self.url = url
        self.serial_number = serial_number
        self.parser = make_protocol(protocol) if isinstance(protocol, str) else protocol
        self.baudrate = baudrate
        self.on_frame = on_frame
        self.frames: queue.Queue[Frame] = queue.Queue(maxsize=queue_size)
        self.stale_after_s = float(stale_after_s)
        self.reconnect = reconnect
        self.backoff_initial_s = backoff_initial_s
        self.backoff_max_s = backoff_max_s
        self.serial_options = dict(serial_options or {})
        self.stats = SourceStats()
        self.history: deque[StateChange] = deque(maxlen=history_size)
        self.port_path: str | None = None  # what was opened last
        self.last_frame_s: float | None = None
        self.realtime_priority = realtime_priority
        self.scheduling = "not started"  # the reader thread's, once it runs
        self._listeners: list[StateListener] = []
        self._state: SourceState = "idle"
        self._cond = threading.Condition()
        self._write_lock = threading.Lock()
        self._stop = threading.Event()
        self._serial: Any = None
        self._thread: threading.Thread | None = None
        self._callback_error_logged = False

    # --- life cycle ---------------------------------------------------------------------------
    def __enter__(self) -> "SerialSource":
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def start(self) -> None:
        """Start the reader thread (it opens the port)."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="serial-source", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop reading and close the port; the state becomes ``closed``."""
        self._stop.set()
        ser = self._serial
        if ser is not None:
            with contextlib.suppress(Exception):
                ser.cancel_read()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._set_state("closed", "closed by the host")

    # --- state --------------------------------------------------------------------------------
    @property
    def state(self) -> SourceState:
        return self._state

    @property
    def parser_stats(self) -> ParserStats:
        return self.parser.stats

    def add_listener(self, listener: StateListener) -> None:
        """Call ``listener(change)`` on every state change (on the thread that changed it)."""
        self._listeners.append(listener)

    def remove_listener(self, listener: StateListener) -> None:
        with contextlib.suppress(ValueError):
            self._listeners.remove(listener)

    def wait_for(self, states: SourceState | Iterable[SourceState], timeout_s: float) -> bool:
        """Block until the state is one of ``states``; False on timeout."""
        wanted = {states} if isinstance(states, str) else set(states)
        with self._cond:
            return self._cond.wait_for(lambda: self._state in wanted, timeout=timeout_s)

    def snapshot(self) -> dict[str, Any]:
        """A JSON-safe summary: state, port, counters."""
        return {
            "state": self._state,
            "url": self.url,
            "serial_number": self.serial_number,
            "port": self.port_path,
            "protocol": self.parser.name,
            "last_frame_s": self.last_frame_s,
            "source": self.stats.as_dict(),
            "parser": self.parser.stats.as_dict(),
        }

    def _set_state(self, state: SourceState, reason: str) -> None:
        with self._cond:
            if state == self._state:
                return
            self._state = state
            change = StateChange(state, time.monotonic(), reason)
            self.history.append(change)
            self._cond.notify_all()
        log.info("serial source %s: %s (%s)", self.url or self.serial_number, state, reason)
        for listener in list(self._listeners):
            try:
                listener(change)
            except Exception:
                self.stats.listener_errors += 1
                log.exception("a serial-source state listener failed")

    # --- I/O ----------------------------------------------------------------------------------
    def write(self, data: bytes) -> int:
        """Send ``data`` to the device (serialised with other writers); bytes written.

        Raises
        ------
        DeviceError
            If the port is not open or the write fails.
        """
        with self._write_lock:
            ser = self._serial
            if ser is None:
                raise DeviceError(f"cannot write to {self.url}: the port is not open")
            try:
                return int(ser.write(data))
            except SERIAL_ERRORS as err:
                raise DeviceError(f"cannot write to {self.port_path}: {err}") from None

    def _target(self) -> str:
        if self.serial_number is not None:
            found = find_port(serial_number=self.serial_number)
            if found is not None:
                return found.path
            if self.url is None:
                raise DeviceError(f"no serial port with USB serial number {self.serial_number}")
        if self.url is None:  # unreachable: checked in __init__
            raise DeviceError("no port to open")
        return self.url

    def _open(self) -> Any:
        target = self._target()
        self.port_path = target
        ser = serial.serial_for_url(
            target, baudrate=self.baudrate, timeout=self._poll_s(), **self.serial_options
        )
        try:
            ser.reset_input_buffer()  # stale bytes buffered while nobody read
        except Exception:
            ser.close()
            raise
        return ser

    def _poll_s(self) -> float:
        return min(0.05, self.stale_after_s / 4)

    def _run(self) -> None:
        self.scheduling = try_realtime(self.realtime_priority)
        backoff = self.backoff_initial_s
        last_open_error = ""  # logged when it changes (permission denied after a replug, say)
        self._set_state("connecting", f"opening {self.url or self.serial_number}")
        while not self._stop.is_set():
            try:
                ser = self._open()
            except _OPEN_ERRORS as err:
                self.stats.open_failures += 1
                if str(err) != last_open_error:  # once per kind of failure: retries fail alike
                    last_open_error = str(err)
                    log.warning("cannot open %s: %s", self.port_path or self.url, err)
                where = self.port_path or self.url or ""
                said = port_trouble(err, where, opening=True)
                self._set_state("lost", f"cannot open {where}: {err}" if said is None else said)
                if not self.reconnect:
                    break
                self._stop.wait(backoff)
                backoff = min(2 * backoff, self.backoff_max_s)
                continue
            backoff = self.backoff_initial_s
            self.stats.connects += 1
            self.parser.reset()
            with self._write_lock:
                self._serial = ser
            self._set_state("connecting", f"{self.port_path} open, waiting for frames")
            try:
                self._read_loop(ser)
            except SERIAL_ERRORS as err:
                if not self._stop.is_set():
                    self.stats.losses += 1
                    log.warning("serial port %s failed: %s", self.port_path, err)
                    said = port_trouble(err, self.port_path or "")
                    self._set_state("lost", f"{self.port_path}: {err}" if said is None else said)
            except Exception as err:
                # anything else (a bug): before, the thread ended silently, the state stayed
                # "streaming" for ever and the port was never opened again
                self.stats.losses += 1
                log.exception("reading %s failed", self.port_path)
                self._set_state("lost", f"reading {self.port_path} failed: {first_line(err)}")
            finally:
                with self._write_lock:
                    self._serial = None
                with contextlib.suppress(Exception):
                    ser.close()
            if not self.reconnect:
                break
            self._stop.wait(backoff)
        self._set_state("closed", "stopped" if self._stop.is_set() else "lost, not reconnecting")

    def _read_loop(self, ser: Any) -> None:
        opened_s = time.monotonic()
        last_s = opened_s
        parser = self.parser
        while not self._stop.is_set():
            data = ser.read(ser.in_waiting or 1)
            now = time.monotonic()
            if data:
                self.stats.bytes_read += len(data)
                try:
                    frames = parser.feed(data, now)
                except Exception as err:
                    self._parser_failed(err)
                    continue
                if frames:
                    last_s = self.last_frame_s = now
                    if self._state != "streaming":
                        self._set_state("streaming", f"frames from {self.port_path}")
                    self._deliver(frames)
            if now - last_s > self.stale_after_s and self._state in ("connecting", "streaming"):
                self._set_state("stale", f"no frame for {now - last_s:.2f} s")

    def _parser_failed(self, err: Exception) -> None:
        """The parser raised on the bytes read (a bug, met by bytes nobody foresaw): a fault of
        the source, said as such (consumers stop what depends on fresh frames), then reading
        goes on from the next bytes. Before, it ended the reader's thread silently: the state
        said "streaming" for ever, no frame came again and the port was never reopened."""
        self.stats.parser_errors += 1
        if self.stats.parser_errors == 1:
            log.exception("the %s parser failed on the bytes read", self.parser.name)
        else:
            log.warning("the %s parser failed again: %s", self.parser.name, first_line(err))
        self.parser.reset()
        self._set_state(
            "lost",
            f"the IMU sent data the {self.parser.name} parser could not read "
            f"({first_line(err)}); reading on",
        )

    def _deliver(self, frames: list[Frame]) -> None:
        callback = self.on_frame
        for frame in frames:
            if callback is not None:
                try:
                    callback(frame)
                except Exception:
                    self.stats.callback_errors += 1
                    if not self._callback_error_logged:
                        self._callback_error_logged = True
                        log.exception("the frame callback failed (later failures only counted)")
                    continue
            else:
                while True:
                    try:
                        self.frames.put_nowait(frame)
                        break
                    except queue.Full:
                        with contextlib.suppress(queue.Empty):
                            self.frames.get_nowait()
                            self.stats.queue_dropped += 1
            self.stats.frames_delivered += 1
