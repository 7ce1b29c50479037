"""The per-sample work of a live session, without threads or ports."""

import math
import sys
import threading
from collections import deque

import numpy as np
import pytest

from tremorlab.devices.frames import IMU6_CHANNELS, Frame
from tremorlab.errors import ConfigError, DeviceError
from tremorlab.live.pipeline import Pipeline
from tremorlab.tracking.registry import make_tracker

FS = 100.0


def _frames(n: int, *, f_hz: float = 5.0, axis: int = 4, start: int = 0) -> list[Frame]:
    """Tremor on one gyroscope axis (index 3-5 of IMU6), noise elsewhere."""
    rng = np.random.default_rng(0)
    out = []
    for k in range(start, start + n):
        values = list(0.01 * rng.standard_normal(6))
        values[axis] += 1.5 * math.sin(2 * math.pi * f_hz * k / FS)
        out.append(Frame(k, k / FS, 1000.0 + k / FS, tuple(values)))
    return out


class _NoTracker:
    """A tracker that costs nothing (the window's bookkeeping is what a test times)."""

    def step(self, sample: float) -> object:
        return _ESTIMATE


_ESTIMATE = make_tracker("ekf", FS).step(0.0)


def _pipeline(**kw: object) -> Pipeline:
    return Pipeline(IMU6_CHANNELS, FS, lambda fs: make_tracker("ekf", fs), **kw)  # type: ignore[arg-type]


def test_principal_axis_is_chosen_then_every_sample_is_tracked() -> None:
    pipe = _pipeline()
    points = []
    for f in _frames(600):
        points += pipe.feed(f)
    assert pipe.ready and pipe.channel_name == "gyro_principal" and pipe.unit == "rad/s"
    assert pipe.direction is not None and abs(pipe.direction[1]) > 0.99  # gyro_y
    assert len(points) == 600  # the calibration samples are tracked too, none lost
    assert [p.t_s for p in points[:3]] == pytest.approx([0.0, 0.01, 0.02])
    assert points[-1].estimate.frequency_hz == pytest.approx(5.0, abs=0.1)


def test_the_newest_frames_time_is_known_while_the_axis_is_chosen() -> None:
    # no point exists until the principal axis is chosen: events of that first second (a
    # recording or a trial started at once) had all said 0.0 s
    pipe = _pipeline()
    assert pipe.newest_t_s == 0.0
    for f in _frames(90, start=5):  # (the device's counter need not start at 0)
        assert pipe.feed(f) == []
    assert pipe.last is None and pipe.newest_t_s == pytest.approx(0.89)


def test_a_gap_is_stepped_over_predict_only_and_counted() -> None:
    pipe = _pipeline(channel="gyro_y")
    frames = _frames(300)
    for f in frames[:200]:
        pipe.feed(f)
    out = pipe.feed(frames[230])  # counters 200-229 lost on the way
    assert len(out) == 31
    assert all(math.isnan(p.raw) for p in out[:-1]) and math.isfinite(out[-1].raw)
    assert all(math.isfinite(p.estimate.s_t) for p in out)
    assert pipe.missing == 30 and pipe.samples == 231
    assert [p.t_s for p in out[:2]] == pytest.approx([2.00, 2.01])


def test_a_single_missing_sample_is_stepped_over_too() -> None:
    # one lost frame (the commonest gap on a serial line) is a gap of one: the tracker steps
    # over it predict-only so that its time stays the device's, and it is counted
    pipe = _pipeline(channel="gyro_y")
    frames = _frames(300)
    for f in frames[:200]:
        pipe.feed(f)
    out = pipe.feed(frames[201])  # counter 200 lost
    assert len(out) == 2 and math.isnan(out[0].raw) and math.isfinite(out[1].raw)
    assert [p.t_s for p in out] == pytest.approx([2.00, 2.01])
    assert pipe.missing == 1 and pipe.samples == 202


def test_a_long_outage_restarts_the_tracker() -> None:
    pipe = _pipeline(channel="gyro_y", max_gap_s=1.0)
    frames = _frames(500)
    for f in frames[:100]:
        pipe.feed(f)
    pipe.feed(frames[400])
    assert pipe.restarts == 1 and pipe.missing == 300


def test_the_missing_share_of_the_last_second_counts_gaps_and_frames_without_values() -> None:
    pipe = _pipeline(channel="gyro_y")
    assert pipe.recent_missing_fraction == 0.0  # nothing tracked yet
    frames = _frames(700)
    for f in frames[:200]:
        pipe.feed(f)
    assert pipe.recent_missing_fraction == 0.0
    # three frames in four without a value (a failing sensor that still counts on): a valid
    # one comes every 40 ms, so no stale-data stop would ever act on it
    for f in frames[200:300]:
        pipe.feed(f if f.counter % 4 == 0 else f._replace(values=(math.nan,) * 6))
    assert pipe.recent_missing_fraction == pytest.approx(0.75)
    for f in frames[300:350]:  # half a second of good frames: 250-349 hold 12 + 50 valid
        pipe.feed(f)
    assert pipe.recent_missing_fraction == pytest.approx(0.38)
    pipe.feed(frames[360])  # counters 350-359 lost on the way: gap samples count too
    assert pipe.recent_missing_fraction == pytest.approx(0.40)  # 261-360: 9 + 50 + 1 valid
    pipe.feed(frames[600])  # a long outage restarts the tracker: a whole window missing
    assert pipe.restarts == 1 and pipe.recent_missing_fraction == pytest.approx(0.99)
    for f in frames[601:700]:
        pipe.feed(f)
    assert pipe.recent_missing_fraction == 0.0
    # a device restart (its counter back to 0) restarts the tracker too: a whole window
    # missing as well (before, FES could be enabled on the fresh tracker's first sample)
    pipe.feed(frames[0])
    assert pipe.restarts == 2 and pipe.recent_missing_fraction == pytest.approx(0.99)


def test_the_missing_share_read_from_another_thread_is_of_one_window() -> None:
    # the status and an FES enable read it on other threads while frames are tracked: the
    # count and the length were two reads, and while the window filled with valid samples
    # they read up to 100 % missing (a review's check: 25,643 such reads in 8 s)
    frames = _frames(100)
    wrong: list[float] = []
    done = threading.Event()
    pipe = _pipeline(channel="gyro_y")

    def read() -> None:
        while not done.is_set():
            share = pipe.recent_missing_fraction
            if share != 0.0:
                wrong.append(share)

    reader = threading.Thread(target=read, daemon=True)
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # the threads take turns as often as they can
    reader.start()
    try:
        for _ in range(200):  # windows filling from empty
            pipe = _pipeline(channel="gyro_y")
            pipe.tracker = _NoTracker()  # type: ignore[assignment]
            for f in frames:
                pipe.feed(f)
    finally:
        done.set()
        reader.join(5)
        sys.setswitchinterval(interval)
    assert wrong == []


def test_a_device_restart_goes_on_tracking_at_the_next_sample() -> None:
    # the device's counter starts again at 0 (it restarted: an Arduino resets when its port is
    # opened again). Before, every frame until the counter passed its old value was taken for
    # a repeated one and dropped: 3 s here, the rest of the session after an hour's recording
    pipe = _pipeline(channel="gyro_y")
    frames = _frames(800)
    points = []
    for f in frames[:500]:
        points += pipe.feed(f)
    for f in frames[500:]:
        points += pipe.feed(f._replace(counter=f.counter - 500))
    assert len(points) == 800 and pipe.samples == 800 and pipe.missing == 0
    assert pipe.restarts == 1  # how long the device was away is unknown: a fresh tracker
    assert [p.t_s for p in points[499:502]] == pytest.approx([4.99, 5.00, 5.01])
    assert pipe.feed(frames[-1]._replace(counter=299)) == []  # a repeated frame is dropped


def test_infinite_or_huge_values_on_the_principal_axis_are_a_missing_sample() -> None:
    # tremor on gyro_x and gyro_y together: the principal axis weighs both. A frame reading
    # +inf on one and -inf on the other (a failing sensor, saturated) or values whose weighted
    # sum overflows (a csv line of 1.7e308s) made math.fsum raise: the session failed on it
    rng = np.random.default_rng(0)
    pipe = _pipeline()
    for k in range(300):
        values = list(0.01 * rng.standard_normal(6))
        tremor = 1.5 * math.sin(2 * math.pi * 5.0 * k / FS)
        values[3] += tremor
        values[4] += tremor
        pipe.feed(Frame(k, k / FS, 0.0, tuple(values)))
    assert pipe.direction is not None and abs(pipe.direction[0]) > 0.6
    sign = math.copysign(1.0, pipe.direction[0] * pipe.direction[1])
    bad = [
        (0.0, 0.0, 9.8, math.inf, -sign * math.inf, 0.0),
        (0.0, 0.0, 9.8, 1.7e308, sign * 1.7e308, 0.0),
    ]
    for k, values in enumerate(bad, start=300):
        (point,) = pipe.feed(Frame(k, k / FS, 0.0, values))
        assert math.isnan(point.raw) and math.isfinite(point.estimate.s_t)
    assert pipe.samples == 302


@pytest.mark.parametrize(("channel", "expected_rad"), [("gyro_y", 0.05), ("pitch", 0.05)])
def test_the_tremor_angle_is_an_angle_whatever_the_tracked_unit(
    channel: str, expected_rad: float
) -> None:
    # a WitMotion wrist flexing 0.05 rad at 5 Hz: its gyroscope reads the rate, its pitch the
    # angle. angle_rad (what the 3D arm turns the wrist by) is 0.05 rad from either; before,
    # the pitch's s_t (rad) was integrated too, giving 0.05 / (2π 5) = 0.0016 "rad"
    from tremorlab.devices.protocols import WitMotionProtocol

    channels = WitMotionProtocol().channels
    pipe = Pipeline(channels, FS, lambda fs: make_tracker("ekf", fs), channel=channel)
    w = 2 * math.pi * 5.0
    angles = []
    for k in range(1000):
        t = k / FS
        values = [0.0] * 9
        values[4] = 0.05 * w * math.cos(w * t)  # gyro_y, rad/s
        values[7] = 0.05 * math.sin(w * t)  # pitch, rad
        angles += [p.angle_rad for p in pipe.feed(Frame(k, t, 0.0, tuple(values)))]
    assert max(abs(a) for a in angles[-100:]) == pytest.approx(expected_rad, rel=0.2)


def test_an_acceleration_has_no_tremor_angle() -> None:
    # ∫ s_t dt of an accelerometer is a velocity (m/s), which was published as angle_rad and
    # drawn by the 3D arm as radians; now it is null
    pipe = _pipeline(channel="acc_z")
    for f in _frames(200):
        for p in pipe.feed(f):
            pipe.add_point(p)
    assert pipe.take_points()["angle_rad"] == [None] * 50


def test_updates_are_decimated_and_json_safe() -> None:
    pipe = _pipeline(channel="gyro_y", max_points=50)
    for f in _frames(1000):
        for p in pipe.feed(f):
            pipe.add_point(p, u=0.2, pulse_width_us=150.0)
    pts = pipe.take_points()
    assert len(pts["t_s"]) == 50
    assert pts["u"] == [0.2] * 50 and pts["pulse_width_us"] == [150.0] * 50
    assert pts["t_s"][-1] == pytest.approx(9.99)
    assert pipe.take_points()["t_s"] == []


def test_unknown_channel_is_one_sentence_about_the_input() -> None:
    # a ConfigError, so that POST /live/sessions answers 422 (invalid input) as docs/api.md
    # says; before, a DeviceError, the 400 of a port that cannot be opened
    with pytest.raises(ConfigError, match="the source has no channel 'emg'") as err:
        _pipeline(channel="emg")
    assert not isinstance(err.value, DeviceError)


def test_the_devices_own_clock_gives_its_rate() -> None:
    # A device sending 200 samples per second of its clock to a session started at 100 Hz:
    # every frequency the session tracks is halved and every time doubled, and before nothing
    # said so. Its rate comes from its clock once 5 s of it have passed
    pipe = _pipeline(channel="gyro_y")
    frames = [f._replace(device_time_s=f.counter / 200.0) for f in _frames(1200)]
    for f in frames[:999]:  # 4.99 s of its clock
        pipe.feed(f)
    assert pipe.device_rate_hz is None
    for f in frames[999:]:
        pipe.feed(f)
    assert pipe.device_rate_hz == pytest.approx(200.0)
    # a restart (the counter and the clock from 0 again) measures afresh
    pipe.feed(frames[0])
    assert pipe.device_rate_hz is None
    # a device at its nominal rate
    nominal = _pipeline(channel="gyro_y")
    for f in _frames(600):
        nominal.feed(f)
    assert nominal.device_rate_hz == pytest.approx(FS)


def test_the_arrival_rate_by_this_computers_clock_is_measured() -> None:
    # a board that sends 400 frames a second, its counter and clock stamped for 100 Hz: its own
    # clock says 100 Hz, and before nothing said that every frequency was off by 4
    pipe = _pipeline(channel="gyro_y")
    frames = [f._replace(host_time_s=1000.0 + f.counter / 400.0) for f in _frames(5200)]
    for f in frames[:4799]:  # 12 s: 10 s from the anchor, the frame of 2 s that came least late
        pipe.feed(f)
    assert pipe.host_rate_hz is None
    for f in frames[4799:]:
        pipe.feed(f)
    assert pipe.device_rate_hz == pytest.approx(FS)
    assert pipe.host_rate_hz == pytest.approx(400.0)
    # a pause of more than 0.5 s between two frames (a device that stopped sampling, its
    # counter with it) measures afresh: its span would count as time the device sent nothing
    late = frames[-1]
    pipe.feed(late._replace(counter=late.counter + 1, host_time_s=late.host_time_s + 0.6))
    assert pipe.host_rate_hz is None
    # frames that arrive in bursts (a USB adapter's 16 ms) at the nominal rate
    nominal = _pipeline(channel="gyro_y")
    for f in _frames(1200):
        arrival_s = math.ceil(f.counter / FS / 0.016) * 0.016  # at the next 16 ms boundary
        nominal.feed(f._replace(host_time_s=1000.0 + arrival_s))
    assert nominal.host_rate_hz == pytest.approx(FS, rel=0.02)


def test_a_device_clock_that_goes_back_or_stands_still_gives_no_false_rate() -> None:
    # a device at 100 Hz whose clock restarts at 0 while its counter goes on: before, its rate
    # read 201 Hz, then 173 Hz ("a session at the device's rate" advised for a right one)
    pipe = _pipeline(channel="gyro_y")
    frames = _frames(1500)
    for f in frames[:700]:
        pipe.feed(f)
    for f in frames[700:]:
        pipe.feed(f._replace(device_time_s=(f.counter - 700) / FS))
    assert pipe.device_rate_hz == pytest.approx(FS)
    assert not pipe.clock_stands_still
    # a clock that stands still while the counter runs: said as such, with no rate (before,
    # the rate rose without end: 106, then 237 Hz)
    still = _pipeline(channel="gyro_y")
    for f in frames[:700]:
        still.feed(f)
    for f in frames[700:799]:
        still.feed(f._replace(device_time_s=7.0))
    assert not still.clock_stands_still  # (99 frames: under a second's worth)
    # measured up to where it stopped: before, the rate rose over that second (110 Hz, said)
    assert still.device_rate_hz == pytest.approx(FS)
    for f in frames[799:1000]:
        still.feed(f._replace(device_time_s=7.0))
    assert still.clock_stands_still and still.device_rate_hz is None
    # it runs again: measured afresh from there, not across the pause
    for f in frames[1000:]:
        still.feed(f._replace(device_time_s=7.0 + (f.counter - 999) / FS))
    assert not still.clock_stands_still
    assert still.device_rate_hz is None  # (5 s of its clock not yet passed)


def test_a_device_clock_that_jumps_forward_is_measured_afresh() -> None:
    # a 100 Hz device whose clock jumps 12 s ahead between two samples (a firmware fault): before,
    # the jump counted as 12 s in which it sent one sample, and the rate read 53.8 Hz ("off by a
    # factor of 1.86", said and latched); a clock that jumps and then stands still read 0.25 Hz
    # until a second of its counter had passed
    pipe = _pipeline(channel="gyro_y")
    frames = _frames(1400)
    for f in frames[:300]:
        pipe.feed(f)
    for f in frames[300:]:
        pipe.feed(f._replace(device_time_s=f.device_time_s + 12.0))
    assert pipe.device_rate_hz == pytest.approx(FS)
    still = _pipeline(channel="gyro_y")
    for f in frames[:3]:
        still.feed(f)
    for f in frames[3:200]:
        still.feed(f._replace(device_time_s=12.0))
        assert still.device_rate_hz is None  # (the session says the first it reads, and keeps it)
    assert still.clock_stands_still
    # a device at a tenth of the session's rate is a rate, not a jump at every sample; and a
    # device at a twentieth, whose link fails for 1.6 s every 4 s, is one too (measured against
    # the session's rate, each outage was a jump, and its rate was never measured)
    slow = _pipeline(channel="gyro_y")
    for f in frames[:600]:
        slow.feed(f._replace(device_time_s=10 * f.device_time_s))
    assert slow.device_rate_hz == pytest.approx(FS / 10)
    slower = _pipeline(channel="gyro_y")
    for f in frames[:200]:
        if f.counter % 20 >= 8:  # its samples of 1.6 s of each 4 s lost
            slower.feed(f._replace(device_time_s=20 * f.device_time_s))
    assert slower.device_rate_hz == pytest.approx(FS / 20)
    # two frames stamped in a burst (1 µs apart), then an outage of 1.5 s that the counter
    # shows too: an outage, not a jump (against the burst's rate it read as one, and the
    # measurement began again)
    burst = _pipeline(channel="gyro_y")
    burst.feed(frames[0])
    burst.feed(frames[1]._replace(device_time_s=1e-6))
    burst.feed(frames[151])
    assert burst._clock_from == (0, 0.0)
    # a device at 200 Hz in a 100 Hz session, whose clock jumps 1.4 s during an outage of 20
    # counts: judged at its own rate (0.1 s for 20 counts), a jump (at the session's, 2 s, not)
    fast = _pipeline(channel="gyro_y")
    for f in frames[:400]:
        fast.feed(f._replace(device_time_s=f.counter / 200))
    after = frames[420]._replace(device_time_s=420 / 200 + 1.4)
    fast.feed(after)
    assert fast._clock_from == (420, after.device_time_s)


def test_the_frames_without_a_value_are_counted_up_to_a_moment_or_not_at_all() -> None:
    # what a stale-data stop says of them, from the ticker's thread (after the stop)
    pipe = _pipeline(channel="gyro_y")
    frames = _frames(700)
    for f in frames[:200]:
        pipe.feed(f)
    nan = (math.nan,) * 6
    for f in frames[200:350]:
        pipe.feed(f._replace(values=nan))
    assert pipe.frames_without_value_until(frames[299].host_time_s) == 100
    assert pipe.frames_without_value_until(frames[199].host_time_s) == 0
    # more than the 2 s kept: the oldest dropped, so not said rather than said short
    for f in frames[350:450]:
        pipe.feed(f._replace(values=nan))
    assert pipe.frames_without_value_until(frames[299].host_time_s) == 0
    # a valid one since: the count of then is gone
    pipe.feed(frames[450])
    assert pipe.frames_without_value_until(frames[449].host_time_s) == 0
    # the reader's append landing mid-copy (a collection between): 0, not an exception that
    # failed the session (its ticker's error)

    class Mutated(deque):  # type: ignore[type-arg]
        def __iter__(self):  # type: ignore[no-untyped-def]
            raise RuntimeError("deque mutated during iteration")

    pipe.feed(frames[451]._replace(values=nan))
    pipe._without_value_s = Mutated(pipe._without_value_s, maxlen=200)
    assert pipe.frames_without_value_until(frames[451].host_time_s) == 0


def test_a_backlog_after_a_pause_is_no_rate() -> None:
    # a correct 100 Hz device whose link held the frames sampled over 20-23 s and gave them all
    # at 23 s (a radio link's fade): measured from the backlog's first frame, 3 s late, it read
    # 130 Hz, said and latched in the session's notes ("off by a factor of 0.769")
    pipe = _pipeline(channel="gyro_y")
    for f in _frames(6000):
        t = f.counter / FS
        pipe.feed(f._replace(host_time_s=1000.0 + (23.0 if 20.0 <= t < 23.0 else t)))
    assert pipe.host_rate_hz == pytest.approx(FS, rel=0.01)
