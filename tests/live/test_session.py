"""Live sessions over real pseudo-terminals: the virtual patient's IMU through pyserial, the
EKF, the FES controller and safety layer, the ScienceMode2 driver and its emulator, the
recorder. Times below are bounds that separate mechanisms (our stop vs. the device's own 1.2 s
watchdog), not speed targets; speed is measured in bench/live.py."""

import math
import os
import re
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from tests.live.conftest import LoopThread, Viewer
from tremorlab.devices.frames import Frame
from tremorlab.devices.virtual_patient import PatientSample
from tremorlab.errors import ConfigError
from tremorlab.fes.controller import PatientConfig
from tremorlab.fes.safety import InterlockError, SafetyState
from tremorlab.fes.stimulation import MuscleChannel
from tremorlab.live.hub import Hub
from tremorlab.live.pipeline import HOST_RATE_TOLERANCE
from tremorlab.live.session import LiveConfig, LiveSession
from tremorlab.live.sources import SourceSpec
from tremorlab.recordings import read_recording
from tremorlab.scheduling import probe_realtime
from tremorlab.tracking.base import Estimate, Tracker
from tremorlab.tracking.registry import make_tracker

FES = PatientConfig(
    flexor=MuscleChannel(1, 20.0, 100.0, 300.0),
    extensor=MuscleChannel(2, 20.0, 100.0, 300.0),
    on_threshold=0.05,
    off_threshold=0.025,
    power_ref=1.0,
    hold_s=0.5,
    settle_s=0.5,  # quicker than a clinic's defaults: the tests need seconds, not minutes
    baseline_s=1.0,
)


def wait_for(cond: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


@pytest.fixture
def make_session(
    loop_thread: LoopThread, tmp_path: Path
) -> Iterator[Callable[..., tuple[LiveSession, Viewer]]]:
    made: list[LiveSession] = []

    def make(
        *,
        fes: PatientConfig | None = None,
        tracker: Callable[[float], Tracker] | None = None,
        realtime_priority: int = 0,
        **source: object,
    ) -> tuple[LiveSession, Viewer]:
        hub = Hub(loop_thread.loop)
        viewer = Viewer(loop_thread.loop, hub)
        spec = SourceSpec(**{"kind": "virtual", "rate_hz": 100.0, **source})  # type: ignore[arg-type]
        cfg = LiveConfig(
            spec, tmp_path / f"s{len(made)}.tlrec", fes=fes, realtime_priority=realtime_priority
        )
        session = LiveSession(
            cfg, hub, tracker or (lambda fs: make_tracker("ekf", fs)), session_id=len(made) + 1
        )
        session.start()
        made.append(session)
        viewers.append(viewer)
        return session, viewer

    viewers: list[Viewer] = []
    yield make
    for s in made:
        s.stop()
        s.hub.close()
    for v in viewers:
        v.future.result(timeout=5)


def test_streams_tracks_and_records_the_virtual_patient(make_session) -> None:  # type: ignore[no-untyped-def]
    session, viewer = make_session(tremor_hz=5.5)
    wait_for(lambda: session.status()["tracking"], 10, "the principal axis")
    session.record()
    wait_for(lambda: session.status()["recording"]["duration_s"] >= 6.0, 20, "6 s of recording")
    patient = session._sources.patient  # type: ignore[union-attr]
    est = session._pipeline.last.estimate  # type: ignore[union-attr]
    assert est.frequency_hz == pytest.approx(patient.last.tremor_frequency_hz, abs=0.5)  # type: ignore[union-attr]
    st = session.status()
    assert st["channel"]["name"] == "gyro_principal" and abs(st["channel"]["direction"][1]) > 0.95
    assert st["counters"]["checksum_failures"] == 0 and st["counters"]["missing_samples"] == 0
    out = session.stop()
    assert out.recording_path is not None
    rec = read_recording(out.recording_path)
    assert rec.n_samples == out.status["recording"]["samples"] > 550
    assert [c.name for c in rec.channels][:6] == [
        "acc_x",
        "acc_y",
        "acc_z",
        "gyro_x",
        "gyro_y",
        "gyro_z",
    ]
    updates = viewer.of_type("update")
    assert updates and {
        "t_s",
        "raw",
        "s_t",
        "s_v",
        "frequency_hz",
        "tremor_power",
        "amplitude",
        "angle_rad",
        "u",
        "pulse_width_us",
        "counters",
        "status",
        "frame_host_unix_s",
    } <= set(updates[-1])
    wait_for(lambda: viewer.events()[-1:] == ["session_stopped"], 2, "the session_stopped event")


def test_a_device_restart_mid_recording_goes_on_tracking_and_timing(make_session) -> None:  # type: ignore[no-untyped-def]
    # the IMU restarts during the recording: its counter begins again at 0 over the same pty.
    # Before, the pipeline dropped every frame until the counter passed its old value (no
    # sample tracked, the viewers' charts and FES starved), and the recording's duration (and
    # so every trial's start) was counted from the new counter: negative here
    session, _viewer = make_session()
    wait_for(lambda: session.status()["tracking"], 10, "tracking")
    session.record()
    wait_for(lambda: session.status()["recording"]["samples"] >= 300, 20, "3 s of recording")
    streamer = session._sources.streamer  # type: ignore[union-attr]
    restart_at = streamer.patient.n_samples
    original = streamer._frame
    streamer._frame = lambda sample: original(sample)._replace(counter=sample.index - restart_at)
    tracked = session.status()["counters"]["samples"]
    # 150 frames tracked since, while the device's new counter is still below its old one (1.5
    # s of the 3 s it takes to pass it). Before, none was until it passed. (Counted against
    # the recorder's count, written every 100 ms, a loaded machine's late look failed it)
    new_counter: list[int] = []

    def tracked_150() -> bool:
        n = session.status()["counters"]["samples"]
        new_counter.append(streamer.patient.n_samples - restart_at)  # (read after: not less)
        return n >= tracked + 150

    wait_for(tracked_150, 20, "150 frames tracked")
    assert new_counter[-1] < restart_at
    assert session.status()["counters"]["device_restarts"] == 1  # said in the status
    session.start_trial(task="rest", side="right", condition="baseline")
    out = session.stop()
    assert out.recording_path is not None
    rec = read_recording(out.recording_path)
    assert len(rec.metadata["discontinuities"]) == 1  # the restart: a segment appended
    assert rec.n_samples == out.status["recording"]["samples"]
    assert out.status["recording"]["duration_s"] == pytest.approx(rec.n_samples / rec.fs_hz)
    assert 0 < out.trials[0].start_s <= rec.duration_s


def test_a_witmotion_at_the_sessions_rate_of_200_hz_has_no_rate_warning(make_session) -> None:  # type: ignore[no-untyped-def]
    # a WitMotion has no counter: its parser gives a cycle the time counter / rate. It was told
    # 100 Hz whatever the session's: a 200 Hz device in a 200 Hz session was said to be at
    # 100 Hz ("off by a factor of 2"), and one at 200 Hz in a 100 Hz session not at all
    session, viewer = make_session(protocol="witmotion", rate_hz=200.0)
    wait_for(lambda: (session.status()["source"]["device_rate_hz"] or 0) > 0, 20, "its rate")
    wait_for(lambda: session.status()["source"]["host_rate_hz"] is not None, 20, "arrivals")
    source = session.status()["source"]
    assert source["device_rate_hz"] == pytest.approx(200.0, rel=0.01)
    assert source["host_rate_hz"] == pytest.approx(200.0, rel=HOST_RATE_TOLERANCE)
    assert source["rate_warning"] is None
    assert "rate_mismatch" not in viewer.events()


def test_a_device_clock_that_stands_still_is_said_as_such(make_session) -> None:  # type: ignore[no-untyped-def]
    session, viewer = make_session()
    streamer = session._sources.streamer  # type: ignore[union-attr]
    original = streamer._frame
    wait_for(lambda: session._pipeline is not None and session._pipeline._clock_last, 10, "frames")
    stuck: list[float] = []

    def frozen(sample: PatientSample) -> Frame:
        # the clock stops where it is: before, it jumped to 12 s, and a loaded machine that had
        # streamed a few frames first measured that jump as 0.25 Hz before the clock stood still
        frame = original(sample)
        stuck.append(frame.device_time_s)
        return frame._replace(device_time_s=stuck[0])

    streamer._frame = frozen
    wait_for(lambda: "rate_mismatch" in viewer.events(), 20, "the rate's event")
    said = [m for m in viewer.of_type("event") if m["kind"] == "rate_mismatch"]
    assert said[0]["message"] == (
        "The IMU's own clock stands still while its sample counter runs (a firmware fault): "
        "its rate cannot be checked against the 100 Hz this session was started with. Check "
        "the device's firmware."
    )
    assert session.status()["source"]["device_rate_hz"] is None


def test_a_device_at_another_rate_than_the_sessions_is_said(make_session) -> None:  # type: ignore[no-untyped-def]
    # the device's clock runs at 200 samples a second in a session started at 100 Hz (its
    # frequencies halved, its times doubled): said once, as an event and in the status
    session, viewer = make_session()
    streamer = session._sources.streamer  # type: ignore[union-attr]
    original = streamer._frame
    streamer._frame = lambda sample: original(sample)._replace(device_time_s=sample.index / 200)
    # the frames before the change ran at 100 Hz: the rate is measured from the first frame
    # after it (a loaded machine had streamed a few before, and the sentence read 200.2 Hz)
    wait_for(lambda: session._pipeline is not None, 10, "the pipeline")
    pipe = session._pipeline
    assert pipe is not None

    def changed() -> bool:
        last = pipe._clock_last
        return last is not None and last[1] == last[0] / 200

    wait_for(changed, 10, "a frame on the device's new clock")
    pipe._clock_from = None
    wait_for(lambda: "rate_mismatch" in viewer.events(), 20, "the rate's event")
    said = [m for m in viewer.of_type("event") if m["kind"] == "rate_mismatch"]
    assert len(said) == 1
    assert said[0]["message"].startswith("The IMU's own clock gives 200 Hz, not the 100 Hz")
    assert said[0]["message"].endswith("Stop, and start a session at the device's rate.")
    source = session.status()["source"]
    assert source["device_rate_hz"] == pytest.approx(200.0, rel=1e-3)
    # the status says it throughout (a page opened later shows it), without the advice
    assert source["rate_warning"] == (
        "The IMU's own clock gives 200 Hz, not the 100 Hz this session was started with: its "
        "frequencies and times are off by a factor of 0.5."
    )
    time.sleep(0.5)  # more ticks: said once
    assert viewer.events().count("rate_mismatch") == 1
    # the device restarts: no rate is measured for 5 s, and the warning stands (the recording
    # holds the wrong-rate stretch; a stop then had stored the session without its note)
    streamer._frame = original
    pipe._clock_from = None
    assert pipe.device_rate_hz is None
    assert session.status()["source"]["rate_warning"] == source["rate_warning"]
    session.stop()


def test_a_counter_that_stands_still_is_a_rate_warning_not_a_division_by_zero(
    tmp_path: Path,
) -> None:
    # a device (a hand-written sketch, say) whose clock runs while its counter stays at 0: its
    # rate is measured as 0 Hz. Before, the warning divided by it, so status() raised
    # ZeroDivisionError: every status read, the stream's hello and the stop (whose outcome
    # carries the status) failed with it
    from tremorlab.devices.frames import IMU6_CHANNELS
    from tremorlab.live.pipeline import Pipeline

    cfg = LiveConfig(SourceSpec(), tmp_path / "s.tlrec")
    session = LiveSession(cfg, Hub(None), lambda fs: make_tracker("ekf", fs), session_id=1)  # type: ignore[arg-type]
    pipe = Pipeline(IMU6_CHANNELS, 100.0, lambda fs: make_tracker("ekf", fs), channel="gyro_y")
    for k in range(700):  # 7 s of the device's clock, one counter
        pipe.feed(Frame(0, k / 100, 1000.0 + k / 100, (0.0,) * 6))
    assert pipe.device_rate_hz == 0.0
    session._pipeline = pipe
    warning = session.status()["source"]["rate_warning"]
    assert warning == (
        "The IMU's sample counter stands still while its own clock runs: it sends no new "
        "sample, not the 100 Hz this session was started with."
    )


def test_a_device_at_the_sessions_rate_has_no_rate_warning(make_session) -> None:  # type: ignore[no-untyped-def]
    session, _viewer = make_session()
    wait_for(lambda: session.status()["source"]["device_rate_hz"] is not None, 20, "the rate")
    source = session.status()["source"]
    assert source["device_rate_hz"] == pytest.approx(100.0, rel=1e-3)
    assert source["rate_warning"] is None
    session.stop()


def _stimulating(session: LiveSession) -> bool:
    em = session._sources.emulator  # type: ignore[union-attr]
    return bool(em.events) and em.events[-1].output.active


def _recording_and_stimulating(make_session) -> tuple[LiveSession, Viewer]:  # type: ignore[no-untyped-def]
    session, viewer = make_session(fes=FES)
    wait_for(lambda: session.status()["tracking"], 10, "tracking")
    session.record()
    session.enable_fes()
    wait_for(lambda: _stimulating(session), 20, "stimulation to start")
    return session, viewer  # type: ignore[no-any-return]


def test_unplug_stops_stimulation_and_the_session_resumes(make_session) -> None:  # type: ignore[no-untyped-def]
    session, viewer = _recording_and_stimulating(make_session)
    em = session._sources.emulator  # type: ignore[union-attr]
    streamer = session._sources.streamer  # type: ignore[union-attr]
    t_unplug = time.monotonic()
    streamer.unplug()
    wait_for(lambda: not _stimulating(session), 1.1, "stimulation to stop")
    stop = next(e for e in em.events if e.host_time_s >= t_unplug and not e.output.active)
    assert stop.kind != "watchdog"  # our safety layer stopped it, not the device's watchdog
    assert stop.host_time_s - t_unplug < 1.0
    assert session._safety.state == SafetyState.STOPPED  # type: ignore[union-attr]
    assert "IMU source lost" in session._safety.stop_reason  # type: ignore[union-attr]
    wait_for(lambda: "source_lost" in viewer.events(), 2, "the source_lost event")
    assert "stimulation_stopped" in viewer.events()
    recorded = session.status()["recording"]["samples"]
    time.sleep(1.0)  # an outage of 2 s or so
    t_replug = time.monotonic()
    streamer.replug()
    wait_for(lambda: session.status()["source"]["state"] == "streaming", 10, "the source to return")
    wait_for(lambda: session.status()["recording"]["samples"] > recorded + 100, 10, "new samples")
    assert "source_resumed" in viewer.events()
    # the return is stamped with the first sample after it, on the charts' clock (it carried
    # the last sample before the loss: an outage looked like none)
    # (the first of each: a loaded machine's stall after the replug may say "stale" and
    # "streaming again" once more)
    lost = next(m for m in viewer.of_type("event") if m["kind"] == "source_lost")
    back = next(m for m in viewer.of_type("event") if m["kind"] == "source_resumed")
    assert back["t_s"] - lost["t_s"] >= 0.8 * (t_replug - t_unplug)
    time.sleep(0.5)
    assert not _stimulating(session)  # stays off until the clinician enables FES again
    assert session.status()["counters"]["missing_samples"] > 0  # the outage is a counted gap
    session.enable_fes()
    wait_for(lambda: _stimulating(session), 20, "stimulation to restart on request")


def test_fes_waits_for_the_tracked_axis(make_session) -> None:  # type: ignore[no-untyped-def]
    # until the principal axis is chosen no sample reaches the safety layer: before, FES armed
    # then and stopped 150 ms later for "stale sensor data", pointing at a sensor fault
    session, _viewer = make_session(fes=FES)
    wait_for(lambda: session.status()["tracking"], 10, "tracking")
    pipe = session._pipeline
    assert pipe is not None
    pipe._tracking = False  # as in the first second of data
    with pytest.raises(InterlockError, match="still choosing the sensor's axis"):
        session.enable_fes()
    assert session._safety.state == SafetyState.DISARMED  # type: ignore[union-attr]
    pipe._tracking = True
    session.enable_fes()
    wait_for(lambda: _stimulating(session), 20, "stimulation")


def test_estop_reaches_the_stimulator_and_latches(make_session) -> None:  # type: ignore[no-untyped-def]
    session, _viewer = make_session(fes=FES)
    wait_for(lambda: session.status()["tracking"], 10, "tracking")
    session.enable_fes()
    wait_for(lambda: _stimulating(session), 20, "stimulation")
    em = session._sources.emulator  # type: ignore[union-attr]
    t0 = time.monotonic()
    session.estop()
    session.estop()  # the dashboard's second route: nothing more, announced once
    wait_for(lambda: not _stimulating(session), 1.0, "the e-stop")
    wait_for(lambda: "estop" in _viewer.events(), 5.0, "the announcement")
    time.sleep(0.2)
    assert _viewer.events().count("estop") == 1
    stop = next(e for e in em.events if e.host_time_s >= t0 and not e.output.active)
    assert stop.kind != "watchdog"
    assert session.status()["fes"]["state"] == "estopped"
    with pytest.raises(Exception, match="e-stop is latched"):
        session.enable_fes()
    session.reset_estop()
    session.enable_fes()
    wait_for(lambda: _stimulating(session), 20, "stimulation after the reset")


def test_frames_of_values_that_are_not_numbers_stop_stimulation(make_session) -> None:  # type: ignore[no-untyped-def]
    # a failing sensor that still sends well-formed frames, counting on, every value NaN: the
    # tracker only predicts, its power stays frozen, and the frames keep arriving on time.
    # Before, the controller went on stepping on the frozen power (its integrator winding up)
    # and every frame counted as fresh data: the stimulation ran on to the 40-minute cap
    session, _viewer = make_session(fes=FES)
    wait_for(lambda: session.status()["tracking"], 10, "tracking")
    session.enable_fes()
    wait_for(lambda: _stimulating(session), 20, "stimulation to start")
    streamer = session._sources.streamer  # type: ignore[union-attr]
    columns = len(streamer._columns)
    streamer._frame = lambda sample: Frame(
        sample.index, sample.t_s, math.nan, (math.nan,) * columns
    )
    t0 = time.monotonic()
    wait_for(lambda: not _stimulating(session), 2.0, "stimulation to stop")
    safety = session._safety
    assert safety is not None and safety.state == SafetyState.STOPPED
    assert safety.stop_reason.startswith("stale sensor data: newest valid sample")
    assert session.status()["source"]["state"] == "streaming"  # the frames did keep coming
    # stopped by the safety layer (150 ms of no valid sample), not by the device's watchdog
    em = session._sources.emulator  # type: ignore[union-attr]
    assert em.events[-1].kind != "watchdog" and em.events[-1].host_time_s - t0 < 1.0
    # said so that it does not contradict the status's "streaming"; and no enable arms into
    # the same stop again (before, each one armed and stopped 150 ms later)
    wait_for(lambda: "stimulation_stopped" in _viewer.events(), 5, "the stop's event")
    said = [m for m in _viewer.of_type("event") if m["kind"] == "stimulation_stopped"]
    assert re.search(
        r"; the last (\d+ frames|frame) before the stop carried no valid value\.$",
        said[-1]["message"],
    )
    wait_for(lambda: not session._valid_data_within(1.0), 5, "a second without a value")
    with pytest.raises(InterlockError, match="^the IMU's frames carry no valid value"):
        session.enable_fes()
    assert safety.state == SafetyState.STOPPED


def test_frames_of_opposite_infinities_are_missing_samples_not_a_failure(make_session) -> None:  # type: ignore[no-untyped-def]
    # a saturated sensor sends +inf and -inf on the gyroscope's axes, which the principal
    # axis weighs with signs that make inf - inf. Before, math.fsum raised on it in the
    # per-sample work and the session failed ("internal error: -inf + inf in fsum")
    session, _viewer = make_session()
    wait_for(lambda: session.status()["tracking"], 10, "tracking")
    d = session.status()["channel"]["direction"]
    streamer = session._sources.streamer  # type: ignore[union-attr]
    original = streamer._frame
    bad = (0.0, 0.0, 9.8, math.copysign(math.inf, d[0]), -math.copysign(math.inf, d[1]), 0.0)
    streamer._frame = lambda sample: original(sample)._replace(values=bad)
    before = session.status()["counters"]["samples"]
    # tracked on (as missing samples). (Waited for by the parser's count, which runs a read
    # ahead of the tracker: a read of more than 10 frames failed it)
    wait_for(lambda: session.status()["counters"]["samples"] >= before + 50, 20, "50 samples")
    assert session.status()["error"] == "" and session.state == "previewing"


def test_a_value_beyond_the_sensors_range_is_a_missing_sample_and_said(make_session) -> None:  # type: ignore[no-untyped-def]
    # one frame that passes every check but carries 3.4e38 rad/s (float32's largest) on the
    # gyroscope's main axis, while stimulating. Before, the EKF's tremor power went from about
    # 0.4 to 1e71 and stayed above 1e60 for minutes, and the controller stimulated on it
    session, viewer = _recording_and_stimulating(make_session)
    streamer = session._sources.streamer  # type: ignore[union-attr]
    original = streamer._frame
    axis = max(range(3), key=lambda i: abs(session.status()["channel"]["direction"][i]))
    sent: list[int] = []

    def spike(sample):  # type: ignore[no-untyped-def]
        frame = original(sample)
        if not sent:
            sent.append(frame.counter)
            values = list(frame.values)
            values[3 + axis] = 3.4e38
            frame = frame._replace(values=tuple(values))
        return frame

    streamer._frame = spike
    wait_for(lambda: session.status()["counters"]["values_out_of_range"] == 1, 5, "the spike")
    time.sleep(1.0)
    power = session._pipeline.last.estimate.tremor_power  # type: ignore[union-attr]
    assert power < 10.0, power
    assert session._safety.state == SafetyState.ARMED  # type: ignore[union-attr]
    events = [m for m in viewer.of_type("event") if m["kind"] == "sensor_fault"]
    assert len(events) == 1 and "beyond what a wrist IMU reads" in events[0]["message"]
    out = session.stop()
    rec = read_recording(out.recording_path)
    gyro = rec.samples[:, 3 + axis]
    assert np.isnan(gyro).sum() == 1 and np.nanmax(np.abs(gyro)) < 80.0


class _FailOnRequest(Tracker):
    """Works until ``fail`` is set, then raises: a bug in the per-sample work."""

    fail = threading.Event()

    def __init__(self, fs_hz: float) -> None:
        super().__init__(fs_hz)
        self.inner = make_tracker("ekf", fs_hz)

    def step(self, sample: float) -> Estimate:
        if self.fail.is_set():
            raise RuntimeError("simulated bug")
        return self.inner.step(sample)

    def reset(self) -> None:
        self.inner.reset()


def test_a_failing_worker_stops_stimulation(make_session) -> None:  # type: ignore[no-untyped-def]
    _FailOnRequest.fail.clear()
    session, _viewer = make_session(fes=FES, tracker=_FailOnRequest)
    wait_for(lambda: session.status()["tracking"], 10, "tracking")
    session.enable_fes()
    wait_for(lambda: _stimulating(session), 20, "stimulation")  # on before the bug strikes
    _FailOnRequest.fail.set()
    wait_for(lambda: session.state == "failed", 5, "the worker to fail")
    wait_for(lambda: not _stimulating(session), 1.0, "stimulation to stop")
    assert "worker failed" in session._safety.stop_reason  # type: ignore[union-attr]
    assert "internal error: simulated bug" in session.status()["error"]
    # a failed session is torn down by its stop too (before, stop() returned at once, leaving
    # its recorder, its journal and its ports open), and stays failed
    session.stop()
    assert session.state == "failed"
    assert session._recorder is not None and not session._recorder.is_alive()


def test_latency_percentiles_are_within_one_percent_and_the_maximum_is_exact() -> None:
    from tremorlab.live.session import _Latency

    lat = _Latency()
    assert lat.percentiles() == {"p50_ms": None, "p99_ms": None, "max_ms": None, "n": 0}
    values_s = [k * 1e-5 for k in range(1, 10_001)]  # 0.01 ms ... 100 ms, uniform
    for v in reversed(values_s):
        lat.add(v)
    lat.add(0.0)  # below the first bin: counted there
    p = lat.percentiles()
    assert p["n"] == 10_001
    # the exact order statistics: ceil(q n)-th smallest of {0} ∪ values
    exact_p50_ms, exact_p99_ms = values_s[5001 - 2] * 1e3, values_s[9901 - 2] * 1e3
    assert exact_p50_ms <= p["p50_ms"] <= 1.01 * exact_p50_ms  # type: ignore[operator]
    assert exact_p99_ms <= p["p99_ms"] <= 1.01 * exact_p99_ms  # type: ignore[operator]
    assert p["max_ms"] == pytest.approx(100.0, rel=1e-12)
    lat.add(1e6)  # beyond the last bin: the percentile never exceeds the maximum
    assert lat.percentiles()["max_ms"] == pytest.approx(1e9)
    lat.reset()
    assert lat.percentiles()["n"] == 0


def test_latency_percentiles_pick_the_right_order_statistic() -> None:
    from tremorlab.live.session import _Latency

    lat = _Latency()
    values_ms = [1.0 * 1.1**k for k in range(100)]  # 10 % apart: each in a bin of its own
    for v in values_ms:
        lat.add(v / 1000)
    p = lat.percentiles()
    # ranks ceil(0.5 n) = 50 and ceil(0.99 n) = 99 of 100 (1-based), each within its 1 % bin
    assert values_ms[49] <= p["p50_ms"] <= 1.01 * values_ms[49]  # type: ignore[operator]
    assert values_ms[98] <= p["p99_ms"] <= 1.01 * values_ms[98]  # type: ignore[operator]
    assert p["p99_ms"] <= p["max_ms"] == pytest.approx(values_ms[-1])  # type: ignore[operator]
    lat.add(float("nan"))  # a clock gone wrong is counted, never raised
    assert lat.percentiles()["n"] == 101


def _policy(thread: threading.Thread) -> tuple[int, int]:
    tid = thread.native_id
    assert tid is not None
    policy = os.sched_getscheduler(tid) & ~os.SCHED_RESET_ON_FORK
    return policy, os.sched_getparam(tid).sched_priority


def _policies() -> list[tuple[str, tuple[int, int]]]:
    """Every running thread's name and scheduling; a thread that ended meanwhile (an earlier
    test's, finishing) is left out (it raised ProcessLookupError)."""
    out = []
    for t in threading.enumerate():
        try:
            out.append((t.name, _policy(t)))
        except ProcessLookupError:
            assert not t.is_alive(), t.name
    return out


realtime_permitted = pytest.mark.skipif(
    not probe_realtime(6).startswith("SCHED_FIFO"),
    reason="this process may not use SCHED_FIFO (needs CAP_SYS_NICE or RLIMIT_RTPRIO >= 6)",
)


@realtime_permitted
def test_the_reader_and_the_stop_paths_run_real_time_the_rest_normal(make_session) -> None:  # type: ignore[no-untyped-def]
    session, _viewer = make_session(fes=FES, realtime_priority=5)
    wait_for(lambda: session.status()["tracking"], 10, "tracking")
    assert session.status()["scheduling"] == {
        "reader": "SCHED_FIFO 5",
        "stop_paths": "SCHED_FIFO 6",
    }
    by_name = {t.name: t for t in threading.enumerate()}
    assert _policy(by_name["serial-source"]) == (os.SCHED_FIFO, 5)
    # every stop path above every sample: the safety monitor, and the driver's ack reader
    # that a stop waits for
    assert _policy(by_name["fes-safety-monitor"]) == (os.SCHED_FIFO, 6)
    assert _policy(by_name["rehastim2-reader"]) == (os.SCHED_FIFO, 6)
    for name in ("live-1-ticker", "live-1-recorder", "pty-streamer"):
        assert _policy(by_name[name]) == (os.SCHED_OTHER, 0), name


def test_the_reader_stays_normal_when_the_stop_paths_cannot_run_above_it(
    make_session, monkeypatch: pytest.MonkeyPatch
) -> None:  # type: ignore[no-untyped-def]
    # as with an RLIMIT_RTPRIO of exactly the reader's priority: the reader would be allowed,
    # its stop paths not; a reader above its own stop paths is refused
    refused = "normal (not permitted: Operation not permitted)"
    monkeypatch.setattr("tremorlab.live.session.probe_realtime", lambda p: refused)
    session, _viewer = make_session(fes=FES, realtime_priority=5)
    wait_for(lambda: session.status()["tracking"], 10, "tracking")
    sched = session.status()["scheduling"]
    assert sched["stop_paths"] == refused
    assert sched["reader"] == f"normal (the stop paths could not run above it: {refused})"
    for name, policy in _policies():
        assert policy == (os.SCHED_OTHER, 0), name


def test_real_time_off_leaves_every_thread_normal(make_session) -> None:  # type: ignore[no-untyped-def]
    session, _viewer = make_session(fes=FES)
    wait_for(lambda: session.status()["tracking"], 10, "tracking")
    off = "normal (real-time priority off)"
    assert session.status()["scheduling"] == {"reader": off, "stop_paths": off}
    for name, policy in _policies():
        assert policy == (os.SCHED_OTHER, 0), name


def test_a_real_time_priority_out_of_range_is_one_sentence(tmp_path: Path) -> None:
    cfg = LiveConfig(SourceSpec(), tmp_path / "s.tlrec", realtime_priority=98)
    with pytest.raises(ConfigError, match="real-time priority is 0 \\(off\\) to 97, not 98"):
        LiveSession(cfg, Hub(None), lambda fs: make_tracker("ekf", fs), session_id=1)  # type: ignore[arg-type]


def test_the_status_writes_its_start_as_the_api_writes_utc(make_session) -> None:  # type: ignore[no-untyped-def]
    session, _viewer = make_session()
    started = session.status()["started_at"]
    assert started.endswith("Z") and "+00:00" not in started, started
    session.stop()


def test_a_full_disk_under_the_recording_keeps_the_stimulation_journal_going(
    make_session,  # type: ignore[no-untyped-def]
) -> None:
    # the recorder thread writes the recording and, alone, the stimulation journal. Before, an
    # OSError from the recording (a full disk, EIO) ended it silently: the status said nothing,
    # and every later stop, an e-stop's too, never reached the journal a crash would leave
    import errno

    from tremorlab.live.journal import journal_path, read_journal

    session, viewer = make_session(fes=FES)
    wait_for(lambda: session.status()["tracking"], 20, "tracking")
    session.record()
    session.enable_fes()
    wait_for(lambda: session._sources.emulator.stimulating, 30, "stimulation")
    journal = journal_path(session.config.recording_path)
    wait_for(journal.exists, 5, "the journal")

    def disk_full(_rows: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    session._writer._write_block = disk_full
    wait_for(lambda: session.status()["error"], 5, "the error said")
    assert session.status()["error"] == (
        "recording failed: OSError: [Errno 28] No space left on device"
    )
    # said (the event reaches the viewers through the loop's thread, after the status says it)
    wait_for(lambda: "recording_failed" in viewer.events(), 5, "the event")
    session.estop("e-stop pressed")
    wait_for(lambda: read_journal(journal)[1][-1].kind == "estop", 5, "the e-stop in the journal")
    wait_for(lambda: "estop" in viewer.events(), 5, "the e-stop's event")
    assert viewer.events().count("recording_failed") == 1  # said once
    assert session._recorder.is_alive()
