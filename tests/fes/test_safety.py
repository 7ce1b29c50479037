"""The safety layer: clamps, ramps, staleness, keep-alives, latched stops, e-stop, the log."""

import itertools
import math
import threading
from collections.abc import Sequence

import pytest

from tests.fes._stimulators import Clock, RecordingStimulator
from tremorlab.errors import ConfigError, DeviceError
from tremorlab.fes import (
    ChannelCommand,
    ChannelLimits,
    InterlockError,
    PatientConfig,
    SafetyConfig,
    SafetyLayer,
    SafetyState,
    SiteLimitError,
    SiteLimits,
    StiffnessController,
    StimulationCommand,
)
from tremorlab.fes.stimulation import MuscleChannel
from tremorlab.fes.stimulators.sciencemode2 import main_interval_ms

LIMITS = (ChannelLimits(1, 25.0, 400.0), ChannelLimits(2, 20.0, 300.0))
DT = 0.02


def make(**options: float) -> tuple[SafetyLayer, RecordingStimulator, Clock]:
    clock = Clock()
    stim = RecordingStimulator(clock)
    safety = SafetyLayer(stim, SafetyConfig(LIMITS, **options), clock=clock)  # type: ignore[arg-type]
    return safety, stim, clock


def cmd(c1: tuple[float, float], c2: tuple[float, float] = (0.0, 0.0)) -> StimulationCommand:
    return StimulationCommand((ChannelCommand(1, *c1), ChannelCommand(2, *c2)))


def run(safety: SafetyLayer, clock: Clock, command: StimulationCommand, seconds: float) -> None:
    for _ in range(round(seconds / DT)):
        t = clock.advance(DT)
        safety.step(command, sensor_time_s=t)


def test_configured_limits_must_lie_inside_the_device_limits() -> None:
    stim = RecordingStimulator(Clock())
    for bad, match in (
        ((ChannelLimits(1, 131.0, 300.0),), "current limit"),
        ((ChannelLimits(1, 20.0, 501.0),), "pulse widths"),
        ((ChannelLimits(1, 20.0, 300.0, min_pulse_width_us=10.0),), "pulse widths"),
        ((ChannelLimits(9, 20.0, 300.0),), "not one of the device"),
        ((ChannelLimits(1, 20.0, 300.0), ChannelLimits(1, 20.0, 300.0)), "twice"),
        ((), "no channel"),
    ):
        with pytest.raises(ConfigError, match=match):
            SafetyLayer(stim, SafetyConfig(bad))
    with pytest.raises(ConfigError, match="stale_after_s"):
        SafetyLayer(stim, SafetyConfig(LIMITS, stale_after_s=0.0))
    # the ScienceMode2 main interval: 8-1025 ms
    with pytest.raises(
        ConfigError,
        match="the stimulation frequency must be within the device's 0.976-125 Hz, not 200 Hz",
    ):
        SafetyLayer(stim, SafetyConfig(LIMITS, frequency_hz=200.0))
    SafetyLayer(stim, SafetyConfig(LIMITS, frequency_hz=125.0))


def test_nothing_is_sent_before_arming() -> None:
    safety, stim, clock = make()
    run(safety, clock, cmd((20, 200)), 1.0)
    assert stim.calls == [] and safety.state == SafetyState.DISARMED


def test_hard_clamps_and_the_start_ramp() -> None:
    safety, stim, clock = make(ramp_s=1.0)
    safety.arm(reason="test")
    assert stim.calls[0].kind == "start"
    run(safety, clock, cmd((100.0, 900.0), (100.0, 900.0)), 3.0)
    updates = stim.sent("update")
    first = updates[0].command
    assert first is not None
    # the current starts at ramp × dt (25 mA/s × 20 ms = 0.5 mA, rounded down to 0: off) ...
    currents = [u.command.for_channel(1).current_ma for u in updates if u.command]
    assert currents == sorted(currents) and currents[0] <= 25.0 * 2 * DT
    # ... and ends at the clamp, never above
    last = safety.applied
    assert last.for_channel(1) == ChannelCommand(1, 25.0, 400.0)
    assert last.for_channel(2) == ChannelCommand(2, 20.0, 300.0)
    for u in updates:
        assert u.command is not None
        for c, lim in zip(u.command.channels, LIMITS, strict=True):
            assert c.current_ma <= lim.max_current_ma and c.pulse_width_us <= lim.max_pulse_width_us


def test_increases_are_slew_limited_and_decreases_are_immediate() -> None:
    safety, stim, clock = make(ramp_s=0.0, max_pulse_width_slew_us_per_s=500.0)
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 400)), 2.0)
    pws = [u.command.for_channel(1).pulse_width_us for u in stim.sent("update") if u.command]
    # starts from the minimum pulse width (rounded down to whole µs: the clock's dt is inexact)
    assert 20.0 + 500.0 * DT - 1 <= pws[0] <= 20.0 + 500.0 * DT
    assert all(b - a <= 500.0 * DT + 1e-9 for a, b in itertools.pairwise(pws))
    assert pws[-1] == 400.0
    run(safety, clock, cmd((20, 50)), DT)
    assert safety.applied.for_channel(1).pulse_width_us == 50.0  # down at once
    run(safety, clock, cmd((0, 0)), DT)
    assert not safety.applied.active


def test_charge_cap_shortens_the_pulse() -> None:
    clock = Clock()
    stim = RecordingStimulator(clock)
    limits = (ChannelLimits(1, 25.0, 500.0, max_charge_per_phase_uc=5.0),)
    safety = SafetyLayer(stim, SafetyConfig(limits, ramp_s=0.0), clock=clock)
    safety.arm(reason="test")
    run(safety, clock, StimulationCommand((ChannelCommand(1, 25.0, 500.0),)), 2.0)
    c = safety.applied.for_channel(1)
    assert c.current_ma == 25.0 and c.pulse_width_us == 200.0  # 5 µC / 25 mA
    assert c.charge_per_phase_uc <= 5.0


def test_every_command_is_logged_with_its_charge_per_phase() -> None:
    safety, stim, clock = make(ramp_s=0.0)
    safety.arm(reason="operator A")
    run(safety, clock, cmd((25, 400), (20, 300)), 1.0)
    updates = [r for r in safety.log if r.kind == "update"]
    assert len(updates) == len(stim.sent("update"))
    for rec in updates:
        for ch, q in zip(rec.channels, rec.charge_per_phase_uc, strict=True):
            assert q == pytest.approx(ch.current_ma * ch.pulse_width_us / 1000 if ch.active else 0)
    assert updates[-1].charge_per_phase_uc == pytest.approx((10.0, 6.0))
    assert safety.log[0].kind == "arm" and safety.log[0].message == "operator A"


def test_stale_sensor_data_stop_and_the_stop_is_latched() -> None:
    safety, stim, clock = make()
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 1.0)
    assert safety.applied.active
    t = clock.advance(0.2)
    safety.step(cmd((20, 200)), sensor_time_s=t - 0.16)  # newest sample 160 ms old
    assert safety.state == SafetyState.STOPPED and "stale sensor data" in safety.stop_reason
    assert stim.calls[-1].kind == "stop" and not safety.applied.active
    n = len(stim.calls)
    run(safety, clock, cmd((20, 200)), 1.0)  # fresh data again: still nothing
    assert len(stim.calls) == n
    safety.arm(reason="re-armed after checking the sensor")
    assert stim.calls[-1].kind == "start"
    assert [r.kind for r in safety.log if r.kind in ("arm", "stop")] == ["arm", "stop", "arm"]


def test_a_hung_loop_is_stopped_by_check() -> None:
    safety, stim, clock = make()
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 0.5)
    clock.advance(0.1)
    assert safety.check() == SafetyState.ARMED
    clock.advance(0.1)
    assert safety.check() == SafetyState.STOPPED
    assert stim.calls[-1].kind == "stop"


def _streaming(**options: float) -> tuple[SafetyLayer, RecordingStimulator, Clock]:
    """Armed, after 0.5 s of samples every 20 ms (the newest at the clock's time)."""
    safety, stim, clock = make(**options)
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 0.5)
    return safety, stim, clock


STALE_200 = "stale sensor data: newest valid sample 200 ms old (limit 150 ms)"


def test_a_stale_stop_the_monitors_lateness_explains_is_said_as_this_computers() -> None:
    # the sensor sends; this computer stalls (its load, a paused process): the monitor's check,
    # due 20 ms after the last sample, comes 180 ms late and finds it 200 ms old. The stop is
    # right; the reason says the monitor was late, not only "stale sensor data"
    for due_age_s in (DT, 0.045):  # the newest sample's age when the check was due: to 50 ms
        safety, stim, clock = _streaming()
        clock.advance(due_age_s)
        due = clock.t
        clock.advance(0.2 - due_age_s)
        assert safety.check(due_s=due) == SafetyState.STOPPED
        late_ms = round(1000 * (0.2 - due_age_s))
        clause = (
            f"; the safety monitor ran {late_ms} ms late (this computer was overloaded or "
            "paused), so the sensor may not be at fault"
        )
        assert safety.stop_reason == STALE_200 + clause, due_age_s
        assert safety.stop_delay_clause == clause
        assert safety.stop_delay_from_s == due  # when the computer's part began
        assert stim.calls[-1].kind == "stop"
    # a later stop that ends the session keeps the clause with the first reason
    safety.shutdown("session ended")
    assert safety.stop_reason == STALE_200 + clause + "; then session ended"
    assert safety.stop_delay_clause == clause and safety.stop_delay_from_s == due


def test_a_stale_stop_the_monitors_lateness_does_not_explain_blames_the_sensor() -> None:
    # a sensor that went silent: the check was due when the newest sample was more than a
    # third of the limit old, so its lateness does not explain the age, however it came
    cases = [
        (0.2, 0.0),  # on time
        (0.196, 0.004),  # a few ms late
        (0.145, 0.055),  # due at 145 ms (just before the limit), 55 ms late
        (0.06, 0.14),  # due at 60 ms, 140 ms late
    ]
    for due_age_s, late_s in cases:
        safety, _, clock = _streaming()
        clock.advance(due_age_s)
        due = clock.t
        clock.advance(late_s)
        assert safety.check(due_s=due) == SafetyState.STOPPED
        assert safety.stop_reason == STALE_200, (due_age_s, late_s)
        assert safety.stop_delay_clause == ""
    # the same silence found by checks every 20 ms, each a little late (0-10 ms): never a clause
    for late_s in (0.0, 0.001, 0.002, 0.005, 0.01):
        safety, _, clock = _streaming()
        while safety.state == SafetyState.ARMED:
            due = clock.t + DT  # a period after the last check (the monitor's clock read)
            clock.t = due + late_s
            safety.check(due_s=due)
        assert safety.stop_reason.startswith("stale sensor data: newest valid sample")
        assert safety.stop_delay_clause == "", late_s
    # a check called without due_s (no period), or with a due time that is not a number
    for due_s in (None, math.nan):
        safety, _, clock = _streaming()
        clock.advance(0.2)
        assert safety.check(due_s=due_s) == SafetyState.STOPPED
        assert safety.stop_reason == STALE_200


def test_the_stop_latches_whatever_the_due_time_passed() -> None:
    # the words are made before the latch: a due time of the wrong type must not keep it off
    safety, stim, clock = _streaming()
    clock.advance(0.2)
    assert safety.check(due_s="soon") == SafetyState.STOPPED  # type: ignore[arg-type]
    assert safety.stop_reason == STALE_200 and stim.calls[-1].kind == "stop"


class _SlowLock:
    """The stimulator's lock, held by a command on another thread for ``wait_s`` (on the fake
    clock) before this thread gets it."""

    def __init__(self, lock: object, clock: Clock, wait_s: float) -> None:
        self.lock, self.clock, self.wait_s = lock, clock, wait_s

    def __enter__(self) -> None:
        self.clock.advance(self.wait_s)
        self.lock.__enter__()  # type: ignore[attr-defined]

    def __exit__(self, *exc: object) -> None:
        self.lock.__exit__(*exc)  # type: ignore[attr-defined]


def test_a_stale_stop_after_the_monitor_waited_for_the_stimulator_says_so() -> None:
    # the check is due on time but waits 180 ms for the lock (a command awaiting a slow
    # acknowledgement on the reader's thread, which reads nothing meanwhile)
    safety, stim, clock = _streaming()
    clock.advance(DT)
    real = stim.lock
    stim.lock = _SlowLock(real, clock, 0.18)  # type: ignore[assignment]
    try:
        assert safety.check(due_s=clock.t) == SafetyState.STOPPED
    finally:
        stim.lock = real
    assert safety.stop_reason == (
        STALE_200 + "; the safety monitor waited 180 ms for the stimulator, so the sensor may "
        "not be at fault"
    )
    # a wait of less than half the lateness: the monitor was late besides
    safety, stim, clock = _streaming()
    due = clock.advance(DT)
    clock.advance(0.1)
    stim.lock = _SlowLock(real, clock, 0.08)  # type: ignore[assignment]
    try:
        assert safety.check(due_s=due) == SafetyState.STOPPED
    finally:
        stim.lock = real
    assert safety.stop_reason == (
        STALE_200 + "; the safety monitor ran 180 ms late (this computer was overloaded or "
        "paused), so the sensor may not be at fault"
    )


def test_a_sample_received_too_long_before_its_step_is_said_as_this_computers() -> None:
    # the step brings the newest sample, received 180 ms before: it waited on this computer
    safety, stim, clock = _streaming()
    t = clock.advance(0.2)
    safety.step(cmd((20, 200)), sensor_time_s=t - 0.18)
    assert safety.stop_reason == (
        "stale sensor data: newest valid sample 180 ms old (limit 150 ms); this computer had "
        "received it in time but processed it late, so the delay was not the sensor's"
    )
    assert safety.stop_delay_from_s == t - 0.18
    # ... of which the step waited 170 ms for the stimulator's lock
    safety, stim, clock = _streaming()
    t = clock.advance(0.03)
    real = stim.lock
    stim.lock = _SlowLock(real, clock, 0.17)  # type: ignore[assignment]
    try:
        safety.step(cmd((20, 200)), sensor_time_s=t - 0.01)
    finally:
        stim.lock = real
    assert safety.stop_reason == (
        "stale sensor data: newest valid sample 180 ms old (limit 150 ms); this computer had "
        "received it in time but processed it late (170 ms of the delay waiting for the "
        "stimulator), so the delay was not the sensor's"
    )
    # an older sample than the newest seen brings no such clause: the newest is what is stale
    safety, _, clock = _streaming()
    newest = clock.t
    clock.advance(0.2)
    safety.step(cmd((20, 200)), sensor_time_s=newest - DT)
    assert safety.stop_reason == STALE_200
    # ... nor the newest sample brought again (a caller stepping on a timer while the sensor
    # is silent): it is no news of the sensor
    safety, _, clock = _streaming()
    newest = clock.t
    clock.advance(0.2)
    safety.step(cmd((20, 200)), sensor_time_s=newest)
    assert safety.stop_reason == STALE_200 and safety.stop_delay_clause == ""
    assert math.isnan(safety.stop_delay_from_s)


def test_the_monitors_clause_holds_up_to_a_third_of_the_limit_exactly() -> None:
    # binary fractions, so the boundary is exact: limit 3/16 s, a third of it 1/16 s. Due when
    # the newest sample was 1/16 s old: the clause; 1/1024 s older: none
    for extra_s, clause in ((0.0, True), (2.0**-10, False)):
        safety, _, clock = make(stale_after_s=0.1875)
        safety.arm(reason="test")
        clock.t = 100.0
        safety.step(cmd((20, 200)), sensor_time_s=100.0)
        clock.t = 100.25
        assert safety.check(due_s=100.0625 + extra_s) == SafetyState.STOPPED
        assert bool(safety.stop_delay_clause) is clause, extra_s


def test_freshness_and_the_ramp_are_counted_from_the_devices_start() -> None:
    # a stimulator that takes 180 ms to start (output off): the first sample after it is
    # still in time. Counted from the arm's call, the first check after the start stopped
    clock = Clock()

    class SlowStart(RecordingStimulator):
        def start(self, channels: Sequence[int], frequency_hz: float) -> None:
            clock.advance(0.18)
            super().start(channels, frequency_hz)

    safety = SafetyLayer(SlowStart(clock), SafetyConfig(LIMITS), clock=clock)
    safety.arm(reason="test")
    assert safety.check() == SafetyState.ARMED
    clock.advance(0.1)
    assert safety.check() == SafetyState.ARMED  # 100 ms after the start
    clock.advance(0.06)
    assert safety.check() == SafetyState.STOPPED  # 160 ms after it, and no sample
    assert safety.stop_reason == "stale sensor data: newest valid sample 160 ms old (limit 150 ms)"
    # nor does the start's time count as ramp: 20 ms after it, a 20 ms step of the ramp (25
    # mA/s: 0.5 mA, below the device's 1 mA step), not 150 ms of it (3.75 mA, 3 mA at once)
    safety = SafetyLayer(SlowStart(clock), SafetyConfig(LIMITS, ramp_s=1.0), clock=clock)
    safety.arm(reason="test")
    t = clock.advance(DT)
    safety.step(cmd((25, 200)), sensor_time_s=t)
    assert safety.state == SafetyState.ARMED
    assert safety.applied.for_channel(1).current_ma <= 25.0 * DT
    # nor as time since the last packet: the first keep-alive (output off, samples every
    # 20 ms) comes 0.5 s after the start, not 0.5 s after the arm's call (0.32 s after it)
    stim = SlowStart(clock)
    safety = SafetyLayer(stim, SafetyConfig(LIMITS, keepalive_interval_s=0.5), clock=clock)
    safety.arm(reason="test")
    started = clock.t
    while not stim.sent("keepalive") and clock.t < started + 2.0:
        t = clock.advance(DT)
        safety.step(cmd((0, 0)), sensor_time_s=t)
    assert stim.sent("keepalive")[0].time_s - started == pytest.approx(0.5, abs=DT)


def test_a_clock_that_fails_after_the_start_takes_the_arms_time() -> None:
    # the read after the stimulator's start fails: freshness counts from the arm's own read,
    # not from an older time the layer had seen (that stopped at once, for data "stale" since
    # before the arm)
    clock = Clock()
    reads = [0]

    def failing_once() -> float:
        reads[0] += 1
        if reads[0] == 2:  # the arm's second read: after the start
            raise OSError("clock read failed")
        return clock()

    safety = SafetyLayer(RecordingStimulator(clock), SafetyConfig(LIMITS), clock=failing_once)
    clock.advance(5.0)
    safety.arm(reason="test")
    assert reads[0] == 2
    clock.advance(0.1)
    assert safety.check() == SafetyState.ARMED


def test_keepalives_only_follow_fresh_sensor_samples() -> None:
    safety, stim, clock = make(ramp_s=0.0, keepalive_interval_s=0.5)
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 1.0)  # reaches a constant output
    before = len(stim.sent("keepalive"))
    run(safety, clock, cmd((20, 200)), 2.0)
    assert len(stim.sent("keepalive")) - before in (3, 4)  # every 0.5 s
    # the same sample over and over sends nothing at all, however long
    n, stale_t = len(stim.calls), clock.t
    for _ in range(5):
        clock.advance(0.02)
        safety.step(cmd((20, 200)), sensor_time_s=stale_t)
    assert len(stim.calls) == n
    clock.advance(0.1)
    safety.step(cmd((20, 200)), sensor_time_s=stale_t)  # now 200 ms old: stop
    assert stim.calls[-1].kind == "stop"


def test_a_timestamp_from_the_future_stops() -> None:
    safety, _stim, clock = make()
    safety.arm(reason="test")
    safety.step(cmd((20, 200)), sensor_time_s=clock.t + 1.0)
    assert safety.state == SafetyState.STOPPED and "ahead of the clock" in safety.stop_reason


def test_a_device_error_stops() -> None:
    safety, stim, clock = make()
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 0.5)
    stim.fail_next = True
    run(safety, clock, cmd((20, 300)), DT)
    assert safety.state == SafetyState.STOPPED and "injected failure" in safety.stop_reason
    assert stim.calls[-1].kind == "stop" and safety.stop_confirmed


def test_a_stop_frame_lost_is_sent_again_at_once() -> None:
    # one frame lost on the line: before, the layer sent nothing more and the device went on
    # stimulating until its own watchdog (1.2 s), a later e-stop included
    safety, stim, clock = make()
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 0.5)
    stim.fail_next = True
    safety.stop("operator stop")
    assert [c.failed for c in stim.sent("stop")] == [True, False]
    assert safety.stop_confirmed and not stim.running
    assert any("confirmed a stop sent again" in r.message for r in safety.log if r.kind == "fault")
    safety.arm(reason="at once: the device confirmed the stop")
    assert stim.calls[-1].kind == "start"


def test_after_an_unconfirmed_stop_only_stops_are_sent() -> None:
    safety, stim, clock = make()
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 0.5)
    stim.fail_stops = True  # the device confirms no stop
    safety.stop("operator stop")
    assert [c.failed for c in stim.sent("stop")] == [True, True]
    assert not safety.stop_confirmed
    assert any("watchdog" in r.message for r in safety.log if r.kind == "fault")
    n = len(stim.calls)
    run(safety, clock, cmd((20, 200)), 1.0)
    safety.check()
    assert len(stim.calls) == n  # no update, no keep-alive: nothing feeds the watchdog
    # re-arming waits until the device's own watchdog must have acted
    with pytest.raises(InterlockError, match="did not confirm the last stop"):
        safety.arm(reason="too soon")
    # a later stop or e-stop sends the stop again, once each (each attempt holds the lock for
    # up to an acknowledgement timeout); a second e-stop too; once confirmed, arming is allowed
    safety.estop("button")
    assert [c.kind for c in stim.calls[n:]] == ["stop"] and not safety.stop_confirmed
    safety.estop("button again")
    assert [c.kind for c in stim.calls[n:]] == ["stop", "stop"] and not safety.stop_confirmed
    stim.fail_stops = False
    safety.stop("again")
    assert stim.calls[-1].kind == "stop" and safety.stop_confirmed
    safety.reset_estop(reason="cleared")
    safety.arm(reason="the device confirmed a stop")
    assert stim.calls[-1].kind == "start"


def test_a_stop_interrupted_on_its_way_is_unconfirmed_and_sent_again() -> None:
    # On the main thread (docs/fes.md's loop under guarded()), Ctrl-C's KeyboardInterrupt or the
    # guard's SIGTERM handler's SystemExit can be raised inside the stimulator's stop, while it
    # waits for the acknowledgement (or before its frame left). Before, the layer had already
    # marked the device stopped: the stop counted as confirmed, and the end of the guarded block
    # (its shutdown) sent nothing, so a lost frame left the output to the device's watchdog.
    safety, stim, clock = make()
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 0.5)
    stop = stim.stop

    def interrupted() -> None:
        stim.stop = stop  # type: ignore[method-assign]
        raise KeyboardInterrupt

    stim.stop = interrupted  # type: ignore[method-assign]
    n = len(stim.calls)
    with pytest.raises(KeyboardInterrupt):
        safety.stop("operator stop")
    assert not safety.stop_confirmed
    with pytest.raises(InterlockError, match="did not confirm the last stop"):
        safety.arm(reason="too soon")
    safety.shutdown("session ended")  # guarded()'s end of the block
    assert [c.kind for c in stim.calls[n:]] == ["stop"] and safety.stop_confirmed
    assert safety.state == SafetyState.STOPPED and safety.stop_reason.startswith("operator stop")


def test_an_unconfirmed_stop_is_not_sent_again_once_the_device_watchdog_has_acted() -> None:
    safety, stim, clock = make()
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 0.5)
    stim.fail_stops = True
    safety.stop("operator stop")
    n = len(stim.calls)
    clock.advance(1.3)  # past the device's 1.2 s watchdog: the output has ended by itself
    safety.estop("button")
    safety.shutdown("the session was stopped")
    assert len(stim.calls) == n


def test_a_failed_rearm_is_logged_with_the_fault_that_explains_it() -> None:
    # a re-arm (FES enabled again after a stop) whose start fails: before, the layer, already
    # stopped, kept the earlier stop's reason and logged nothing, and the fault the device had
    # reported (read, and so cleared, to explain the failure) was lost with it
    safety, stim, clock = make()
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 0.2)
    safety.stop("FES disabled by the clinician")
    clock.advance(1.0)
    stim.fail_next = True
    stim.fault_on_failure = "the stimulator port failed: [Errno 5] Input/output error"
    with pytest.raises(DeviceError, match="injected failure of start"):
        safety.arm(reason="FES enabled again")
    want = (
        "device fault: the stimulator port failed: [Errno 5] Input/output error; then device "
        "error at start: injected failure of start"
    )
    assert safety.state == SafetyState.STOPPED and safety.stop_reason == want
    assert safety.log[-1].kind == "stop" and safety.log[-1].message == want
    assert [c.kind for c in stim.calls[-2:]] == ["stop", "start"]  # nothing sent after it
    safety.arm(reason="the device answers again")
    assert safety.state == SafetyState.ARMED


def test_the_ramp_reaches_the_limit_though_the_pulse_width_changes_every_step() -> None:
    # at 50 Hz each step may raise the current by 25 mA/s x 20 ms = 0.5 mA; rounded down to
    # the device's 1 mA step after every update, the ramp stuck at its first milliampere
    safety, stim, clock = make(ramp_s=1.0)
    safety.arm(reason="test")
    t_arm = clock()
    for k in range(round(1.5 / DT)):
        t = clock.advance(DT)
        safety.step(cmd((20, 200 + 10 * (k % 2))), sensor_time_s=t)
    updates = [u for u in stim.sent("update") if u.command is not None]
    # the pulse width changed at every step (from the second on: the first rounds to off)
    assert len(updates) >= round(1.5 / DT) - 3
    for u in updates:  # from zero at 25 mA/s, never faster
        assert u.command.for_channel(1).current_ma <= 25.0 * (u.time_s - t_arm) + 1e-9  # type: ignore[union-attr]
    assert safety.applied.for_channel(1).current_ma == 20.0


def test_a_fault_the_device_reports_stops() -> None:
    safety, stim, clock = make()
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 0.2)
    stim.fault_message = "electrode error (-2)"
    safety.check()
    assert safety.state == SafetyState.STOPPED and "electrode error" in safety.stop_reason


def test_a_fault_reported_while_a_command_was_on_its_way_is_named_first() -> None:
    # an electrode error arrived after the step's fault check, and the device then refused the
    # update that was already on its way ("wrong mode"): the stop reason names the cause
    safety, stim, clock = make()
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 0.5)
    stim.fail_next, stim.fault_on_failure = True, "electrode error (-2)"
    run(safety, clock, cmd((20, 300)), DT)
    assert safety.state == SafetyState.STOPPED and stim.calls[-1].kind == "stop"
    assert safety.stop_reason == (
        "device fault: electrode error (-2); then device error: injected failure of update"
    )
    safety, stim, clock = make()
    stim.fail_next = True  # with no fault pending, the error alone is the reason
    with pytest.raises(DeviceError):
        safety.arm(reason="again")
    assert safety.stop_reason == "device error at start: injected failure of start"


def test_a_fault_reported_while_stopped_refuses_the_next_arm_once() -> None:
    # before, the arm started the device and the first step stopped it again with the old fault
    # as its reason, as though it had just happened
    safety, stim, clock = make()
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 0.2)
    safety.stop("FES disabled by the clinician")
    stim.fault_message = "the stimulator reported: electrode error (-2)"
    clock.advance(1.0)
    n = len(stim.calls)
    with pytest.raises(InterlockError, match=r"while stimulation was off \(the stimulator"):
        safety.arm(reason="FES enabled again")
    assert len(stim.calls) == n and safety.state == SafetyState.STOPPED  # nothing was sent
    assert safety.log[-1].kind == "refused" and "electrode error" in safety.log[-1].message
    safety.arm(reason="electrodes checked")
    assert safety.state == SafetyState.ARMED and stim.calls[-1].kind == "start"


def test_estop_goes_straight_to_zero_and_needs_an_explicit_reset() -> None:
    safety, stim, clock = make()
    safety.arm(reason="test")
    run(safety, clock, cmd((25, 400)), 2.0)
    safety.estop("button")
    assert safety.state == SafetyState.ESTOPPED and stim.calls[-1].kind == "stop"
    with pytest.raises(InterlockError, match="e-stop is latched"):
        safety.arm(reason="try")
    assert stim.calls[-1].kind == "stop"  # the refused arm sent nothing
    safety.reset_estop(reason="cleared by operator")
    assert safety.state == SafetyState.STOPPED
    safety.arm(reason="re-armed")
    assert safety.state == SafetyState.ARMED
    kinds = [r.kind for r in safety.log if r.kind in ("estop", "refused", "reset", "arm")]
    assert kinds == ["arm", "estop", "refused", "reset", "arm"]
    # and the first update after re-arming ramps again from zero
    run(safety, clock, cmd((25, 400)), DT * 2)
    assert safety.applied.for_channel(1).current_ma <= 25.0 * 2 * DT


def test_stopped_at_is_when_the_output_went_to_zero() -> None:
    safety, stim, clock = make()
    assert safety.stopped_at_s is None
    safety.arm(reason="test")
    run(safety, clock, cmd((25, 400)), 1.0)
    t_stop = clock()
    safety.stop("clinician")
    assert safety.stopped_at_s == t_stop and stim.calls[-1].time_s == t_stop
    clock.advance(0.5)
    safety.stop("again")  # already stopped: nothing was running, the first stop's time stays
    safety.estop("button")
    assert safety.stopped_at_s == t_stop and stim.sent("stop")[-1].time_s == t_stop
    # a second running period, ended by an e-stop: its own time
    safety.reset_estop(reason="cleared")
    safety.arm(reason="again")
    run(safety, clock, cmd((25, 400)), 0.5)
    safety.estop("button")
    assert safety.stopped_at_s == clock() > t_stop


def test_maximum_stimulation_time_ends_the_session() -> None:
    safety, _stim, clock = make(ramp_s=0.0, max_stimulation_s=1.0)
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 1.2)
    assert safety.state == SafetyState.STOPPED and "maximum stimulation time" in safety.stop_reason
    assert safety.stimulation_time_s == pytest.approx(1.0, abs=2 * DT)
    with pytest.raises(InterlockError, match="cannot restart"):
        safety.arm(reason="try")


def test_only_time_with_an_active_output_counts_towards_the_maximum() -> None:
    # stimulation_time_s: "seconds of this session with an active output"; armed with the
    # output off (the controller suspended while the tremor is low) uses none of the 40 min
    safety, _stim, clock = make(ramp_s=0.0, max_stimulation_s=1.0)
    safety.arm(reason="test")
    run(safety, clock, cmd((0, 0)), 3.0)
    assert safety.state == SafetyState.ARMED and safety.stimulation_time_s == 0.0
    run(safety, clock, cmd((20, 200)), 0.5)
    run(safety, clock, cmd((0, 0)), 1.0)
    assert safety.state == SafetyState.ARMED
    assert safety.stimulation_time_s == pytest.approx(0.5, abs=2 * DT)
    run(safety, clock, cmd((20, 200)), 0.7)
    assert "maximum stimulation time" in safety.stop_reason


def test_the_session_length_is_counted_from_the_first_arm_whatever_the_output_did() -> None:
    # SCIENCE.md: "a maximum session length (default 40 min)". Before, only the time with an
    # active output counted: 10 s on / 10 s off, a session was still armed after 60 min
    safety, _stim, clock = make(ramp_s=0.0, max_session_s=3.0)
    assert SafetyConfig(channels=safety.config.channels).max_session_s == 40 * 60.0  # default
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 1.0)
    run(safety, clock, cmd((0, 0)), 1.0)
    safety.stop("the clinician's disable")  # stopped and armed again: the same session
    clock.advance(0.5)
    safety.arm(reason="again")
    run(safety, clock, cmd((20, 200)), 0.4)
    assert safety.state == SafetyState.ARMED  # 2.9 s in, 1.4 s of them stimulating
    run(safety, clock, cmd((20, 200)), 0.2)
    assert safety.state == SafetyState.STOPPED
    assert "maximum session length of 0.05 min reached" in safety.stop_reason
    assert safety.stimulation_time_s < 2.0
    with pytest.raises(InterlockError, match="cannot restart"):
        safety.arm(reason="try")


def test_a_session_stopped_past_its_length_cannot_be_armed_again() -> None:
    # stopped (not armed) when the length ran out: no step latched it, the arm refuses it
    safety, _stim, clock = make(ramp_s=0.0, max_session_s=2.0)
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 0.5)
    safety.stop("paused")
    clock.advance(5.0)
    with pytest.raises(InterlockError, match="maximum session length"):
        safety.arm(reason="later")
    assert safety.log[-1].kind == "refused"


def test_shutdown_is_terminal() -> None:
    safety, stim, clock = make()
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 0.2)
    safety.shutdown("SIGTERM received")
    assert stim.calls[-1].kind == "stop"
    with pytest.raises(InterlockError, match="SIGTERM"):
        safety.arm(reason="try")


def test_a_stop_is_logged_once_and_a_later_terminal_stop_only_if_it_ends_the_session() -> None:
    # a session's stop, then its guard's: before, both were logged (each a row per channel)
    safety, _stim, clock = make()
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 0.2)
    safety.shutdown("the session was stopped")
    safety.shutdown("session ended")
    assert [r.message for r in safety.log if r.kind == "stop"] == ["the session was stopped"]
    # a plain stop first: the terminal one that follows is logged (it ends the session)
    safety, _stim, clock = make()
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 0.2)
    safety.stop("FES disabled")
    safety.shutdown("the session was stopped")
    safety.shutdown("session ended")
    stops = [r.message for r in safety.log if r.kind == "stop"]
    assert stops == ["FES disabled", "the session was stopped"]


def test_a_stop_a_person_asked_for_is_told_from_a_fault() -> None:
    # the dashboard shows a clinician's own disable without the fault's red banner; a fault
    # must never be shown that way, whichever stop came after it
    safety, stim, clock = make()
    assert not safety.stop_requested  # never stopped
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 0.2)
    safety.stop("FES disabled by the clinician", requested=True)
    assert safety.state == SafetyState.STOPPED and safety.stop_requested
    safety.arm(reason="again")  # the next stop decides afresh
    run(safety, clock, cmd((20, 200)), 0.2)
    stim.fail_next = True
    run(safety, clock, cmd((20, 300)), DT)  # a device error
    assert "injected failure" in safety.stop_reason and not safety.stop_requested
    safety.stop("FES disabled by the clinician", requested=True)  # after the fault
    assert "injected failure" in safety.stop_reason and not safety.stop_requested
    safety.arm(reason="again")
    run(safety, clock, cmd((20, 200)), 0.2)
    safety.stop("FES disabled by the clinician", requested=True)
    safety.shutdown("SIGTERM")  # a shutdown that is no orderly end: no request
    assert safety.stop_reason.endswith("then SIGTERM")
    assert not safety.stop_requested
    # the session's ordinary end after a clinician's disable stops nothing: still a request
    # (before, "Disable FES" then "Stop and save" showed the fault's red)
    safety, _stim, clock = make()
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 0.2)
    safety.stop("FES disabled by the clinician", requested=True)
    safety.shutdown("the session was stopped", orderly=True)
    assert safety.stop_reason.endswith("then the session was stopped")
    assert safety.stop_requested
    # ... but the end that stops the output itself is no request
    safety, _stim, clock = make()
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 0.2)
    safety.shutdown("the session was stopped", orderly=True)
    assert safety.state == SafetyState.STOPPED and not safety.stop_requested
    for stop in (lambda s: s.stop("stale"), lambda s: s.estop("pressed")):
        safety, _stim, clock = make()
        safety.arm(reason="test")
        run(safety, clock, cmd((20, 200)), 0.2)
        stop(safety)
        assert not safety.stop_requested


def test_invalid_requests_are_off_and_unknown_channels_ignored() -> None:
    safety, _stim, clock = make(ramp_s=0.0)
    safety.arm(reason="test")
    bad = StimulationCommand(
        (ChannelCommand(1, math.nan, 200), ChannelCommand(2, -5, 200), ChannelCommand(5, 20, 200))
    )
    run(safety, clock, bad, 0.5)
    assert not safety.applied.active
    assert [c.channel for c in safety.applied.channels] == [1, 2]


def test_for_patient_uses_the_patient_currents_and_comfort_limits() -> None:
    cfg = SafetyConfig.for_patient(PatientConfig(), site=None)
    assert [(c.channel, c.max_current_ma, c.max_pulse_width_us) for c in cfg.channels] == [
        (1, 20.0, 400.0),
        (2, 20.0, 400.0),
    ]
    assert cfg.stale_after_s == 0.150 and cfg.max_stimulation_s == 2400.0


def test_a_sites_ceilings_refuse_a_patient_above_them_and_cap_every_pulse() -> None:
    patient = PatientConfig(
        flexor=MuscleChannel(1, 20.0, 100.0, 300.0), extensor=MuscleChannel(2, 18.0, 100.0, 300.0)
    )
    with pytest.raises(
        SiteLimitError, match="channel 1: 20 mA is above this site's ceiling of 19"
    ) as err:
        SafetyConfig.for_patient(patient, site=SiteLimits(max_current_ma=19.0))
    assert err.value.ceiling == "max_current_ma" and isinstance(err.value, ConfigError)
    # 2 µC allows 100 µs at 20 mA: no range left above the shortest comfortable pulse
    with pytest.raises(
        SiteLimitError, match="allows pulses up to 100 µs at 20 mA, no longer"
    ) as err:
        SafetyConfig.for_patient(patient, site=SiteLimits(max_charge_per_phase_uc=2.0))
    assert err.value.ceiling == "max_charge_per_phase_uc"
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ConfigError, match="must be a positive number"):
            SiteLimits(max_current_ma=bad)
    site = SiteLimits(max_current_ma=20.0, max_charge_per_phase_uc=4.0)
    # the longest pulses allowed, 200 µs at 20 mA and 222 µs at 18 mA, are activations 0.5 and
    # 0.61 of eq. 8's ranges; with eq. 7 (u_e = 2.79 u_f, Table I) the extensor's binds first:
    # the controller's ceiling becomes 0.61 of the largest zero-torque co-contraction, the
    # patient's ranges and moments unchanged (the co-contraction stays eq. 7's); the same twice
    fitted = site.apply(patient)
    assert fitted.u_ceiling == pytest.approx(0.61)
    assert (fitted.flexor, fitted.extensor, fitted.M_f) == (
        patient.flexor,
        patient.extensor,
        patient.M_f,
    )
    assert site.apply(fitted) == fitted
    controller = StiffnessController(fitted)
    for k in range(500):  # a strong tremor: the controller at its ceiling
        out = controller.step(100.0, k * DT)
    assert out.u_e == pytest.approx(0.61) and out.u_e == pytest.approx(
        patient.antagonist_ratio * out.u_f
    )
    flexor_cmd, extensor_cmd = out.command.for_channel(1), out.command.for_channel(2)
    assert extensor_cmd.pulse_width_us == pytest.approx(222.0)  # 4 µC at 18 mA
    assert flexor_cmd.charge_per_phase_uc < 4.0 and extensor_cmd.charge_per_phase_uc <= 4.0 + 1e-9
    # the safety layer caps every pulse too, whatever it is asked
    cfg = SafetyConfig.for_patient(patient, site=site, ramp_s=0.0)
    assert [(c.max_pulse_width_us, c.max_charge_per_phase_uc) for c in cfg.channels] == [
        (300.0, 4.0),
        (300.0, 4.0),
    ]
    clock = Clock()
    safety = SafetyLayer(RecordingStimulator(clock), cfg, clock=clock)
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 300), (18, 300)), 2.0)  # eq. 8's PW_max on both
    flexor, extensor = safety.applied.for_channel(1), safety.applied.for_channel(2)
    assert (flexor.current_ma, flexor.pulse_width_us) == (20.0, 200.0)  # 4 µC / 20 mA
    assert (extensor.current_ma, extensor.pulse_width_us) == (18.0, 222.0)  # 4 µC / 18 mA
    assert max(q for r in safety.log for q in r.charge_per_phase_uc) <= 4.0
    # without a site: the device's limits only, the patient's pulse widths
    plain = SafetyConfig.for_patient(patient, site=None).channels[0]
    assert plain.max_charge_per_phase_uc is None and plain.max_pulse_width_us == 300.0


class _GridStimulator(RecordingStimulator):
    """A stimulator that gives the frequency of a RehaStim 2's period grid (0.5 ms steps)."""

    def delivered_frequency_hz(self, frequency_hz: float) -> float:
        return 1000.0 / main_interval_ms(frequency_hz)[1]


def test_a_sites_frequency_ceiling_holds_on_what_is_asked_and_on_what_the_device_gives() -> None:
    patient = PatientConfig(
        flexor=MuscleChannel(1, 20.0, 100.0, 300.0),
        extensor=MuscleChannel(2, 18.0, 100.0, 300.0),
        frequency_hz=50.0,
    )
    site = SiteLimits(max_frequency_hz=40.0)
    with pytest.raises(
        SiteLimitError,
        match="^a stimulation frequency of 50 Hz is above this site's ceiling of 40 Hz$",
    ) as err:
        site.apply(patient)
    assert err.value.ceiling == "max_frequency_hz"
    with pytest.raises(SiteLimitError, match="of 50 Hz is above"):
        SafetyConfig.for_patient(patient, site=site)
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ConfigError, match="max_frequency_hz must be a positive number of Hz"):
            SiteLimits(max_frequency_hz=bad)
    assert SiteLimits(max_frequency_hz=40.0).as_dict()["max_frequency_hz"] == 40.0
    # at the ceiling: allowed as asked; the safety layer holds the ceiling on what the device
    # gives: 45 Hz is a 22.22 ms period, on the grid 22 ms, 45.45 Hz; 50 Hz is 20 ms exactly
    clock = Clock()
    for asked_hz, ceiling_hz, refused in ((45.0, 45.0, True), (50.0, 50.0, False)):
        p = PatientConfig(flexor=patient.flexor, extensor=patient.extensor, frequency_hz=asked_hz)
        cfg = SafetyConfig.for_patient(p, site=SiteLimits(max_frequency_hz=ceiling_hz))
        assert cfg.max_frequency_hz == ceiling_hz
        if refused:
            with pytest.raises(
                SiteLimitError,
                match="^the stimulator gives 45.4545 Hz for the 45 Hz asked, above this site's "
                "ceiling of 45 Hz$",
            ) as err:
                SafetyLayer(_GridStimulator(clock), cfg, clock=clock)
            assert err.value.ceiling == "max_frequency_hz"
        else:
            SafetyLayer(_GridStimulator(clock), cfg, clock=clock)
    # no site ceiling: the device's range only; a configuration's own ceiling must be a number
    assert SafetyConfig.for_patient(patient, site=None).max_frequency_hz is None
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ConfigError, match="^max_frequency_hz must be a positive number of Hz"):
            SafetyLayer(_GridStimulator(clock), SafetyConfig(LIMITS, max_frequency_hz=bad))


def test_a_repeated_sample_sends_nothing_even_when_the_command_changes() -> None:
    # "Packets reach the device only from step, and only when it brings a sensor sample newer
    # than the last one": a loop that re-runs the controller on the sample it already used (a
    # frozen source) must not change the output either, only a new sample may
    safety, stim, clock = make(ramp_s=0.0)
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 0.5)
    assert safety.applied.for_channel(1).pulse_width_us == 200.0
    n, last_t = len(stim.calls), clock.t
    clock.advance(DT)
    safety.step(cmd((10, 100)), sensor_time_s=last_t)  # the same sample, another command
    assert len(stim.calls) == n and safety.applied.for_channel(1).pulse_width_us == 200.0
    t = clock.advance(DT)
    safety.step(cmd((10, 100)), sensor_time_s=t)  # a new sample: the decrease goes out at once
    assert stim.calls[-1].kind == "update" and safety.applied.for_channel(1).current_ma == 10.0


def test_the_future_timestamp_tolerance_is_50_ms() -> None:
    # SafetyConfig.future_tolerance_s (50 ms): a sensor time further ahead of the clock than
    # that is a broken timebase and stops; within it, the sample is taken
    safety, _stim, clock = make()
    safety.arm(reason="test")
    safety.step(cmd((20, 200)), sensor_time_s=clock.advance(DT) + 0.04)
    assert safety.state == SafetyState.ARMED
    safety.step(cmd((20, 200)), sensor_time_s=clock.advance(DT) + 0.06)
    assert safety.state == SafetyState.STOPPED and "ahead of the clock" in safety.stop_reason


class _ContendedStimulator(RecordingStimulator):
    """Its lock says when a second thread starts waiting for it (no timing involved)."""

    def __init__(self, clock: Clock) -> None:
        super().__init__(clock)
        inner, self.contended = threading.RLock(), threading.Event()

        class _Lock:
            def __enter__(self) -> None:
                if not inner.acquire(blocking=False):
                    outer.contended.set()
                    inner.acquire()

            def __exit__(self, *exc: object) -> None:
                inner.release()

        outer = self
        self.lock = _Lock()  # type: ignore[assignment]


def test_an_arm_behind_which_an_e_stop_waits_is_refused() -> None:
    # estop() says it is coming before it waits for the device's lock (a step or a slow
    # acknowledgement holding it): an arm made while it waits must be refused, not start
    # the device for the e-stop to stop again
    clock = Clock()
    stim = _ContendedStimulator(clock)
    safety = SafetyLayer(stim, SafetyConfig(LIMITS), clock=clock)
    pressed = threading.Thread(target=safety.estop, args=("e-stop pressed",), daemon=True)
    with stim.lock:  # the layer busy on this thread
        pressed.start()
        assert stim.contended.wait(10)  # the e-stop is waiting for the lock
        with pytest.raises(InterlockError, match="e-stop is latched"):
            safety.arm(reason="test")
    pressed.join(10)
    assert not pressed.is_alive()
    assert safety.state == SafetyState.ESTOPPED and stim.sent("start") == []
    assert [r.kind for r in safety.log] == ["refused", "estop"]


def test_a_current_the_charge_cap_cannot_allow_is_held_at_the_caps_current() -> None:
    # 4 µC at the 50 µs minimum allows at most 80 mA. Asked for 100 mA, the ramp stops there,
    # at the shortest pulse, and holds (before, the channel went off past 80 mA, ramped from 0
    # again and went off again: on and off about once a second). Hand-built limits only:
    # SafetyConfig.for_patient refuses them.
    clock = Clock()
    stim = RecordingStimulator(clock)
    limits = (ChannelLimits(1, 100.0, 300.0, min_pulse_width_us=50.0, max_charge_per_phase_uc=4.0),)
    safety = SafetyLayer(stim, SafetyConfig(limits, ramp_s=1.0), clock=clock)
    safety.arm(reason="test")
    high = StimulationCommand((ChannelCommand(1, 100.0, 300.0),))
    applied = []
    for _ in range(round(3.0 / DT)):
        run(safety, clock, high, DT)
        applied.append(safety.applied.for_channel(1))
    assert all(a.active for a in applied[1:])  # never off once on
    currents = [a.current_ma for a in applied]
    assert currents == sorted(currents) and currents[-1] == 80.0  # up the ramp, then held
    assert currents.index(80.0) < round(1.0 / DT)  # reached within the 1 s ramp
    assert all(a.charge_per_phase_uc <= 4.0 + 1e-12 for a in applied)
    assert applied[-1].pulse_width_us == 50.0
    held = [r for r in safety.log if "charge cap holds channel 1 at 80 mA" in r.message]
    assert held  # said in the log with the update that held it
    updates = [r for r in safety.log if r.kind == "update"]
    assert len(updates) <= round(1.0 / DT) + 1  # nothing changes once held: keep-alives only
    # a lower current is a decrease, taken at once (the channel never went off); the longer
    # pulse is an increase, at the slew limit (1000 µs/s: 20 µs per 20 ms step)
    lower = StimulationCommand((ChannelCommand(1, 30.0, 100.0),))
    widths = []
    for _ in range(4):
        run(safety, clock, lower, DT)
        assert safety.applied.for_channel(1).current_ma == 30.0
        widths.append(safety.applied.for_channel(1).pulse_width_us)
    assert all(0 <= b - a <= 20.0 for a, b in itertools.pairwise([50.0, *widths])), widths
    assert widths[-1] == 100.0


def test_the_pulse_widens_at_its_slew_limit_after_a_steady_output() -> None:
    # only keep-alives while the output is steady: the slew counted the time since the last
    # packet (up to 150 ms), and one 20 ms step widened the pulse by 150 µs instead of 20
    safety, stim, clock = make(ramp_s=0.0, keepalive_interval_s=0.5)
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 100)), 2.0)  # steady at 100 µs, keep-alives only
    assert stim.calls[-1].kind == "keepalive"
    assert safety.applied.for_channel(1).pulse_width_us == 100
    run(safety, clock, cmd((20, 400)), DT)
    assert safety.applied.for_channel(1).pulse_width_us <= 100 + 1000 * DT + 1e-9


def test_an_unconfirmed_disable_is_not_shown_as_the_clinicians_benign_off() -> None:
    # the device did not confirm the stop: it may stimulate until its watchdog acts, and the
    # page must say so in red, not "Stimulation off"
    safety, stim, clock = make()
    safety.arm(reason="test")
    run(safety, clock, cmd((20, 200)), 0.3)
    stim.fail_stops = True
    safety.stop("FES disabled by the clinician", requested=True)
    assert safety.state == SafetyState.STOPPED and not safety.stop_confirmed
    assert not safety.stop_requested
    stim.fail_stops = False
    safety.stop("sent again")  # a later stop sends it again, and the device confirms it
    assert safety.stop_confirmed and safety.stop_requested  # the disable's own reason stays
    assert safety.stop_reason == "FES disabled by the clinician"


def test_a_shortest_pulse_off_the_devices_grid_is_refused() -> None:
    # rounded down to whole µs, a 50.5 µs minimum could never be given: the channel would go
    # off at every pulse at its minimum (the charge cap's hold flapped on and off)
    stim = RecordingStimulator(Clock())
    with pytest.raises(ConfigError, match="whole number of the device's 1 µs steps, not 50.5"):
        SafetyLayer(stim, SafetyConfig((ChannelLimits(1, 20.0, 300.0, min_pulse_width_us=50.5),)))
