"""The RehaStim 2 driver against the ScienceMode2 emulator over a real pty, with the safety
layer in between: start, update, stop, e-stop, the device watchdog when our loop hangs, the
stale-data monitor, malformed, missing and refused acknowledgements, device-reported errors."""

import os
import select
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
import serial

from tremorlab.errors import DeviceError
from tremorlab.fes import (
    ChannelCommand,
    PatientConfig,
    SafetyConfig,
    SafetyLayer,
    SafetyState,
    StimulationCommand,
)
from tremorlab.fes.stimulators import SCIENCEMODE2_LIMITS
from tremorlab.fes.stimulators.emulator import EmulatorEvent, ScienceMode2Emulator
from tremorlab.fes.stimulators.guard import guarded
from tremorlab.fes.stimulators.rehastim2 import RehaStim2
from tremorlab.fes.stimulators.sciencemode2 import (
    Command,
    Packet,
    PacketParser,
    ParseError,
    encode_channel_list_init,
    encode_channel_list_start,
    encode_packet,
)

PATIENT = PatientConfig()
COMMAND = PATIENT.mapping.command(0.3, 0.3 * PATIENT.antagonist_ratio)
WAIT_S = 3.0  # generous upper bound for thread hand-offs on a loaded machine


class Wrist:
    def __init__(self) -> None:
        self.inputs: list[tuple[float, float]] = []

    def set_stimulation(self, u_f: float, u_e: float) -> None:
        self.inputs.append((u_f, u_e))


@pytest.fixture
def wrist() -> Wrist:
    return Wrist()


@pytest.fixture
def emulator(wrist: Wrist) -> Iterator[ScienceMode2Emulator]:
    with ScienceMode2Emulator(on_stimulation=PATIENT.mapping.sink(wrist.set_stimulation)) as emu:
        yield emu


@pytest.fixture
def device(emulator: ScienceMode2Emulator) -> Iterator[RehaStim2]:
    with RehaStim2(emulator.port, ack_timeout_s=0.5) as dev:
        yield dev


def kinds(emulator: ScienceMode2Emulator) -> list[str]:
    return [e.kind for e in emulator.events]


def has(kind: str, after: float = 0.0):  # type: ignore[no-untyped-def]
    return lambda events: any(e.kind == kind and e.host_time_s >= after for e in events)


def loop(safety: SafetyLayer, seconds: float, command: StimulationCommand = COMMAND) -> None:
    """The control loop: a fresh sample every 20 ms (real time: the emulator's clock is real)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        safety.step(command, sensor_time_s=time.monotonic())
        time.sleep(0.02)


def test_the_frequency_given_is_on_the_devices_period_grid(
    emulator: ScienceMode2Emulator, device: RehaStim2
) -> None:
    # 0.5 ms steps: 33 Hz (30.30 ms) is given as 30.5 ms, and the driver says so before it starts
    assert device.delivered_frequency_hz(33.0) == 1000 / 30.5
    device.start([1, 2], 33.0)
    assert device.achieved_frequency_hz == 1000 / 30.5
    assert [e.detail for e in emulator.events if e.kind == "init"] == ["channels (1, 2), 30.5 ms"]


def test_start_update_stop(emulator: ScienceMode2Emulator, device: RehaStim2, wrist: Wrist) -> None:
    device.start([1, 2], 30.0)
    assert device.achieved_frequency_hz == pytest.approx(1000 / 33.5)
    device.update(COMMAND)
    assert emulator.output == SCIENCEMODE2_LIMITS.quantise(COMMAND)  # whole µs, rounded down
    device.keepalive()
    changed = StimulationCommand((ChannelCommand(1, 20.0, 250.0), ChannelCommand(2, 20.0, 180.0)))
    device.update(changed)
    assert emulator.output == changed
    device.stop()
    assert not emulator.stimulating
    assert kinds(emulator) == ["connected", "init", "start", "update", "stop"]
    # the emulator fed the virtual wrist the inverse of eq. 8
    assert wrist.inputs[0] == pytest.approx((0.3, 0.3 * PATIENT.antagonist_ratio), abs=0.01)
    assert wrist.inputs[-1] == (0.0, 0.0)


def test_the_safety_layer_drives_the_device_and_estop_reaches_it(
    emulator: ScienceMode2Emulator, device: RehaStim2
) -> None:
    safety = SafetyLayer(device, SafetyConfig.for_patient(PATIENT, site=None))
    safety.arm(reason="test")
    loop(safety, 1.5)  # long enough for the 1 s ramp
    assert emulator.output == safety.applied and emulator.stimulating
    t0 = time.monotonic()
    safety.estop("button")
    assert emulator.wait_for(has("stop", t0), WAIT_S)
    stop = next(e for e in emulator.events if e.kind == "stop")
    assert stop.host_time_s >= t0 and not stop.stimulating
    assert safety.state == SafetyState.ESTOPPED
    loop(safety, 0.2)
    assert not emulator.stimulating and kinds(emulator)[-1] == "stop"


def test_the_device_watchdog_stops_stimulation_when_our_loop_hangs(
    emulator: ScienceMode2Emulator, device: RehaStim2
) -> None:
    safety = SafetyLayer(
        device, SafetyConfig.for_patient(PATIENT, site=None)
    )  # no monitor: all is hung
    safety.arm(reason="test")
    loop(safety, 0.5)
    assert emulator.stimulating
    hung_at = time.monotonic()
    assert emulator.wait_for(has("watchdog"), 1.2 + WAIT_S)
    event = next(e for e in emulator.events if e.kind == "watchdog")
    assert not event.stimulating and not emulator.stimulating
    # it stopped 1.2 s after the last valid packet, not earlier (and not much later)
    assert 1.2 <= event.silence_s < 1.2 + 0.5
    assert event.host_time_s - hung_at < 1.2 + 0.5


def test_the_stale_data_monitor_stops_before_the_device_watchdog(
    emulator: ScienceMode2Emulator, device: RehaStim2
) -> None:
    safety = SafetyLayer(device, SafetyConfig.for_patient(PATIENT, site=None))
    with guarded(safety, monitor_period_s=0.02, handle_sigterm=False):
        safety.arm(reason="test")
        loop(safety, 0.5)
        # any stop: a loop whose 20 ms sleep overslept by 130 ms is stopped inside loop() (its
        # data went stale), and the wait for a stop after loop() then failed; the reason says
        # it was this monitor's
        assert emulator.wait_for(has("stop"), WAIT_S)
        assert "stale sensor data" in safety.stop_reason
        assert not emulator.stimulating
        assert "watchdog" not in kinds(emulator)


def test_a_malformed_acknowledgement_is_a_clear_error_and_a_stop(
    emulator: ScienceMode2Emulator, device: RehaStim2
) -> None:
    safety = SafetyLayer(device, SafetyConfig.for_patient(PATIENT, site=None))
    safety.arm(reason="test")
    loop(safety, 0.3)
    emulator.set_ack_policy(Command.START_CHANNEL_LIST_MODE, "corrupt")
    loop(safety, 0.1)
    assert safety.state == SafetyState.STOPPED
    assert "no acknowledgement of START_CHANNEL_LIST_MODE" in safety.stop_reason
    assert "malformed" in safety.stop_reason
    assert safety.stop_confirmed and kinds(emulator)[-1] == "stop" and not emulator.stimulating


def test_a_missing_acknowledgement_is_a_clear_error_and_a_stop(
    emulator: ScienceMode2Emulator,
) -> None:
    with RehaStim2(emulator.port, ack_timeout_s=0.2) as device:
        safety = SafetyLayer(device, SafetyConfig.for_patient(PATIENT, site=None))
        safety.arm(reason="test")
        emulator.set_ack_policy(Command.START_CHANNEL_LIST_MODE, "drop")
        loop(safety, 0.1)
        assert safety.state == SafetyState.STOPPED
        assert (
            "no acknowledgement of START_CHANNEL_LIST_MODE from the stimulator within 200 ms"
            in safety.stop_reason
        )
        assert kinds(emulator)[-1] == "stop" and not emulator.stimulating


def test_when_the_device_stops_answering_its_own_watchdog_ends_the_stimulation(
    emulator: ScienceMode2Emulator,
) -> None:
    with RehaStim2(emulator.port, ack_timeout_s=0.2) as device:
        safety = SafetyLayer(device, SafetyConfig.for_patient(PATIENT, site=None))
        safety.arm(reason="test")
        loop(safety, 0.5)
        assert emulator.stimulating
        # the line towards the device breaks: the next update and the stop both time out
        emulator.set_deaf()
        loop(safety, 0.6, PATIENT.mapping.command(0.31, 0.31 * PATIENT.antagonist_ratio))
        assert safety.state == SafetyState.STOPPED and not safety.stop_confirmed
        assert "no acknowledgement" in safety.stop_reason
        # nothing more is sent, so nothing feeds the device watchdog, which stops the output
        assert emulator.wait_for(has("watchdog"), 1.2 + WAIT_S)
        event = next(e for e in emulator.events if e.kind == "watchdog")
        assert 1.2 <= event.silence_s < 1.2 + 0.5 and not emulator.stimulating


class _LosesFirstStop:
    """A pyserial port that loses the first StopChannelListMode frame written (a glitch)."""

    def __init__(self, port: Any) -> None:
        self._port = port
        self.lost = 0

    def write(self, data: bytes) -> int:
        packets = [p for p in PacketParser().feed(bytes(data)) if not isinstance(p, ParseError)]
        if not self.lost and packets and packets[0].command == Command.STOP_CHANNEL_LIST_MODE:
            self.lost += 1
            return len(data)
        return int(self._port.write(data))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._port, name)


def test_a_stop_frame_lost_on_the_line_is_sent_again_and_ends_the_output(
    emulator: ScienceMode2Emulator,
) -> None:
    # before, the lost stop left the device stimulating until its own watchdog, 1.2 s
    ports: list[_LosesFirstStop] = []

    def lossy(url: str, **options: Any) -> _LosesFirstStop:
        ports.append(_LosesFirstStop(serial.serial_for_url(url, **options)))
        return ports[-1]

    with RehaStim2(emulator.port, ack_timeout_s=0.2, serial_factory=lossy) as device:
        safety = SafetyLayer(device, SafetyConfig.for_patient(PATIENT, site=None))
        safety.arm(reason="test")
        loop(safety, 1.2)
        assert emulator.stimulating
        t0 = time.monotonic()
        safety.stop("clinician")
        assert ports[0].lost == 1 and safety.stop_confirmed and not emulator.stimulating
        end = next(e for e in emulator.events if e.host_time_s >= t0 and not e.output.active)
        assert end.kind == "stop" and end.host_time_s - t0 < 0.6  # one ack timeout, not 1.2 s


def test_a_refused_command_is_a_clear_error_and_a_stop(
    emulator: ScienceMode2Emulator, device: RehaStim2
) -> None:
    safety = SafetyLayer(device, SafetyConfig.for_patient(PATIENT, site=None))
    safety.arm(reason="test")
    emulator.set_ack_policy(Command.START_CHANNEL_LIST_MODE, "refuse")
    loop(safety, 0.1)
    assert "refused START_CHANNEL_LIST_MODE: parameter error (-2)" in safety.stop_reason
    assert not emulator.stimulating


def test_the_device_turns_its_output_off_before_it_reports_an_error(
    emulator: ScienceMode2Emulator, device: RehaStim2
) -> None:
    # a RehaStim 2 stops, then says why: before, the emulator sent the report first, and a
    # session that read it at once found the output still on (test_stimulator_faults.py)
    device.start([1, 2], 30.0)
    device.update(COMMAND)
    assert emulator.stimulating
    at_report: list[tuple[bool, str]] = []
    reported = threading.Event()
    write = emulator._write

    def spy(frame: bytes) -> None:
        if any(
            isinstance(p, Packet) and p.command == Command.STIMULATION_ERROR
            for p in PacketParser().feed(frame)
        ):
            at_report.append((emulator.stimulating, emulator.events[-1].kind))
            reported.set()
        write(frame)

    emulator._write = spy  # type: ignore[method-assign]
    emulator.report_error(-2)
    assert reported.wait(WAIT_S)
    assert at_report == [(False, "error")]  # off, and said so, when the report left


def test_an_error_the_device_reports_stops_the_session(
    emulator: ScienceMode2Emulator, device: RehaStim2
) -> None:
    safety = SafetyLayer(device, SafetyConfig.for_patient(PATIENT, site=None))
    safety.arm(reason="test")
    loop(safety, 0.3)
    emulator.report_error(-2)
    assert emulator.wait_for(has("error"), WAIT_S)
    deadline = time.monotonic() + WAIT_S
    while safety.state == SafetyState.ARMED and time.monotonic() < deadline:
        safety.check()
        time.sleep(0.01)
    assert "electrode error (-2)" in safety.stop_reason


def test_a_silent_port_and_a_missing_port_are_clear_errors() -> None:
    master, slave = os.openpty()
    try:
        with pytest.raises(DeviceError, match="no ScienceMode2 Init"):
            RehaStim2(os.ttyname(slave), connect_timeout_s=0.3).open()
    finally:
        os.close(master)
        os.close(slave)
    with pytest.raises(DeviceError) as refused:
        RehaStim2("/dev/nonexistent-rehastim").open()
    assert str(refused.value) == (
        "cannot open the stimulator port: there is no port /dev/nonexistent-rehastim (plug the "
        "device in, or check the port's name)"
    )


def test_a_port_that_cannot_be_set_up_is_a_device_error_not_a_traceback() -> None:
    # pyserial lets termios.error through from tcsetattr (a pty another program holds in
    # another mode): not an OSError, it escaped RehaStim2.open and a session's start was a 500
    import termios

    def refusing(*_args: object, **_kwargs: object) -> object:
        raise termios.error(22, "Invalid argument")

    with pytest.raises(DeviceError, match="cannot open the stimulator port /dev/ttyX"):
        RehaStim2("/dev/ttyX", serial_factory=refusing).open()


def test_the_emulator_refuses_out_of_range_parameters(
    emulator: ScienceMode2Emulator, device: RehaStim2
) -> None:
    with pytest.raises(DeviceError, match="before its channel list was started"):
        device.update(COMMAND)
    with pytest.raises(DeviceError, match="wrong mode"):  # the device's own check
        device._transact(Command.START_CHANNEL_LIST_MODE, [0, 0, 200, 20])
    device.start([1], 30.0)
    with pytest.raises(DeviceError, match="parameter error"):
        device._transact(Command.START_CHANNEL_LIST_MODE, [0, 2, 88, 20])  # 600 µs
    with pytest.raises(DeviceError, match="out-of-range"):
        device.update(StimulationCommand((ChannelCommand(1, 140.0, 200.0),)))
    assert not emulator.stimulating
    assert isinstance(emulator.events[-1], EmulatorEvent)


def test_cli_emulator_serves_a_port(capsys: pytest.CaptureFixture[str]) -> None:
    from tremorlab.cli import main

    assert main(["fes", "emulator", "--seconds", "0.1"]) == 0
    assert capsys.readouterr().out.startswith("ScienceMode2 emulator on /dev/")


def test_two_faults_before_one_read_are_both_kept_first_first() -> None:
    # before, the second overwrote the first: an electrode error followed by the device's
    # restart read as the restart alone
    device = RehaStim2("loop://")
    device._set_fault("the stimulator reported: electrode error (-2)")
    device._set_fault("the stimulator restarted (it sent Init during stimulation)")
    assert device.fault() == (
        "the stimulator reported: electrode error (-2); then the stimulator restarted (it sent "
        "Init during stimulation)"
    )
    assert device.fault() is None
    for _ in range(500):  # a device repeating itself
        device._set_fault("the stimulator reported: electrode error (-2)")
    message = device.fault()
    assert message is not None and len(message) < 1100


def _packets_until(fd: int, command: Command, timeout_s: float) -> Packet:
    """Read the host's end of the pty until a packet of ``command`` comes."""
    parser = PacketParser()
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        if select.select([fd], [], [], left)[0]:
            for p in parser.feed(os.read(fd, 4096)):
                if isinstance(p, Packet) and p.command == command:
                    return p
    raise AssertionError(f"no {command.name} within {timeout_s} s")


def test_a_starved_device_reads_what_waits_before_it_judges_its_watchdog() -> None:
    # a device buffers what the line brings and reads it before it judges its watchdog: before,
    # the emulator judged first, and its thread, kept off the CPU past the watchdog while the
    # host's keepalives came, stopped on waking (a false watchdog on a loaded machine)
    release = threading.Event()

    def sink(output: StimulationCommand) -> None:
        if output.active:  # the emulator's thread is held here, as a scheduler may hold it
            release.wait(WAIT_S)

    with ScienceMode2Emulator(on_stimulation=sink, watchdog_s=0.2) as emulator:
        fd = os.open(emulator.port, os.O_RDWR | os.O_NOCTTY)
        numbers = iter(range(256))

        def send(command: Command, data: list[int] | None = None) -> None:
            os.write(fd, encode_packet(next(numbers), command, data or []))

        try:
            send(Command.INIT_ACK, [0])
            send(Command.INIT_CHANNEL_LIST_MODE, encode_channel_list_init([1], 30.0))
            start = StimulationCommand((ChannelCommand(1, 10.0, 200.0),))
            send(Command.START_CHANNEL_LIST_MODE, encode_channel_list_start(start))
            assert emulator.wait_for(has("start"), WAIT_S)
            started = next(e for e in emulator.events if e.kind == "start").host_time_s
            while time.monotonic() - started < 2 * emulator.watchdog_s:  # keepalives in time
                send(Command.WATCHDOG)
                time.sleep(0.05)
            send(Command.GET_STIMULATION_MODE)
            release.set()
            mode = _packets_until(fd, Command.GET_STIMULATION_MODE_ACK, WAIT_S)
            assert mode.data == bytes([0, 2])  # still stimulating when it read the question
        finally:
            release.set()
            os.close(fd)
