"""A ScienceMode2 stimulator emulated on a pseudo-terminal, for the demo and the tests.

The emulator opens a pty (``os.openpty``), serves the device side on a thread, and gives the
other end's path (:attr:`ScienceMode2Emulator.port`) to the driver, which opens it with pyserial
like a real RehaStim 2. It implements framing, byte stuffing and checksum
(:mod:`~tremorlab.fes.stimulators.sciencemode2`), the Init/InitAck handshake (Init repeated every
0.5 s until answered), channel list mode init / start / update / stop with the device's parameter
checks, and the device's watchdog: when no valid packet arrived for 1.2 s, it stops stimulating
and leaves channel list mode (a later start needs a new InitChannelListMode; what the real device
does after its watchdog beyond stopping is our assumption).

Every change of output is recorded with a host timestamp (``time.monotonic``) in :attr:`events`,
so a test or benchmark can measure how long an e-stop took to reach the device, and passed to the
``on_stimulation`` sink as a :class:`~tremorlab.fes.stimulation.StimulationCommand` (per channel
current in mA and pulse width in µs; all off after a stop). To drive a virtual patient that takes
normalised inputs, wrap its ``set_stimulation(u_f, u_e)`` with the patient's eq. 8 mapping::

    ScienceMode2Emulator(on_stimulation=patient_config.mapping.sink(patient.set_stimulation))

Faults can be injected: :meth:`set_ack_policy` drops, corrupts or refuses acknowledgements of a
command; :meth:`set_deaf` cuts the line towards the device; :meth:`report_error` stops and
sends a StimulationError (electrode error...).
"""

import logging
import math
import os
import select
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Literal

from tremorlab.fes.stimulation import ChannelCommand, StimulationCommand
from tremorlab.fes.stimulators.sciencemode2 import (
    WATCHDOG_S,
    Command,
    Packet,
    PacketParser,
    ParseError,
    decode_channel_list_init,
    decode_channel_list_start,
    encode_packet,
)

__all__ = ["AckPolicy", "EmulatorEvent", "ScienceMode2Emulator"]

log = logging.getLogger("tremorlab.fes.emulator")

AckPolicy = Literal["ok", "drop", "corrupt", "refuse"]
EventKind = Literal[
    "connected", "init", "start", "update", "stop", "watchdog", "error", "refused", "malformed"
]

MAX_CURRENT_MA, MIN_PW_US, MAX_PW_US, MIN_INTERVAL_MS = 130, 20, 500, 8.0


@dataclass(frozen=True, slots=True)
class EmulatorEvent:
    """Something the emulated device did, at ``host_time_s`` (``time.monotonic``)."""

    host_time_s: float
    kind: EventKind
    output: StimulationCommand
    detail: str = ""
    #: for "watchdog": seconds since the last valid packet when the device stopped
    silence_s: float = math.nan

    @property
    def stimulating(self) -> bool:
        return self.output.active


class ScienceMode2Emulator:
    """The device side of ScienceMode2 on a pty, served by a thread (use as a context manager).

    Parameters
    ----------
    on_stimulation : callable, optional
        Called (on the emulator's thread) with the output each time it changes.
    watchdog_s : float, s
        The device watchdog (1.2 s on a RehaStim 2).
    init_interval_s : float, s
        Period of the Init packets until the host answers.
    """

    def __init__(
        self,
        *,
        on_stimulation: Callable[[StimulationCommand], None] | None = None,
        watchdog_s: float = WATCHDOG_S,
        init_interval_s: float = 0.5,
    ) -> None:
        self.on_stimulation = on_stimulation
        self.watchdog_s = float(watchdog_s)
        self.init_interval_s = float(init_interval_s)
        self.events: list[EmulatorEvent] = []
        self.port = ""
        self._cond = threading.Condition()
        self._master = -1
        self._slave = -1
        self._thread: threading.Thread | None = None
        self._halt = threading.Event()
        self._parser = PacketParser()
        self._policy: dict[int, AckPolicy] = {}
        self._pending_error: int | None = None
        self._deaf = False
        self._number = 0
        self._connected = False
        self._channels: tuple[int, ...] = ()
        self._output = StimulationCommand()
        self._last_valid = 0.0
        self._last_init = -1e9

    # -- lifecycle ---------------------------------------------------------------------------
    def __enter__(self) -> "ScienceMode2Emulator":
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line editing before the driver configures it
        self.port = os.ttyname(self._slave)
        self._halt.clear()
        self._thread = threading.Thread(
            target=self._serve, name="sciencemode2-emulator", daemon=True
        )
        self._thread.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._halt.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1

    # -- what tests and the demo look at -----------------------------------------------------
    @property
    def output(self) -> StimulationCommand:
        """What the emulated device is delivering now."""
        with self._cond:
            return self._output

    @property
    def stimulating(self) -> bool:
        return self.output.active

    @property
    def malformed(self) -> int:
        """Frames dropped for bad framing, length or checksum."""
        return self._parser.errors

    def wait_for(self, predicate: Callable[[list[EmulatorEvent]], bool], timeout_s: float) -> bool:
        """Block until ``predicate(events)`` holds (True) or ``timeout_s`` passes (False)."""
        with self._cond:
            return self._cond.wait_for(lambda: predicate(self.events), timeout=timeout_s)

    def set_ack_policy(self, command: Command, policy: AckPolicy) -> None:
        """How to answer ``command`` from now on: normally, not at all, corrupted, or refused."""
        with self._cond:
            self._policy[int(command)] = policy

    def set_deaf(self, deaf: bool = True) -> None:
        """Discard everything received from now on (a broken line towards the device): packets
        are neither answered nor counted as valid, so the device's watchdog runs out."""
        with self._cond:
            self._deaf = deaf

    def report_error(self, code: int = -2) -> None:
        """Stop stimulating, then send a StimulationError (``-2`` electrode error by default)."""
        with self._cond:
            self._pending_error = code

    # -- the device ----------------------------------------------------------------------------
    def _serve(self) -> None:
        while not self._halt.is_set():
            now = time.monotonic()
            if not self._connected and now - self._last_init >= self.init_interval_s:
                self._send(Command.INIT, [0x01])
                self._last_init = now
            with self._cond:
                code, self._pending_error = self._pending_error, None
            if code is not None:
                # the output goes off, then the device says why: before, the report went first,
                # and a host that read it at once could find the output still on
                self._set_output(StimulationCommand(), "error", f"stimulation error {code}")
                self._channels = ()
                self._send(Command.STIMULATION_ERROR, [code & 0xFF])
            if not self._receive(0.005):
                return
            if self._watchdog_due():
                # what waits was sent in time: it is read before the watchdog is judged. Before,
                # a thread kept off the CPU past the watchdog stopped on waking, the host's
                # keepalives unread
                if not self._receive(0.0):
                    return
                if self._watchdog_due():
                    now = time.monotonic()
                    if self._channels or self._output.active:
                        self._channels = ()
                        self._set_output(
                            StimulationCommand(),
                            "watchdog",
                            f"no valid packet for {self.watchdog_s:g} s",
                            silence_s=now - self._last_valid,
                        )
                    self._last_valid = now  # report once per silence

    def _receive(self, wait_s: float) -> bool:
        """Read and handle what arrives within ``wait_s``; False once the pty is gone."""
        try:
            ready, _, _ = select.select([self._master], [], [], wait_s)
            data = os.read(self._master, 4096) if ready else b""
        except OSError:
            return False
        with self._cond:
            if self._deaf:
                return True
        for item in self._parser.feed(data):
            if isinstance(item, ParseError):
                self._event("malformed", item.reason)
            else:
                self._last_valid = time.monotonic()
                self._handle(item)
        return True

    def _watchdog_due(self) -> bool:
        return self._connected and time.monotonic() - self._last_valid >= self.watchdog_s

    def _handle(self, p: Packet) -> None:
        cmd = p.command
        if cmd == Command.INIT_ACK:
            if not self._connected:
                self._connected = True
                self._event("connected")
        elif not self._connected:
            return  # a real device ignores commands before the handshake
        elif cmd == Command.WATCHDOG:
            return
        elif cmd == Command.GET_STIMULATION_MODE:
            mode = 2 if self._output.active else (1 if self._channels else 0)
            self._ack(cmd, 0, [mode])
        elif cmd == Command.INIT_CHANNEL_LIST_MODE:
            try:
                channels, interval = decode_channel_list_init(p.data)
            except ValueError as err:
                self._refuse(cmd, -2, str(err))
                return
            if not channels or interval < MIN_INTERVAL_MS:
                self._refuse(cmd, -2, f"channels {channels}, main interval {interval} ms")
                return
            self._channels = channels
            self._set_output(StimulationCommand(), "init", f"channels {channels}, {interval} ms")
            self._ack(cmd, 0)
        elif cmd == Command.START_CHANNEL_LIST_MODE:
            if not self._channels:
                self._refuse(cmd, -3, "channel list mode not initialised")
                return
            try:
                out = decode_channel_list_start(p.data, self._channels)
            except ValueError as err:
                self._refuse(cmd, -2, str(err))
                return
            # the device lengthens active pulses shorter than 20 µs to 20 µs (protocol, 4.3)
            out = StimulationCommand(
                tuple(
                    ChannelCommand(c.channel, c.current_ma, max(c.pulse_width_us, MIN_PW_US))
                    if c.current_ma > 0 and c.pulse_width_us > 0
                    else c
                    for c in out.channels
                )
            )
            bad = [
                c
                for c in out.channels
                if c.current_ma > MAX_CURRENT_MA or c.pulse_width_us > MAX_PW_US
            ]
            if bad:
                self._refuse(cmd, -2, f"out of range: {bad}")
                return
            kind: EventKind = "update" if self._output.active else "start"
            self._set_output(out, kind)
            self._ack(cmd, 0)
        elif cmd == Command.STOP_CHANNEL_LIST_MODE:
            self._channels = ()
            self._set_output(StimulationCommand(), "stop")
            self._ack(cmd, 0)
        else:
            self._send(Command.UNKNOWN_COMMAND, [cmd & 0xFF])

    # -- helpers -------------------------------------------------------------------------------
    def _refuse(self, cmd: int, code: int, detail: str) -> None:
        self._event("refused", f"{Command(cmd).name}: {detail}")
        self._send(cmd + 1, [code & 0xFF])

    def _ack(self, cmd: int, result: int, extra: list[int] | None = None) -> None:
        with self._cond:
            policy = self._policy.get(int(cmd), "ok")
        if policy == "drop":
            return
        if policy == "refuse":
            self._send(cmd + 1, [(-2) & 0xFF])
            return
        frame = encode_packet(self._next_number(), cmd + 1, [result & 0xFF, *(extra or [])])
        if policy == "corrupt":  # flip the checksum: a malformed acknowledgement
            frame = frame[:2] + bytes([frame[2] ^ 0xFF]) + frame[3:]
        self._write(frame)

    def _send(self, cmd: int, data: list[int]) -> None:
        self._write(encode_packet(self._next_number(), cmd, data))

    def _write(self, frame: bytes) -> None:
        try:
            os.write(self._master, frame)
        except OSError as err:
            log.warning("emulator write failed: %s", err)

    def _next_number(self) -> int:
        n = self._number
        self._number = (self._number + 1) % 256
        return n

    def _event(self, kind: EventKind, detail: str = "", silence_s: float = math.nan) -> None:
        with self._cond:
            event = EmulatorEvent(time.monotonic(), kind, self._output, detail, silence_s)
            self.events.append(event)
            self._cond.notify_all()

    def _set_output(
        self,
        output: StimulationCommand,
        kind: EventKind,
        detail: str = "",
        *,
        silence_s: float = math.nan,
    ) -> None:
        with self._cond:
            changed = output != self._output
            self._output = output
        self._event(kind, detail, silence_s)
        if changed and self.on_stimulation is not None:
            try:
                self.on_stimulation(output)
            except Exception:
                log.exception("the stimulation sink failed")
