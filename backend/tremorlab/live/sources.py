"""What a live session reads from and stimulates through: real ports, or the virtual patient
with an emulated ScienceMode2 stimulator, each on its own pseudo-terminal.

The virtual patient speaks the same protocols over the same pyserial code paths as hardware;
its stimulation comes from the emulator, which applies what our driver sends (so the whole
closed loop crosses two real serial ports).
"""

import contextlib
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from tremorlab.devices.protocols import make_protocol
from tremorlab.devices.pty_stream import PtyStreamer
from tremorlab.devices.serial_source import SerialSource
from tremorlab.devices.virtual_patient import TremorParams, VirtualPatient
from tremorlab.errors import DeviceError
from tremorlab.fes.controller import PatientConfig
from tremorlab.fes.joint import TABLE_I, JointModel
from tremorlab.fes.stimulators.base import Stimulator
from tremorlab.fes.stimulators.emulator import ScienceMode2Emulator
from tremorlab.fes.stimulators.rehastim2 import RehaStim2

__all__ = ["SourceSpec", "Sources", "open_sources"]


@dataclass(frozen=True, slots=True)
class SourceSpec:
    """Where the IMU data come from (and the stimulator, when FES is used).

    Attributes
    ----------
    kind : "virtual" (a virtual patient on a pty) or "serial" (a real port)
    protocol : "tlb", "csv" or "witmotion"
    rate_hz : Hz, the virtual patient's rate, or the real device's nominal rate
    port, baud, serial_number : the real IMU's port (any pyserial URL), baud rate, USB serial
    stimulator_port : the real RehaStim 2's port (serial sources with FES)
    seed, tremor_hz, wrist_model, active_damping : the virtual patient's seed, tremor centre
        frequency (Hz), joint model and co-contraction damping B_a (N·m·s/rad per unit
        activation; the impedance model of docs/fes.md)
    """

    kind: Literal["virtual", "serial"] = "virtual"
    protocol: str = "tlb"
    rate_hz: float = 100.0
    port: str | None = None
    baud: int = 921_600
    serial_number: str | None = None
    stimulator_port: str | None = None
    seed: int = 0
    tremor_hz: float = 5.0
    wrist_model: JointModel = "impedance"
    active_damping: float = 0.05

    def describe(self) -> str:
        """One line for the session's device field."""
        if self.kind == "virtual":
            return (
                f"virtual patient ({self.protocol}, {self.rate_hz:g} Hz, {self.wrist_model} wrist"
                + (f", B_a {self.active_damping:g}" if self.wrist_model == "impedance" else "")
                + ")"
            )
        return f"serial {self.port or self.serial_number} ({self.protocol}, {self.rate_hz:g} Hz)"


class Sources:
    """The open IMU source, optional stimulator, and the virtual devices behind them."""

    def __init__(self) -> None:
        self.stack = contextlib.ExitStack()
        self.imu: SerialSource | None = None
        self.stimulator: Stimulator | None = None
        self.patient: VirtualPatient | None = None
        self.streamer: PtyStreamer | None = None
        self.emulator: ScienceMode2Emulator | None = None

    def close(self) -> None:
        """Close everything, in reverse order of opening; never raises."""
        try:
            self.stack.close()
        except Exception:  # closing must not fail the stop path
            import logging

            logging.getLogger(__name__).exception("closing the live sources failed")


def open_sources(
    spec: SourceSpec,
    *,
    fes: PatientConfig | None,
    stale_after_s: float = 0.5,
    realtime_priority: int = 0,
    stimulator_priority: int = 0,
) -> Sources:
    """Open the IMU source (not yet started) and, with ``fes``, the stimulator (connected);
    the source's reader runs at ``realtime_priority`` (:class:`SerialSource`), the stimulator
    driver's acknowledgement reader at ``stimulator_priority`` (0: the normal scheduler).

    Raises
    ------
    DeviceError
        If a port cannot be opened or the stimulator does not answer.
    """
    out = Sources()
    try:
        if spec.kind == "virtual":
            wrist = TABLE_I.with_(
                model=spec.wrist_model, B_a=spec.active_damping, gravity_factor=0.0
            )
            out.patient = VirtualPatient(
                rate_hz=spec.rate_hz,
                seed=spec.seed,
                wrist=wrist,
                tremor=TremorParams(frequency_hz=spec.tremor_hz),
            )
            # the IMU is read through a symlink, as /dev/serial/by-id/... points at a tty, so an
            # unplug/replug of the virtual device finds it again behind the same path
            links = Path(tempfile.mkdtemp(prefix="tremorlab-live-"))
            out.stack.callback(shutil.rmtree, links, True)
            out.streamer = out.stack.enter_context(
                PtyStreamer(out.patient, spec.protocol, link=links / "imu", chunk_s=0.004)
            )
            url: str | None = out.streamer.port
            if fes is not None:
                out.emulator = out.stack.enter_context(
                    ScienceMode2Emulator(
                        on_stimulation=fes.mapping.sink(out.patient.set_stimulation)
                    )
                )
                stim_url: str | None = out.emulator.port
            else:
                stim_url = None
        else:
            url = spec.port
            stim_url = spec.stimulator_port
            for what, port in (("IMU", url), ("stimulator", stim_url)):
                if port and port.startswith("/") and not Path(port).exists():
                    raise DeviceError(
                        f"the {what} port {port} does not exist: plug the device in or choose "
                        "another port (GET /api/v1/live/sources lists them)"
                    )
            if fes is not None and not stim_url:
                raise DeviceError("FES on a serial source needs the stimulator's port")
        # a WitMotion has no sample counter: its parser counts cycles and, without time
        # packets, gives them the time counter / rate; told 100 Hz whatever the session's, a
        # 200 Hz device in a 200 Hz session was said to be at 100 Hz, and one in a 100 Hz
        # session not at all
        protocol = (
            make_protocol(spec.protocol, output_rate_hz=spec.rate_hz)
            if spec.protocol == "witmotion"
            else spec.protocol
        )
        out.imu = SerialSource(
            url,
            protocol=protocol,
            baudrate=spec.baud,
            serial_number=spec.serial_number,
            stale_after_s=stale_after_s,
            realtime_priority=realtime_priority,
        )
        out.stack.callback(out.imu.close)
        if fes is not None and stim_url:
            stimulator = RehaStim2(stim_url, realtime_priority=stimulator_priority)
            out.stimulator = out.stack.enter_context(stimulator)
    except BaseException:
        out.close()
        raise
    return out
