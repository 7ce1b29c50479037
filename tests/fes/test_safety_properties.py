"""Property-based tests of the safety layer (hypothesis, stateful).

Whatever the sequence of controller outputs (including NaN, negative and huge values, unknown
channels), sensor timings (fresh, repeated, late, stale, from the future), device answers
(failures of any call, reported faults) and operator actions (arm, stop, e-stop, reset, check):

1. no command that leaves the layer is out of range (configured limits inside the device's,
   charge cap, start ramp and slew limits on increases);
2. after a stop condition nothing but an explicit arm can stimulate again: the device receives
   no update or keep-alive until a start that a logged arm issued, and an e-stop needs a reset
   before any arm succeeds;
3. every stop condition does stop: the layer is not armed and the device was told to stop
   (a stop it does not confirm is sent again; after that, nothing but stops is sent);
4. packets only follow a fresh sensor sample.

The model below tracks the stop conditions from the *inputs* (the specification), not from the
implementation's state, and the invariants read what the device actually received.
"""

import math

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from tests.fes._stimulators import Clock, RecordingStimulator
from tremorlab.errors import DeviceError
from tremorlab.fes import (
    ChannelCommand,
    ChannelLimits,
    InterlockError,
    SafetyConfig,
    SafetyLayer,
    SafetyState,
    StimulationCommand,
)

LIMITS = (
    ChannelLimits(1, 25.0, 400.0),
    ChannelLimits(2, 18.0, 300.0, min_pulse_width_us=50.0, max_charge_per_phase_uc=4.0),
)
BY_CHANNEL = {lim.channel: lim for lim in LIMITS}
CONFIG = SafetyConfig(LIMITS, ramp_s=0.5, max_pulse_width_slew_us_per_s=2000.0)
STALE = CONFIG.stale_after_s
RAMP_MA_PER_S = {lim.channel: lim.max_current_ma / CONFIG.ramp_s for lim in LIMITS}

values = st.one_of(
    st.floats(min_value=-50, max_value=1000, allow_nan=False),
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, 1e9]),
)
channel_commands = st.builds(ChannelCommand, st.integers(0, 9), values, values)
wild = st.lists(channel_commands, max_size=4).map(lambda cs: StimulationCommand(tuple(cs)))
# what a controller plausibly asks: both channels, up to about twice their limits
plausible = st.builds(
    lambda c1, p1, c2, p2: StimulationCommand(
        (ChannelCommand(1, c1, p1), ChannelCommand(2, c2, p2))
    ),
    st.floats(0, 60),
    st.floats(0, 900),
    st.floats(0, 60),
    st.floats(0, 900),
)
commands = st.one_of(plausible, plausible, wild)
# sensor sample age at the step, s (negative: a timestamp from the future); 0.15 itself avoided
ages = st.sampled_from([0.0, 0.0, 0.0, 0.005, 0.02, 0.1, 0.149, 0.151, 0.3, 2.0, -0.02, -0.2])
advances = st.sampled_from([0.0, 0.001, 0.01, 0.02, 0.02, 0.05, 0.1, 0.2, 1.0])


class SafetyMachine(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.clock = Clock(1000.0)
        self.stim = RecordingStimulator(self.clock)
        self.safety = SafetyLayer(self.stim, CONFIG, clock=self.clock)
        self.armed = False  # the model: stimulation allowed
        self.estopped = False
        self.newest = -math.inf  # newest sensor time given since the last arm
        self.stop_failed = False
        self.stop_failed_at = -math.inf

    # -- helpers ---------------------------------------------------------------------------
    def _failed_call(self, start: int) -> str | None:
        for c in self.stim.calls[start:]:
            if c.failed:
                return c.kind
        return None

    def _stop_condition(self) -> None:
        self.armed = False

    def _stops_sent(self, start: int) -> None:
        """The model after the stops sent since call ``start``: one confirmed ends an
        unconfirmed stop; only failed ones leave (or make) the stop unconfirmed, from the
        first."""
        stops = [c for c in self.stim.calls[start:] if c.kind == "stop"]
        if any(not c.failed for c in stops):
            self.stop_failed = False
        elif stops and not self.stop_failed:
            self.stop_failed_at = self.clock.t
            self.stop_failed = True

    # -- operator actions --------------------------------------------------------------------
    @rule(fail=st.booleans())
    def arm(self, fail: bool) -> None:
        n = len(self.stim.calls)
        fault = self.stim.fault_message  # reported while stopped: refuses this arm, once
        self.stim.fail_next = fail
        try:
            self.safety.arm(reason="hypothesis")
        except InterlockError:
            waited = self.clock.t - self.stop_failed_at
            near = abs(waited - CONFIG.device_watchdog_s) < 1e-6
            assert (
                self.estopped
                or (self.stop_failed and (waited < CONFIG.device_watchdog_s or near))
                or (fault and not self.armed)
            )
            assert not any(c.kind == "start" for c in self.stim.calls[n:])
            self.stim.fail_next = False
            return
        except DeviceError:
            assert fail
            self._stop_condition()
            return
        self.stim.fail_next = False
        assert not self.estopped, "an e-stopped layer armed without a reset"
        waited = self.clock.t - self.stop_failed_at
        assert not (self.stop_failed and waited < CONFIG.device_watchdog_s - 1e-6), (
            "armed before the device watchdog could end an unconfirmed stop"
        )
        if not self.armed:
            self.armed = True
            self.newest = self.clock.t
            self.stop_failed = False

    @rule(fail=st.sampled_from(["none", "once", "always"]))
    def stop(self, fail: str) -> None:
        # "once": one stop frame lost (sent again at once); "always": the device confirms none
        self.stim.fail_next, self.stim.fail_stops = fail == "once", fail == "always"
        n = len(self.stim.calls)
        self.safety.stop("hypothesis stop")
        self._stops_sent(n)
        self.stim.fail_next = self.stim.fail_stops = False
        self._stop_condition()

    @rule(fail=st.booleans())
    def estop(self, fail: bool) -> None:
        self.stim.fail_stops = fail
        n = len(self.stim.calls)
        self.safety.estop("hypothesis e-stop")
        self._stops_sent(n)
        self.stim.fail_stops = False
        self.estopped = True
        self._stop_condition()

    @rule()
    def reset(self) -> None:
        self.safety.reset_estop(reason="hypothesis reset")
        self.estopped = False

    @rule(message=st.sampled_from([None, "electrode error"]))
    def device_fault(self, message: str | None) -> None:
        self.stim.fault_message = message

    # -- time and the loop -------------------------------------------------------------------
    @rule(dt=advances)
    def wait(self, dt: float) -> None:
        self.clock.advance(dt)

    @rule()
    def check(self) -> None:
        fault = self.stim.fault_message
        self.safety.check()
        if self.armed and (fault or self.clock.t - self.newest > STALE):
            self._stop_condition()
        self.stim.fault_message = None

    @rule(command=commands, age=ages, fail=st.booleans(), dt=advances)
    def step(self, command: StimulationCommand, age: float, fail: bool, dt: float) -> None:
        now = self.clock.advance(dt)
        sensor = now - age
        fault = self.stim.fault_message
        self.stim.fail_next = fail
        n = len(self.stim.calls)
        self.safety.step(command, sensor_time_s=sensor)
        failed = self._failed_call(n)
        sent = [c for c in self.stim.calls[n:] if c.kind in ("update", "keepalive")]
        if sent:  # packets only follow a new, fresh sample
            assert self.armed and sensor > self.newest and now - sensor <= STALE
        self.stim.fail_next = False
        self.stim.fault_message = None
        if not self.armed:
            return
        newest = max(self.newest, sensor)
        if fault or sensor > now + CONFIG.future_tolerance_s or now - newest > STALE:
            self._stops_sent(n)
            self._stop_condition()
            return
        self.newest = newest
        if failed is not None:  # the update or keep-alive failed: that is a stop condition
            self._stop_condition()

    @rule(command=commands, n=st.integers(1, 60))
    def steady_loop(self, command: StimulationCommand, n: int) -> None:
        """The control loop at 50 Hz with fresh samples, the same command each time."""
        for _ in range(n):
            self.step(command, 0.0, False, 0.02)

    # -- invariants --------------------------------------------------------------------------
    @invariant()
    def commands_stay_in_range(self) -> None:
        for c in self.stim.calls:
            if c.kind != "update" or c.command is None:
                continue
            assert [ch.channel for ch in c.command.channels] == [1, 2]
            for ch in c.command.channels:
                if not ch.active:
                    assert ch.current_ma == 0 and ch.pulse_width_us == 0
                    continue
                lim = BY_CHANNEL[ch.channel]
                assert 0 < ch.current_ma <= lim.max_current_ma <= 130
                assert 20 <= lim.min_pulse_width_us <= ch.pulse_width_us <= lim.max_pulse_width_us
                assert ch.current_ma == int(ch.current_ma) and ch.pulse_width_us == int(
                    ch.pulse_width_us
                )
                if lim.max_charge_per_phase_uc is not None:
                    assert ch.charge_per_phase_uc <= lim.max_charge_per_phase_uc + 1e-12

    @invariant()
    def increases_are_ramped(self) -> None:
        # Between any two updates since a channel was last off (a start, a stop, an update
        # with it off), its current rises by at most the ramp rate times the time between them
        # plus one device step: the ramp runs on an unrounded level, the device gets it rounded
        # down (a channel that reads off may be ramping under its first step).
        step = self.stim.limits.current_step_ma
        since: dict[int, list[tuple[float, float]]] = {}
        for c in self.stim.calls:
            if c.kind in ("start", "stop"):
                since = {ch: [(c.time_s, 0.0)] for ch in BY_CHANNEL}
            elif c.kind == "update" and c.command is not None:
                assert since, "an update before any start"
                for ch in c.command.channels:
                    if not ch.active:
                        since[ch.channel] = [(c.time_s, 0.0)]
                        continue
                    rate = RAMP_MA_PER_S[ch.channel]
                    for t1, i1 in since[ch.channel]:
                        assert ch.current_ma <= i1 + rate * (c.time_s - t1) + step + 1e-9
                    since[ch.channel].append((c.time_s, ch.current_ma))

    @invariant()
    def nothing_stimulates_after_a_stop_until_an_explicit_arm(self) -> None:
        started = False
        for c in self.stim.calls:
            if c.kind == "start":
                started = not c.failed
            elif c.kind == "stop":
                started = False
            elif not started:
                raise AssertionError(f"{c.kind} sent without a start after the last stop")
            if c.failed and c.kind in ("update", "keepalive"):
                started = False
        starts = sum(1 for c in self.stim.calls if c.kind == "start")
        assert starts == sum(1 for r in self.safety.log if r.kind == "arm") + sum(
            1 for c in self.stim.calls if c.kind == "start" and c.failed
        )

    @invariant()
    def stop_conditions_stop(self) -> None:
        if not self.armed:
            assert self.safety.state != SafetyState.ARMED
            assert not self.safety.applied.active
            assert not self.stim.running or self.stop_failed
        if self.estopped:
            assert self.safety.state == SafetyState.ESTOPPED

    @precondition(lambda self: self.armed)
    @invariant()
    def armed_model_matches(self) -> None:
        assert self.safety.state == SafetyState.ARMED


SafetyMachine.TestCase.settings = settings(
    derandomize=True,  # deterministic in CI (a 1500-example random search passed too)
    max_examples=150,
    stateful_step_count=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
TestSafetyProperties = SafetyMachine.TestCase
