"""A live session's stop paths against the session's own locks, without ports: the safety layer
drives a RecordingStimulator, the threads are ordered by events (the joins' timeouts only bound
a hang, they time nothing)."""

import math
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.fes._stimulators import Clock, RecordingStimulator
from tests.live.test_session import FES
from tremorlab.devices.frames import IMU6_CHANNELS, Frame
from tremorlab.devices.serial_source import StateChange
from tremorlab.fes.controller import StiffnessController
from tremorlab.fes.safety import InterlockError, SafetyConfig, SafetyLayer, SafetyState
from tremorlab.live.pipeline import Pipeline
from tremorlab.live.session import LiveConfig, LiveSession, TrialMark
from tremorlab.live.sources import SourceSpec
from tremorlab.tracking.registry import make_tracker


class _Hub:
    published = 0
    viewers = 0

    def __init__(self) -> None:
        self.updates: list[dict[str, Any]] = []

    def publish(self, update: dict[str, Any]) -> None:
        self.updates.append(update)

    def close(self) -> None:
        pass


@pytest.fixture
def armed(tmp_path: Path) -> Iterator[tuple[LiveSession, RecordingStimulator]]:
    """A session stimulating through its safety layer (as after enable_fes), not started."""
    clock = Clock()
    stim = RecordingStimulator(clock)
    cfg = LiveConfig(SourceSpec(kind="virtual", rate_hz=100.0), tmp_path / "s.tlrec", fes=FES)
    session = LiveSession(cfg, _Hub(), lambda fs: make_tracker("ekf", fs), session_id=1)
    assert cfg.fes is not None
    session._safety = SafetyLayer(stim, SafetyConfig.for_patient(cfg.fes, site=None), clock=clock)
    session._controller = StiffnessController(cfg.fes)
    session.state = "recording"
    session._safety.arm(reason="test")
    session._fes_enabled = True
    yield session, stim


def test_fes_disable_does_not_wait_behind_a_command_holding_the_session(
    armed: tuple[LiveSession, RecordingStimulator],
) -> None:
    # A command holds the session's lock (record() does while it creates the recording: a
    # mkdir, two fsyncs, on a slow disk for long). FES disable is a stop path: in a session
    # process it is served on the urgent thread so that it never waits behind a command, and
    # the server kills a process that does not answer it within 1 s. Before, disable_fes
    # took that lock first: the output ran on until the command ended (or the process was
    # killed, its recording's tail with it, and the device's own watchdog ended the output).
    session, stim = armed
    held, release = threading.Event(), threading.Event()

    def command() -> None:
        with session._lock:
            held.set()
            release.wait(20)

    holder = threading.Thread(target=command, daemon=True)
    holder.start()
    assert held.wait(10)
    stopper = threading.Thread(target=session.disable_fes, daemon=True)
    stopper.start()
    stopper.join(5)  # bounds a hang: the disable waits for nothing that is not a stop's own
    try:
        assert not stopper.is_alive(), "FES disable waited for a command holding the session"
        assert session._safety is not None and session._safety.state == SafetyState.STOPPED
        assert session._safety.stop_reason == "FES disabled by the clinician"
        assert stim.calls[-1].kind == "stop" and not session._fes_enabled
    finally:
        release.set()
        holder.join(10)
        stopper.join(10)


def _ready_pipeline(session: LiveSession) -> object:
    """A stand-in for a pipeline that tracks, its newest sample valid and of now, none of the
    last second's missing."""
    fields = {"ready": True, "last": None, "newest_t_s": 0.0, "recent_missing_fraction": 0.0}
    return type("Ready", (), {**fields, "last_valid_host_s": session.clock()})()


def test_a_disable_during_an_enable_leaves_fes_disabled(
    armed: tuple[LiveSession, RecordingStimulator],
) -> None:
    # the order of FES enable and disable is kept: a disable that arrives while an enable is
    # arming (its stimulator slow to acknowledge the start) ends it once the arm is done
    session, stim = armed
    assert session._safety is not None
    session._safety.stop("stopped before the enable")
    session._pipeline = _ready_pipeline(session)  # type: ignore[assignment]
    session._source_state = "streaming"
    starting, finish = threading.Event(), threading.Event()
    start = stim.start

    def slow_start(channels: Any, frequency_hz: float) -> None:
        starting.set()
        finish.wait(30)
        start(channels, frequency_hz)

    stim.start = slow_start  # type: ignore[method-assign]
    enabler = threading.Thread(target=session.enable_fes, daemon=True)
    enabler.start()
    assert starting.wait(10)
    stopper = threading.Thread(target=session.disable_fes, daemon=True)
    stopper.start()
    finish.set()
    enabler.join(10)
    stopper.join(10)
    assert not enabler.is_alive() and not stopper.is_alive()
    assert session._safety.state == SafetyState.STOPPED and not session._fes_enabled
    assert [c.kind for c in stim.calls[-2:]] == ["start", "stop"]


def test_an_e_stop_during_an_enable_fails_the_enable_and_leaves_fes_disabled(
    armed: tuple[LiveSession, RecordingStimulator],
) -> None:
    # An e-stop that arrives while FES enable is arming (its stimulator slow to acknowledge the
    # start) waits for the stimulator, then stops what the arm started. Before, the enable then
    # set "FES enabled" and answered as if it had: the clinician's enable succeeded, and the
    # status (the e-stop's answer's too) said enabled while e-stopped, until the ticker noticed
    session, stim = armed
    safety = session._safety
    assert safety is not None
    safety.stop("stopped before the enable")
    session._fes_enabled = False
    session._pipeline = _ready_pipeline(session)  # type: ignore[assignment]
    session._source_state = "streaming"
    starting, finish = threading.Event(), threading.Event()
    start = stim.start

    def slow_start(channels: Any, frequency_hz: float) -> None:
        starting.set()
        finish.wait(30)
        start(channels, frequency_hz)

    stim.start = slow_start  # type: ignore[method-assign]
    outcome: list[BaseException | None] = []

    def enable() -> None:
        try:
            session.enable_fes()
            outcome.append(None)
        except BaseException as err:
            outcome.append(err)

    enabler = threading.Thread(target=enable, daemon=True)
    enabler.start()
    assert starting.wait(10)
    stopper = threading.Thread(target=session.estop, daemon=True)
    stopper.start()
    for _ in range(1000):  # the e-stop has asked, and waits for the stimulator (bounded)
        if safety._estop_requested:
            break
        threading.Event().wait(0.01)
    assert safety._estop_requested
    finish.set()
    enabler.join(10)
    stopper.join(10)
    assert not enabler.is_alive() and not stopper.is_alive()
    assert safety.state == SafetyState.ESTOPPED
    assert [c.kind for c in stim.calls[-2:]] == ["start", "stop"]
    assert isinstance(outcome[0], InterlockError), outcome
    assert "e-stop" in str(outcome[0])
    session._pipeline = None  # (the stand-in above is no pipeline for the status)
    assert not session._fes_enabled and session.status()["fes"]["enabled"] is False


def test_a_trial_ending_while_the_status_is_read_does_not_fail_it(
    armed: tuple[LiveSession, RecordingStimulator],
) -> None:
    # status() read the open trial twice ("self._trial.as_dict() if self._trial"): an
    # end_trial() on the command thread between the two reads raised AttributeError. The
    # ticker, which builds the status for every update, then failed the session (stimulation
    # off for good, "internal error: 'NoneType' object has no attribute 'as_dict'"); the urgent
    # thread answered an e-stop or FES disable that had been done with that error.
    session, _stim = armed

    class EndedMeanwhile(TrialMark):
        def __bool__(self) -> bool:
            session._trial = None  # end_trial(), between the status's two reads
            return True

    session._trial = EndedMeanwhile(1, "rest", None, "baseline", 0.0)
    status = session.status()
    assert status["trial"]["index"] == 1
    assert status["fes"]["state"] == "armed"


def test_a_stop_announced_after_a_new_enable_armed_leaves_fes_enabled(
    armed: tuple[LiveSession, RecordingStimulator],
) -> None:
    # The ticker (or the IMU's reader thread) saw the layer stopped and announces it; before its
    # announcement took the FES lock, the clinician enabled FES again and the layer armed. Before,
    # the announcement cleared "FES enabled" while the layer stimulated: the controller's updates
    # stopped, and the layer stopped itself for stale data a moment later.
    session, _stim = armed
    safety = session._safety
    assert safety is not None
    safety.stop("stale sensor data")  # the stop the ticker saw
    safety.arm(reason="FES enabled by the clinician")  # the enable that came in between
    session._fes_enabled = True
    session._fes_stopped("Stimulation stopped: stale sensor data.")
    assert session._fes_enabled and safety.state == SafetyState.ARMED
    safety.stop("FES disabled by the clinician")  # with no new arm, the stop is announced
    session._fes_stopped("Stimulation stopped.")
    assert not session._fes_enabled


@pytest.mark.parametrize("state", ["lost", "stale", "closed"])
def test_a_source_that_is_lost_stale_or_closed_stops_stimulation_at_once(
    armed: tuple[LiveSession, RecordingStimulator], state: str
) -> None:
    # the module's word: "the session stops stimulation the moment the source reports lost or
    # stale", on the reader's thread: a stop path of its own beside the safety layer's 150 ms
    # monitor (before, dropping "stale" from that list failed no test)
    session, stim = armed
    session._on_source_state(StateChange(state, 0.0, "test"))  # type: ignore[arg-type]
    assert session._safety is not None and session._safety.state == SafetyState.STOPPED
    assert session._safety.stop_reason == f"IMU source {state}: test"
    assert stim.calls[-1].kind == "stop" and not session._fes_enabled
    assert any(
        u.get("kind") == "stimulation_stopped"
        for u in session.hub.updates  # type: ignore[attr-defined]
    )


def test_a_streaming_source_does_not_stop_stimulation(
    armed: tuple[LiveSession, RecordingStimulator],
) -> None:
    session, stim = armed
    session._on_source_state(StateChange("streaming", 0.0, "test"))
    assert session._safety is not None and session._safety.state == SafetyState.ARMED
    assert stim.calls[-1].kind == "start" and session._fes_enabled


def _feed(session: LiveSession, clock: Clock, counters: range, *, valid: Any = None) -> None:
    """Frames of a 5 Hz tremor on gyro_y, one every 10 ms of ``clock``; ``valid(counter)``
    False: a frame without values."""
    for k in counters:
        clock.advance(0.01)
        values = [0.0, 0.0, 9.8, 0.0, 1.5 * math.sin(2 * math.pi * 5 * k / 100.0), 0.0]
        if valid is not None and not valid(k):
            values = [math.nan] * 6
        session._process(Frame(k, k / 100.0, clock(), tuple(values)))


def _tracking(
    armed: tuple[LiveSession, RecordingStimulator],
) -> tuple[LiveSession, SafetyLayer, Clock, Pipeline]:
    """The armed session on its stimulator's clock, its source streaming, its pipeline tracking
    2 s of valid frames, the last of them a control step (the safety layer's newest sample is
    the clock's time): the session, its safety layer, the clock and the pipeline."""
    session, stim = armed
    clock = stim.clock
    assert isinstance(clock, Clock) and session._safety is not None
    session.clock = clock
    session._source_state = "streaming"
    pipe = Pipeline(IMU6_CHANNELS, 100.0, lambda fs: make_tracker("ekf", fs), channel="gyro_y")
    session._pipeline = pipe
    _feed(session, clock, range(199))
    session._next_control_s = -math.inf  # (the 50 Hz steps fall on every other frame)
    _feed(session, clock, range(199, 200))
    return session, session._safety, clock, pipe


def _fault_found_before_the_stop(
    safety: SafetyLayer, stim: RecordingStimulator, fault: str
) -> None:
    """The safety layer's next stop comes just after its monitor (another thread, every 20 ms)
    found the device reporting ``fault``: the order a review forced."""
    stop = safety.stop

    def monitor_first(reason: str, **kw: Any) -> None:
        stim.fault_message = fault
        safety.check()
        stop(reason, **kw)

    safety.stop = monitor_first  # type: ignore[method-assign]


def test_the_missing_samples_stop_says_a_fault_that_latched_before_it(
    armed: tuple[LiveSession, RecordingStimulator],
) -> None:
    # the stale-data monitor (another thread, every 20 ms) latches a device fault between the
    # control step's look at the state and its stop: the stop changes nothing, and the event
    # must say the fault. Before, it said "too few valid IMU samples" (a review forced this
    # order), and the electrode fault was never announced (the ticker saw FES ended already)
    session, safety, clock, _pipe = _tracking(armed)
    stim = armed[1]
    assert safety.state == SafetyState.ARMED
    _fault_found_before_the_stop(safety, stim, "electrode error on channel 1")
    _feed(session, clock, range(200, 320), valid=lambda k: k % 4 == 0)
    assert safety.state == SafetyState.STOPPED
    assert safety.stop_reason == "device fault: electrode error on channel 1"
    said = [u["message"] for u in session.hub.updates if u.get("kind") == "stimulation_stopped"]
    assert said == ["Stimulation stopped: device fault: electrode error on channel 1."]


def test_an_imu_loss_stop_says_a_fault_that_latched_before_it(
    armed: tuple[LiveSession, RecordingStimulator],
) -> None:
    session, stim = armed
    assert session._safety is not None
    _fault_found_before_the_stop(session._safety, stim, "electrode error on channel 2")
    session._on_source_state(StateChange("lost", 0.0, "the port closed"))
    said = [u["message"] for u in session.hub.updates if u.get("kind") == "stimulation_stopped"]
    assert said == ["Stimulation stopped: device fault: electrode error on channel 2."]


def test_the_missing_share_is_said_rounded_up() -> None:
    # 50.1 % read "50 % ... missing: FES needs at most 50 %"
    assert LiveSession._too_few_valid(0.501).startswith("too few valid IMU samples: 51 % ")
    assert LiveSession._too_few_valid(0.75).startswith("too few valid IMU samples: 75 % ")


@pytest.mark.parametrize(
    ("frames_without_value", "same_read", "said"),
    [
        # a loaded machine's reader had handed on 60 ms of frames without a value when the
        # stale-data stop came (at 150 ms): before, the sentence wanted 100 ms of them, and said
        # "stale" alone while the status said the IMU streams
        (6, False, "; the last 6 frames before the stop carried no valid value."),
        # ... and those frames came in the newest valid one's read (one host time): before,
        # not said
        (6, True, "; the last 6 frames before the stop carried no valid value."),
        # one frame without a value, then silence (a battery's brown-out): before, "the IMU's
        # frames arrive", while nothing had for 140 ms and the source went stale next
        (1, False, "; the last frame before the stop carried no valid value."),
        (0, False, " ms)."),  # the frames stopped with the last valid one: stale is all there is
    ],
)
@pytest.mark.parametrize(
    "before_the_tick",
    [
        "",
        # the ticker tells the stop later (33 ms, more on a loaded machine): frames that came
        # after the stop are not of it, and a valid one since leaves the count of the stop's
        # moment unknown (before, the count began again from it: "the 1 frame", for 16)
        "frames without a value",
        "a valid frame, then frames without a value",
    ],
)
def test_a_stale_data_stop_says_the_frames_before_it_without_a_value(
    armed: tuple[LiveSession, RecordingStimulator],
    frames_without_value: int,
    same_read: bool,
    said: str,
    before_the_tick: str,
) -> None:
    session, safety, clock, _pipe = _tracking(armed)
    newest_valid = clock()
    for k in range(200, 200 + frames_without_value):
        host_s = newest_valid if same_read else clock.advance(0.01)
        session._process(Frame(k, k / 100.0, host_s, (math.nan,) * 6))
    clock.t = newest_valid + 0.151
    assert safety.check() == SafetyState.STOPPED
    k = 200 + frames_without_value
    if before_the_tick.startswith("a valid frame"):
        _feed(session, clock, range(k, k + 1))
        said = " ms)."
    if before_the_tick:
        _feed(session, clock, range(k + 1, k + 5), valid=lambda _k: False)
    session._watch_safety()
    stops = [u["message"] for u in session.hub.updates if u.get("kind") == "stimulation_stopped"]
    assert len(stops) == 1
    assert stops[0].startswith("Stimulation stopped: stale sensor data: newest valid sample 151")
    assert stops[0].endswith(said)


def test_a_sensor_that_fails_intermittently_stops_stimulation(
    armed: tuple[LiveSession, RecordingStimulator],
) -> None:
    # three frames in four carry no value: a valid sample still comes every 40 ms, so the
    # safety layer's stale-data stop (150 ms) never acts. Before, the controller went on
    # stimulating on a tracker fed a quarter of the data, for as long as the fault lasted.
    # (Fed by hand: over a real pty, a loaded machine's reader that stalled 110 ms made it a
    # stale-data stop first)
    session, safety, clock, pipe = _tracking(armed)
    assert safety.state == SafetyState.ARMED
    _feed(session, clock, range(200, 400), valid=lambda k: k % 4 == 0)
    assert safety.state == SafetyState.STOPPED
    assert safety.stop_reason.startswith("too few valid IMU samples: "), safety.stop_reason
    assert safety.stop_reason.endswith(
        " % of those of the last 1 s missing (a failing sensor or radio link)"
    )
    said = [u["message"] for u in session.hub.updates if u.get("kind") == "stimulation_stopped"]
    assert said == [f"Stimulation stopped: {safety.stop_reason}."]
    # enabling again is refused while the fault lasts, and the status says how much is missing
    assert pipe.recent_missing_fraction == pytest.approx(0.75)
    with pytest.raises(InterlockError, match="^too few valid IMU samples: 75 % .* at most 50 %"):
        session.enable_fes()
    assert safety.state == SafetyState.STOPPED
    # once a second of good frames has come, FES can be enabled again
    _feed(session, clock, range(400, 500))
    assert pipe.recent_missing_fraction == 0.0
    session.enable_fes()
    assert safety.state == SafetyState.ARMED


def test_a_link_that_loses_one_frame_in_five_keeps_stimulating(
    armed: tuple[LiveSession, RecordingStimulator],
) -> None:
    session, safety, clock, pipe = _tracking(armed)
    _feed(session, clock, range(200, 500), valid=lambda k: k % 5 != 0)
    assert pipe.recent_missing_fraction == pytest.approx(0.2)
    assert safety.state == SafetyState.ARMED, safety.stop_reason


def test_the_frames_without_a_value_are_said_of_the_stop_not_of_a_later_one(
    armed: tuple[LiveSession, RecordingStimulator],
) -> None:
    # the session ends before the ticker tells the stale-data stop: the reason reads "...; then
    # session ended", and the frames are of the first stop (before, the clause came after the
    # later one's words, as if the frames had come before the session's end)
    session, safety, clock, _pipe = _tracking(armed)
    newest_valid = clock()
    _feed(session, clock, range(200, 206), valid=lambda _k: False)
    clock.t = newest_valid + 0.151
    assert safety.check() == SafetyState.STOPPED
    safety.shutdown("session ended")
    session._watch_safety()
    stops = [u["message"] for u in session.hub.updates if u.get("kind") == "stimulation_stopped"]
    assert len(stops) == 1 and stops[0].startswith("Stimulation stopped: stale sensor data: ")
    assert stops[0].endswith(
        " ms); the last 6 frames before the stop carried no valid value; then session ended."
    )


LATE_MONITOR = (
    "the safety monitor ran 180 ms late (this computer was overloaded or paused), so the sensor "
    "may not be at fault"
)


@pytest.mark.parametrize(
    ("frames_without_value", "said"),
    [
        # none: the layer's clause is the event's
        (0, f"; {LATE_MONITOR}."),
        # one, read before the check was due, then this computer paused: both are said (before,
        # any such frame dropped the pause)
        (1, f"; {LATE_MONITOR}; the last frame before the stop carried no valid value."),
        # four, 10 ms apart, two of them after the check was due: this computer was reading
        # them, so the data were at fault and the clause is dropped (before this rule, both
        # were said, one contradicting the other)
        (4, "; the last 4 frames before the stop carried no valid value."),
    ],
)
def test_a_delay_put_on_this_computer_is_said_unless_frames_without_a_value_came_meanwhile(
    armed: tuple[LiveSession, RecordingStimulator], frames_without_value: int, said: str
) -> None:
    # the monitor's check, due 20 ms after the newest valid sample, came 180 ms late
    session, safety, clock, _pipe = _tracking(armed)
    newest_valid = clock()
    _feed(session, clock, range(200, 200 + frames_without_value), valid=lambda _k: False)
    due = newest_valid + 0.02
    clock.t = newest_valid + 0.2
    assert safety.check(due_s=due) == SafetyState.STOPPED
    assert safety.stop_reason.endswith(f"; {LATE_MONITOR}")
    session._watch_safety()
    stops = [u["message"] for u in session.hub.updates if u.get("kind") == "stimulation_stopped"]
    assert stops == [
        "Stimulation stopped: stale sensor data: newest valid sample 200 ms old (limit 150 ms)"
        + said
    ]
    # the status (the page's red banner) says what the event said: before, the layer's own
    # words, with the delay the event had taken back
    banner = session.status()["fes"]["stop_reason"]
    assert f"Stimulation stopped: {banner}." == stops[0]
    # ... and goes on saying it after a later stop, with that stop's words
    safety.shutdown("session ended")
    banner = session.status()["fes"]["stop_reason"]
    assert banner == stops[0].removeprefix("Stimulation stopped: ")[:-1] + "; then session ended"


def _step_times(safety: SafetyLayer, monkeypatch: pytest.MonkeyPatch) -> list[float]:
    """The sample times of the layer's control steps from now on, as they are made."""
    times: list[float] = []
    step = safety.step

    def counted(command: Any, *, sensor_time_s: float) -> Any:
        times.append(sensor_time_s)
        return step(command, sensor_time_s=sensor_time_s)

    monkeypatch.setattr(safety, "step", counted)
    return times


def test_the_control_steps_come_at_the_control_rate(
    armed: tuple[LiveSession, RecordingStimulator], monkeypatch: pytest.MonkeyPatch
) -> None:
    # 50 Hz over 100 Hz frames: every other frame, 20 ms apart. Before, a rounding error in
    # comparing k/100 with the last step's time plus 0.02 s skipped a frame in 4 of these 500
    # steps (30 ms apart)
    session, safety, clock, _pipe = _tracking(armed)
    times = _step_times(safety, monkeypatch)
    _feed(session, clock, range(200, 1200))  # 10 s
    assert len(times) == 500
    assert np.diff(times) == pytest.approx(0.02)


def test_the_control_steps_keep_the_control_rate_at_125_hz(
    armed: tuple[LiveSession, RecordingStimulator], monkeypatch: pytest.MonkeyPatch
) -> None:
    # 125 Hz frames, 8 ms apart: 50 Hz steps are 16 and 24 ms apart, 50 a second on average.
    # Before, each step was due 20 ms after the last, so came every 24 ms (41.7 Hz)
    session, safety, clock, _pipe = _tracking(armed)
    pipe = Pipeline(IMU6_CHANNELS, 125.0, lambda fs: make_tracker("ekf", fs), channel="gyro_y")
    session._pipeline = pipe
    times = _step_times(safety, monkeypatch)
    session._next_control_s = -math.inf  # (a new pipeline: its time starts again)
    for k in range(1250):  # 10 s
        clock.advance(0.008)
        gyro_y = 1.5 * math.sin(2 * math.pi * 5 * k / 125.0)
        session._process(Frame(k, k / 125.0, clock(), (0.0, 0.0, 9.8, 0.0, gyro_y, 0.0)))
    assert safety.state == SafetyState.ARMED, safety.stop_reason
    assert len(times) == 500
    assert set(np.round(np.diff(times), 3).tolist()) == {0.016, 0.024}
