"""RehaStim 2 over ScienceMode2, spoken directly over pyserial.

Why not pysciencemode: it waits for acknowledgements in a busy loop without a timeout, and its
``Rehastim2`` starts a thread that sends a Watchdog packet whenever the host has been quiet for
0.8 s, for as long as the object lives. A hung control loop would then keep the device
stimulating, which defeats the device's own 1.2 s watchdog, the last line of defence. Wrapping
it would mean reaching into private threads; the protocol is small (see
:mod:`~tremorlab.fes.stimulators.sciencemode2`), so this driver speaks it itself: every packet
is sent by the caller (the safety layer), every acknowledgement is awaited with a timeout, and no
thread here ever writes on its own except the InitAck of the connection handshake.

The port comes from ``serial.serial_for_url`` (a device path, a pty, ``socket://``...), at 460800
baud 8E1. One reader thread owns the reads and parses frames; transactions wait on a queue.
"""

import contextlib
import logging
import queue
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import serial

from tremorlab.devices.ports import SERIAL_ERRORS, port_trouble
from tremorlab.errors import DeviceError
from tremorlab.fes.stimulation import StimulationCommand
from tremorlab.fes.stimulators.base import Stimulator
from tremorlab.fes.stimulators.sciencemode2 import (
    BAUD_RATE,
    RESULT_TEXT,
    STIMULATION_ERROR_TEXT,
    Command,
    Packet,
    PacketParser,
    ParseError,
    encode_channel_list_init,
    encode_channel_list_start,
    encode_packet,
    main_interval_ms,
)
from tremorlab.scheduling import try_realtime

__all__ = ["RehaStim2"]

_OPEN_ERRORS: tuple[type[Exception], ...] = (*SERIAL_ERRORS, ValueError)  # (a bad setting)
_READ_ERRORS: tuple[type[Exception], ...] = (*SERIAL_ERRORS, TypeError)
log = logging.getLogger("tremorlab.fes.rehastim2")


class RehaStim2(Stimulator):
    """A RehaStim 2 (or the emulator) on ``url``.

    Parameters
    ----------
    url : str
        Serial port path or pyserial URL.
    ack_timeout_s : float, s
        How long to wait for each acknowledgement before raising :class:`DeviceError`.
    connect_timeout_s : float, s
        How long :meth:`open` waits for the device's Init.
    serial_factory : callable, optional
        ``serial.serial_for_url`` by default (tests may pass another opener).

    Use as a context manager: entering opens and handshakes; leaving stops the output if the
    channel list is running (best effort) and closes the port.
    """

    def __init__(
        self,
        url: str,
        *,
        ack_timeout_s: float = 0.2,
        connect_timeout_s: float = 3.0,
        serial_factory: Callable[..., Any] = serial.serial_for_url,
        realtime_priority: int = 0,
    ) -> None:
        super().__init__()
        self.realtime_priority = realtime_priority  # of the reader: acks wait for it
        self.url = url
        self.ack_timeout_s = float(ack_timeout_s)
        self.connect_timeout_s = float(connect_timeout_s)
        self._factory = serial_factory
        self._port: Any = None
        self._reader: threading.Thread | None = None
        self._closing = threading.Event()
        self._connected = threading.Event()
        self._write_lock = threading.RLock()
        self._acks: queue.Queue[Packet] = queue.Queue()
        self._parser = PacketParser()
        self._last_parse_error = ""
        self._fault: str | None = None
        # re-entrant: a SIGTERM handler's stop may run on a thread inside fault() (guarded())
        self._fault_lock = threading.RLock()
        self._number = 0
        self._channels: tuple[int, ...] = ()
        self._running = False
        self.achieved_frequency_hz = 0.0

    # -- connection --------------------------------------------------------------------------
    def open(self) -> None:
        """Open the port, start the reader and complete the Init/InitAck handshake."""
        try:
            self._port = self._factory(
                self.url,
                baudrate=BAUD_RATE,
                bytesize=serial.EIGHTBITS,
                parity=serial.PARITY_EVEN,
                stopbits=serial.STOPBITS_ONE,
                timeout=0.02,
                write_timeout=max(self.ack_timeout_s, 0.05),
            )
        except _OPEN_ERRORS as err:
            log.warning("cannot open the stimulator port %s: %s", self.url, err)
            said = port_trouble(err, self.url)
            raise DeviceError(
                f"cannot open the stimulator port {self.url}: {err}"
                if said is None
                else f"cannot open the stimulator port: {said}"
            ) from err
        self._closing.clear()
        self._reader = threading.Thread(
            target=self._read_loop, name="rehastim2-reader", daemon=True
        )
        self._reader.start()
        if not self._connected.wait(self.connect_timeout_s):
            self.close()
            raise DeviceError(
                f"no ScienceMode2 Init from {self.url} within {self.connect_timeout_s:g} s "
                "(is the stimulator on and in ScienceMode?)"
            )

    def close(self) -> None:
        self._closing.set()
        port, self._port = self._port, None
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join(timeout=1.0)
        self._reader = None
        if port is not None:
            with contextlib.suppress(*SERIAL_ERRORS):
                port.close()
        self._connected.clear()
        self._running = False

    def __enter__(self) -> "RehaStim2":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._running:
            try:
                self.stop()
            except DeviceError as err:
                log.error("stop at close failed: %s", err)
        self.close()

    # -- the Stimulator interface ----------------------------------------------------------------
    def start(self, channels: Sequence[int], frequency_hz: float) -> None:
        chans = tuple(sorted(channels))
        if not chans or not set(chans) <= set(self.limits.channels):
            raise DeviceError(
                f"channels must be among {self.limits.channels}, not {list(channels)}"
            )
        with self.lock:
            data = encode_channel_list_init(chans, frequency_hz)
            self._transact(Command.INIT_CHANNEL_LIST_MODE, data)
            self._channels = chans
            self.achieved_frequency_hz = self.delivered_frequency_hz(frequency_hz)

    def delivered_frequency_hz(self, frequency_hz: float) -> float:
        """The main interval's period grid, 0.5 ms steps (30 Hz: 33.5 ms, 29.85 Hz)."""
        return 1000.0 / main_interval_ms(frequency_hz)[1]

    def update(self, command: StimulationCommand) -> None:
        with self.lock:
            if not self._channels:
                raise DeviceError("the stimulator was updated before its channel list was started")
            listed = StimulationCommand(tuple(command.for_channel(c) for c in self._channels))
            q = self.limits.quantise(listed)
            for c in q.channels:
                if c.current_ma > self.limits.max_current_ma or (
                    c.active
                    and not self.limits.min_pulse_width_us
                    <= c.pulse_width_us
                    <= self.limits.max_pulse_width_us
                ):
                    raise DeviceError(f"refusing to send an out-of-range command: {c}")
            self._transact(Command.START_CHANNEL_LIST_MODE, encode_channel_list_start(q))
            self._running = True

    def keepalive(self) -> None:
        """Feed the device's watchdog and check that it still answers.

        A Watchdog packet has no acknowledgement, so a device that stopped answering (a broken
        line towards it, a hung firmware) would go unnoticed while the output stays the same
        and only keep-alives are sent. GetStimulationMode is acknowledged, and as a valid packet
        it feeds the watchdog too; a missing answer raises :class:`DeviceError`, which makes
        the safety layer stop and say why.
        """
        with self.lock:
            self._transact(Command.GET_STIMULATION_MODE, [])

    def stop(self) -> None:
        with self.lock:
            self._running = False
            self._channels = ()
            self._transact(Command.STOP_CHANNEL_LIST_MODE, [])

    def fault(self) -> str | None:
        with self._fault_lock:
            msg, self._fault = self._fault, None
        return msg

    def _set_fault(self, message: str) -> None:
        """Keep ``message`` until :meth:`fault` reads it; one that arrives before that read (two
        within the monitor's period) is added after it, so the first cause is not lost."""
        with self._fault_lock:
            if self._fault is None:
                self._fault = message
            elif len(self._fault) < 1000:  # a device repeating itself fills no memory
                self._fault = f"{self._fault}; then {message}"

    # -- internals -----------------------------------------------------------------------------
    def _next_number(self) -> int:
        n = self._number
        self._number = (self._number + 1) % 256
        return n

    def _write(self, frame: bytes) -> None:
        port = self._port
        if port is None:
            raise DeviceError(f"the stimulator port {self.url} is not open")
        try:
            with self._write_lock:
                port.write(frame)
                port.flush()
        except SERIAL_ERRORS as err:
            log.warning("writing to the stimulator on %s failed: %s", self.url, err)
            said = port_trouble(err, self.url)
            raise DeviceError(
                f"writing to the stimulator on {self.url} failed: {said or err}"
            ) from err

    def _transact(self, command: Command, data: Sequence[int]) -> Packet:
        """Send ``command`` and wait for its acknowledgement (the next command code)."""
        expected = command + 1
        while True:  # drop acknowledgements that arrived too late for an earlier transaction
            try:
                self._acks.get_nowait()
            except queue.Empty:
                break
        errors_before = self._parser.errors
        self._write(encode_packet(self._next_number(), command, data))
        deadline = time.monotonic() + self.ack_timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                bad = self._parser.errors - errors_before
                extra = f" ({bad} malformed packet(s): {self._last_parse_error})" if bad else ""
                raise DeviceError(
                    f"no acknowledgement of {command.name} from the stimulator within "
                    f"{self.ack_timeout_s * 1000:.0f} ms{extra}"
                )
            try:
                packet = self._acks.get(timeout=remaining)
            except queue.Empty:
                continue
            if packet.command == Command.UNKNOWN_COMMAND:
                raise DeviceError(f"the stimulator does not know the command {command.name}")
            if packet.command != expected:
                continue
            result = packet.signed(0)
            if result != 0:
                text = RESULT_TEXT.get(result, "unknown error")
                raise DeviceError(f"the stimulator refused {command.name}: {text} ({result})")
            return packet

    def _read_loop(self) -> None:
        # the acknowledgement reader is on every stop path (a stop waits for its ack): it runs
        # at the stop paths' priority (0: normal)
        try_realtime(self.realtime_priority)
        while not self._closing.is_set():
            port = self._port
            if port is None:
                return
            try:
                chunk = port.read(max(1, port.in_waiting))
            except _READ_ERRORS as err:
                if not self._closing.is_set():
                    said = port_trouble(err, self.url)
                    self._set_fault(f"the stimulator port failed: {said or err}")
                    log.error("the stimulator port failed: %s", err)
                return
            if chunk:
                for item in self._parser.feed(chunk):
                    if isinstance(item, ParseError):
                        self._last_parse_error = item.reason
                        log.warning("malformed ScienceMode2 packet dropped: %s", item.reason)
                    else:
                        self._dispatch(item)

    def _dispatch(self, packet: Packet) -> None:
        if packet.command == Command.INIT:
            if self._connected.is_set() and self._running:
                self._set_fault("the stimulator restarted (it sent Init during stimulation)")
            try:  # InitAck echoes the device's packet number
                self._write(encode_packet(packet.number, Command.INIT_ACK, [0]))
                self._connected.set()
            except DeviceError as err:
                self._set_fault(str(err))
        elif packet.command == Command.STIMULATION_ERROR:
            code = packet.signed(0)
            self._set_fault(
                f"the stimulator reported: {STIMULATION_ERROR_TEXT.get(code, 'error')} ({code})"
            )
            self._running = False
        else:
            self._acks.put(packet)
