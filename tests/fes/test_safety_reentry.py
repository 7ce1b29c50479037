"""The safety layer against stops that come at awkward moments (a review of 2026-12-24).

A stop made on the stepping thread itself: `guarded()`'s SIGTERM handler, which Python runs on
the main thread between two bytecodes, re-entering the stimulator's RLock, in the middle of a
step, an update or an arm. An e-stop pressed while a reset holds the stimulator. Settings that
are NaN. A clock that reads back, or that cannot be read on a stop path.
"""

import math
import os
import signal
import threading
from typing import Any

import pytest

from tests.fes._stimulators import Clock, RecordingStimulator
from tremorlab.errors import ConfigError
from tremorlab.fes import (
    ChannelCommand,
    ChannelLimits,
    InterlockError,
    SafetyConfig,
    SafetyLayer,
    SafetyState,
    StimulationCommand,
)
from tremorlab.fes.stimulators.guard import guarded

LIMITS = (ChannelLimits(1, 25.0, 400.0), ChannelLimits(2, 20.0, 300.0))
CMD = StimulationCommand((ChannelCommand(1, 20.0, 200.0), ChannelCommand(2, 15.0, 200.0)))
FULL = StimulationCommand((ChannelCommand(1, 25.0, 400.0),))


class Reentering(RecordingStimulator):
    """Runs ``hook`` once, the next time the layer calls ``at`` (fault, update or start)."""

    def __init__(self, clock: Clock, at: str) -> None:
        super().__init__(clock)
        self.at = at
        self.hook: Any = None

    def _maybe(self, where: str) -> None:
        if self.hook is not None and where == self.at:
            hook, self.hook = self.hook, None
            hook()

    def fault(self) -> str | None:  # polled by step() after its state check, before its send
        self._maybe("fault")
        return super().fault()

    def update(self, command: StimulationCommand) -> None:
        self._maybe("update")
        super().update(command)

    def start(self, channels: Any, frequency_hz: float) -> None:
        self._maybe("start")
        super().start(channels, frequency_hz)


def _stimulating(at: str) -> tuple[SafetyLayer, Reentering, Clock]:
    clock = Clock()
    stim = Reentering(clock, at)
    safety = SafetyLayer(stim, SafetyConfig(LIMITS), clock=clock)
    safety.arm(reason="test")
    for _ in range(10):  # on the ramp: every step sends an update
        safety.step(CMD, sensor_time_s=clock.advance(0.02))
    assert safety.applied.active
    return safety, stim, clock


@pytest.mark.parametrize("at", ["fault", "update"])
def test_a_shutdown_made_during_a_step_on_its_own_thread_is_the_last_word(at: str) -> None:
    # before: the step went on and sent its update after the stop ("update" last), and the
    # layer, stopped, never sent another stop: the device ran until its own watchdog
    safety, stim, clock = _stimulating(at)
    stim.hook = lambda: safety.shutdown("SIGTERM received")
    safety.step(CMD, sensor_time_s=clock.advance(0.02))
    assert stim.calls[-1].kind == "stop"
    assert safety.state == SafetyState.STOPPED and not safety.applied.active
    for _ in range(20):  # and nothing is sent afterwards
        safety.step(CMD, sensor_time_s=clock.advance(0.02))
    assert stim.calls[-1].kind == "stop" and not stim.running


def test_a_shutdown_made_during_the_arms_start_is_not_undone() -> None:
    # before: the arm set ARMED over the terminal stop, and the steps stimulated
    clock = Clock()
    stim = Reentering(clock, "start")
    safety = SafetyLayer(stim, SafetyConfig(LIMITS), clock=clock)
    stim.hook = lambda: safety.shutdown("SIGTERM received")
    with pytest.raises(InterlockError, match="stopped while arming"):
        safety.arm(reason="test")
    for _ in range(60):
        safety.step(CMD, sensor_time_s=clock.advance(0.02))
    assert safety.state == SafetyState.STOPPED and stim.sent("update") == []
    assert stim.calls[-1].kind == "stop" and not stim.running


def test_a_real_sigterm_while_stepping_under_guarded_leaves_the_device_stopped() -> None:
    seen: list[int] = []
    old = signal.signal(signal.SIGTERM, lambda s, f: seen.append(s))  # the app's own handler
    try:
        clock = Clock()
        stim = Reentering(clock, "fault")
        safety = SafetyLayer(stim, SafetyConfig(LIMITS), clock=clock)
        with guarded(safety, monitor_period_s=None):
            safety.arm(reason="test")
            for _ in range(10):
                safety.step(CMD, sensor_time_s=clock.advance(0.02))
            stim.hook = lambda: os.kill(os.getpid(), signal.SIGTERM)  # handled right here
            safety.step(CMD, sensor_time_s=clock.advance(0.02))
        assert seen == [signal.SIGTERM]  # the app's handler ran too
        assert stim.calls[-1].kind == "stop" and not stim.running
    finally:
        signal.signal(signal.SIGTERM, old)


class _GatedLock:
    """The stimulator's RLock, holding one named thread back before it takes it (a legal
    scheduling: lock hand-off is not first come, first served)."""

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self.gate = threading.Event()
        self.gated = ""
        self.waiting = threading.Event()

    def __enter__(self) -> "_GatedLock":
        if threading.current_thread().name == self.gated:
            self.waiting.set()
            self.gate.wait(10)
        self._lock.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self._lock.release()


def test_an_e_stop_pressed_while_a_reset_holds_the_device_keeps_its_latch() -> None:
    # clinician A releases the e-stop and enables FES while clinician B presses it again;
    # before, the reset cleared B's flag, A's arm won the lock and ramp updates went out
    # until B's e-stop landed
    clock = Clock()
    stim = RecordingStimulator(clock)
    lock = _GatedLock()
    stim.lock = lock  # type: ignore[assignment]
    safety = SafetyLayer(stim, SafetyConfig(LIMITS[:1]), clock=clock)
    safety.arm(reason="test")
    safety.estop("first press")
    lock.gated = "estop-B"
    b = threading.Thread(target=safety.estop, args=("B presses it",), name="estop-B")

    def reset_by_a() -> None:
        with lock:  # A holds the device when B presses
            b.start()
            assert lock.waiting.wait(5)
            safety.reset_estop(reason="A releases it")

    a = threading.Thread(target=reset_by_a)
    a.start()
    a.join(5)
    assert safety.state == SafetyState.ESTOPPED and safety.estop_requested
    n = len(stim.calls)
    with pytest.raises(InterlockError, match="e-stop is latched"):
        safety.arm(reason="A enables FES")
    for _ in range(5):
        safety.step(CMD, sensor_time_s=clock.advance(0.02))
    assert stim.calls[n:] == []
    lock.gate.set()
    b.join(5)
    assert not b.is_alive() and safety.state == SafetyState.ESTOPPED
    safety.reset_estop(reason="A releases it, now that nobody presses")
    assert safety.state == SafetyState.STOPPED and not safety.estop_requested


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("ramp_s", math.nan),
        ("max_pulse_width_slew_us_per_s", math.nan),
        ("future_tolerance_s", math.nan),
        ("future_tolerance_s", -0.1),
        ("device_watchdog_s", math.nan),
        ("device_watchdog_s", math.inf),
    ],
)
def test_settings_that_would_switch_a_protection_off_are_refused(option: str, value: float) -> None:
    # NaN compares false: a NaN ramp gave the full output on the first step, a NaN future
    # tolerance accepted a sample 10 s ahead and kept check() armed through a 5 s hang, a NaN
    # watchdog allowed an arm 10 ms after a stop the device had not confirmed
    with pytest.raises(ConfigError):
        SafetyLayer(RecordingStimulator(Clock()), SafetyConfig(LIMITS, **{option: value}))


def test_a_clock_that_reads_back_adds_no_ramp() -> None:
    # the layer's clock 30 ms late at every other step (within the 50 ms future tolerance)
    clock = Clock()
    stim = RecordingStimulator(clock)
    safety = SafetyLayer(stim, SafetyConfig(LIMITS[:1]), clock=clock)
    safety.arm(reason="test")
    t0 = true = clock.t
    for k in range(20):
        true += 0.02
        clock.t = true - (0.03 if k % 2 else 0.0)
        safety.step(FULL, sensor_time_s=true)
    assert safety.applied.for_channel(1).current_ma <= 25.0 * (true - t0)  # 25 mA/s


class _FlakyClock(Clock):
    fail = False

    def __call__(self) -> float:
        if self.fail:
            self.fail = False
            raise OSError("clock read failed")
        return self.t


def test_an_e_stop_is_sent_when_the_clock_cannot_be_read() -> None:
    # before: estop() raised before sending anything, and its flag stayed up for good (reset
    # did nothing, arm was refused for the rest of the session)
    clock = _FlakyClock()
    stim = RecordingStimulator(clock)
    safety = SafetyLayer(stim, SafetyConfig(LIMITS[:1]), clock=clock)
    safety.arm(reason="test")
    for _ in range(60):
        safety.step(FULL, sensor_time_s=clock.advance(0.02))
    clock.fail = True
    safety.estop("button")
    assert stim.calls[-1].kind == "stop" and safety.state == SafetyState.ESTOPPED
    assert math.isfinite(safety.log[-1].time_s)  # logged at the newest time it had seen
    safety.reset_estop(reason="clinician")
    safety.arm(reason="again")
    assert safety.state == SafetyState.ARMED
    clock.fail = True
    safety.stop("disable")  # the other stop paths alike
    assert stim.calls[-1].kind == "stop"
