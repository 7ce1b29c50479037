"""The per-sample work of a live session, free of threads and ports (testable on its own).

Frames come in (device counter, device time, host receive time, values in SI); each becomes one
tracked sample: the chosen channel, or the projection on the gyroscope's principal tremor axis
(chosen from the first ``axis_seconds`` of data, which are then tracked too, so nothing is
lost), else the accelerometer's. A jump of the device counter means missing samples: the tracker
steps over them predict-only (NaN), at most ``max_gap_s`` of them, so its time stays the
device's. Points accumulate until :meth:`Pipeline.take_points` hands them to an update,
decimated to at most ``max_points`` per update.
"""

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from tremorlab.devices.frames import Frame
from tremorlab.errors import ConfigError, DeviceError
from tremorlab.recordings import Channel

if TYPE_CHECKING:  # (the server imports this module; only a session needs the numerics)
    from tremorlab.tracking.base import Estimate, Tracker

__all__ = [
    "HOST_RATE_CHECK_S",
    "HOST_RATE_TOLERANCE",
    "MISSING_WINDOW_S",
    "POINT_FIELDS",
    "RATE_CHECK_S",
    "RATE_TOLERANCE",
    "Pipeline",
    "Point",
]

TrackerFactory = Callable[[float], "Tracker"]

POINT_FIELDS = (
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
)

RATE_CHECK_S = 5.0
"""Seconds of the device's clock before its rate is measured (:attr:`Pipeline.device_rate_hz`)."""
CLOCK_JUMP_S = 1.0
"""The device's clock stepping forward by more than this between two frames, and by more than
ten times what their counters give at the rate its clock has shown so far, jumped (a firmware
fault, or a device that paused its sampling): its rate is measured afresh from there."""
RATE_TOLERANCE = 0.05
"""A device rate this far (relative) from the session's nominal one is said (a crystal clock is
within 0.01 %)."""
HOST_RATE_CHECK_S = 10.0
"""Seconds of this computer's clock before the rate the frames arrive at is measured
(:attr:`Pipeline.host_rate_hz`); a pause of more than ``HOST_PAUSE_S`` between two frames starts
it again."""
HOST_RATE_TOLERANCE = 0.2
"""The arrival rate this far (relative) from the nominal one is said. Wider than the device
clock's: the frames arrive in bursts, and a reader that fell 1 s behind in 10 s reads 10 % off."""
HOST_PAUSE_S = 0.5
HOST_ANCHOR_S = 2.0
"""For this long after the arrival-rate window (re)starts, its anchor moves to the frame that
arrived least late (a backlog's first frames come seconds after they were sampled)."""
MISSING_WINDOW_S = 1.0
"""The samples of the last this many seconds (by the sample count) make
:attr:`Pipeline.recent_missing_fraction`."""
_ANGLE_LEAK_S = 1.0  # the tremor angle is ∫ s_t dt with a 1 s leak, so voluntary drift fades


@dataclass(frozen=True, slots=True)
class Point:
    """One tracked sample (SI units of the tracked signal)."""

    t_s: float
    raw: float
    estimate: "Estimate"
    angle_rad: float
    host_time_s: float


@dataclass(slots=True)
class _Buffer:
    columns: dict[str, list[float]] = field(default_factory=lambda: {k: [] for k in POINT_FIELDS})

    def add(self, point: Point, u: float, pulse_width_us: float) -> None:
        c = self.columns
        e = point.estimate
        c["t_s"].append(point.t_s)
        c["raw"].append(point.raw if math.isfinite(point.raw) else math.nan)
        c["s_t"].append(e.s_t)
        c["s_v"].append(e.s_v)
        c["frequency_hz"].append(e.frequency_hz)
        c["tremor_power"].append(e.tremor_power)
        c["amplitude"].append(e.amplitude)
        c["angle_rad"].append(point.angle_rad)
        c["u"].append(u)
        c["pulse_width_us"].append(pulse_width_us)

    def __len__(self) -> int:
        return len(self.columns["t_s"])


class Pipeline:
    """Channel selection, gap filling, tracking and point buffering for one session.

    Parameters
    ----------
    channels : the frame protocol's channels (names, units, kinds), in value order
    fs_hz : float, Hz, the source's sampling rate
    tracker_factory : callable ``fs_hz -> Tracker``
    channel : str, optional
        Track this channel; None picks the principal tremor axis of the gyroscope (else the
        accelerometer) from the first ``axis_seconds``.
    max_gap_s : float, s
        Longest run of missing samples stepped over predict-only; a longer outage restarts
        the tracker instead (its model is no longer valid).
    max_points : int
        Most points per update (a 1 kHz source is decimated by taking every k-th point).
    """

    def __init__(
        self,
        channels: Sequence[Channel],
        fs_hz: float,
        tracker_factory: TrackerFactory,
        *,
        channel: str | None = None,
        axis_seconds: float = 2.0,
        band_hz: tuple[float, float] = (3.0, 12.0),
        max_gap_s: float = 1.0,
        max_points: int = 50,
    ) -> None:
        self.channels = tuple(channels)
        self.fs_hz = float(fs_hz)
        self.dt_s = 1.0 / self.fs_hz
        self._factory = tracker_factory
        self.tracker = tracker_factory(self.fs_hz)
        self.band_hz = band_hz
        self.max_gap = max(1, round(max_gap_s * self.fs_hz))
        self.max_points = max_points
        names = [c.name for c in self.channels]
        self._direction: np.ndarray[Any, np.dtype[np.float64]] | None = None
        self._weights: tuple[float, ...] = ()
        self._columns: list[int]
        if channel is not None:
            if channel not in names:
                # the start's input names it, not the device (the API's 422, not a device's 400)
                raise ConfigError(
                    f"the source has no channel '{channel}': it has {', '.join(names)}"
                )
            self._columns = [names.index(channel)]
            self._direction = np.ones(1)
            self._weights = (1.0,)
            self.channel_name = channel
            self.unit = self.channels[names.index(channel)].si_unit
        else:
            kind = "gyro" if any(c.kind == "gyro" for c in self.channels) else "acc"
            self._columns = [i for i, c in enumerate(self.channels) if c.kind == kind]
            if not self._columns:
                raise DeviceError("the source has neither a gyroscope nor an accelerometer")
            self.channel_name = f"{kind}_principal"
            self.unit = self.channels[self._columns[0]].si_unit
        self._axis_n = max(int(axis_seconds * self.fs_hz), 16)
        # the axis is chosen in the sample path: its numerics (scipy.signal) are imported here,
        # before the first sample, not by every process that imports this module (the server)
        from tremorlab.signals import principal_axis

        self._principal_axis = principal_axis
        self._pending: list[Frame] = []
        self._first_counter: int | None = None
        self._last_counter: int | None = None  # of the last frame tracked
        self._rebase = 0  # added to a device's counter after it restarted (went backwards)
        # (counter rebased, device time s) of the last frame fed, and of the first since the
        # device (re)started: its own clock against its counter, the rate it really sends at
        self._clock_last: tuple[int, float] | None = None
        self._clock_from: tuple[int, float] | None = None
        self._still_from: int | None = None  # counter since which the device's clock stands
        # the rate by this computer's clock (a device whose counter and clock agree with each
        # other, not with time): (host time s of the first frame since a restart or a pause,
        # the anchor, the last), each frame as (counter rebased, host time s). One tuple, so
        # that the status's thread never reads an anchor and a last from two windows
        self._host: tuple[float, tuple[int, float], tuple[int, float]] | None = None
        self._angle = 0.0
        self._tracking = self._direction is not None
        # host time (s) of the newest sample with a value (not missing: a gap, or a frame
        # whose values are not numbers or beyond the sensor's range)
        self.last_valid_host_s = math.nan
        # host times of the frames (not gaps) tracked since the newest sample with a value
        # that had none (the last 2 s of them)
        self._without_value_s: deque[float] = deque(maxlen=max(16, int(2 * fs_hz)))
        self.samples = 0  # tracked samples, missing ones included
        self.missing = 0
        # of the last MISSING_WINDOW_S of samples: 1 for each with a value, 0 for each missing
        self._recent_n = max(round(MISSING_WINDOW_S * self.fs_hz), 1)
        self._recent: deque[int] = deque(maxlen=self._recent_n)
        # (valid, samples) of the window, one tuple assigned once per sample: another thread
        # (the status, an enable) never reads a count of one window over the length of another
        self._recent_stats = (0, 0)
        self.restarts = 0
        self.last: Point | None = None
        self._buffer = _Buffer()

    # -- state ----------------------------------------------------------------------------------
    @property
    def ready(self) -> bool:
        """True once the tracked signal is decided (the principal axis is known) and the frames
        that decided it are tracked."""
        return self._tracking

    @property
    def recent_missing_fraction(self) -> float:
        """The share of the samples of the last ``MISSING_WINDOW_S`` that were missing (a gap,
        or a frame without a valid value), 0 to 1; 0 before the first tracked sample. A restart
        of the tracker (a long outage, a device restart) counts as a whole window missing. A
        sensor that fails intermittently keeps a valid sample coming within every 150 ms, so
        the safety layer's stale-data stop never acts on it, while the tracker's estimates rest
        on a fraction of the data: the live session stops stimulation on this."""
        valid, n = self._recent_stats
        return 0.0 if n == 0 else 1.0 - valid / n

    @property
    def direction(self) -> list[float] | None:
        return None if self._direction is None else [float(v) for v in self._direction]

    @property
    def device_rate_hz(self) -> float | None:
        """The rate the device's own clock gives, Hz: samples counted per second of its clock
        over at least ``RATE_CHECK_S`` since the first frame (or its restart). None before
        that, and for a clock that does not advance. A session trusts its nominal rate; this
        says when the device sends at another (200 Hz to a session started at 100 Hz halves
        every frequency and doubles every time)."""
        if self._clock_from is None or self._clock_last is None or self.clock_stands_still:
            return None
        (c0, t0), (c1, t1) = self._clock_from, self._clock_last
        if self._still_from is not None:  # it stands still for now: measured up to the stop
            c1 = self._still_from  # (before, the rate rose over the first second: 110 Hz)
        span = t1 - t0
        if not span >= RATE_CHECK_S:  # NaN too
            return None
        return (c1 - c0) / span

    @property
    def clock_stands_still(self) -> bool:
        """The device's clock has given the same time for a second's worth of its counter (a
        firmware fault): its rate cannot be measured. Before, the rate read from a clock that
        stopped rose without end (106, then 237 Hz for a 100 Hz device)."""
        if self._still_from is None or self._clock_last is None:
            return False
        return self._clock_last[0] - self._still_from >= max(self.fs_hz, 16.0)

    @property
    def host_rate_hz(self) -> float | None:
        """The rate the device's counter advances at by this computer's clock, Hz, over at least
        ``HOST_RATE_CHECK_S`` since the first frame (or a restart, or a pause of more than
        ``HOST_PAUSE_S``). None before. It finds what the device's own clock cannot: a
        device whose counter and clock agree with each other but not with time (a board that
        sends 400 frames a second stamped for 100 Hz; a WitMotion, whose time is its counter
        over the rate it was told)."""
        host = self._host
        if host is None:
            return None
        _, (c0, h0), (c1, h1) = host
        span = h1 - h0
        if not span >= HOST_RATE_CHECK_S:
            return None
        return (c1 - c0) / span

    @property
    def newest_t_s(self) -> float:
        """The newest frame's time from the session's first frame, s (0 before any): also
        while the principal axis is being chosen, when no point has been made yet."""
        if self._clock_last is None or self._first_counter is None:
            return 0.0
        return (self._clock_last[0] - self._first_counter) * self.dt_s

    def _arrival(
        self,
        host: tuple[float, tuple[int, float], tuple[int, float]] | None,
        now: tuple[int, float],
    ) -> tuple[float, tuple[int, float], tuple[int, float]]:
        """The arrival-rate window after the frame ``now`` (counter, host time s)."""
        if host is None or not now[1] - host[2][1] <= HOST_PAUSE_S:
            return (now[1], now, now)
        started_s, anchor, _ = host
        # for HOST_ANCHOR_S after the window (re)starts, the anchor is the frame that arrived
        # least late: after a pause the first frames may be a backlog, sampled seconds before
        # they came (a radio link's fade; a stalled host), and a correct 100 Hz device read
        # 130 Hz from them
        if now[1] - started_s <= HOST_ANCHOR_S and (
            now[1] - now[0] * self.dt_s < anchor[1] - anchor[0] * self.dt_s
        ):
            anchor = now
        return (started_s, anchor, now)

    def time_of(self, frame: Frame) -> float:
        """A frame's time from the session's first frame, s (device counter / rate)."""
        first = self._first_counter if self._first_counter is not None else frame.counter
        return (frame.counter - first) * self.dt_s

    # -- processing ------------------------------------------------------------------------------
    def feed(self, frame: Frame) -> list[Point]:
        """Process one frame; returns the points it produced (more than one after a gap or
        when the principal axis has just been chosen, none while it is being chosen).

        A counter that goes backwards (the device restarted, as an Arduino does when its port
        is opened again) continues the session's time at the next sample, as the recording's
        reader appends it, and restarts the tracker (how long the device was away is unknown);
        a repeated counter is dropped."""
        last = self._clock_last
        if last is not None and frame.counter + self._rebase < last[0]:
            self._rebase = last[0] + 1 - frame.counter
            self._restart_tracker()
            self._clock_from = None  # its clock restarted too
            self._still_from = None
            self._host = None
        if self._rebase:
            frame = frame._replace(counter=frame.counter + self._rebase)
        prev = self._clock_last
        if prev is not None and self._jumped(frame, prev):
            # before, the jump counted as time in which it sent nothing
            self._clock_from, self._still_from = None, None
        elif prev is not None and not frame.device_time_s > prev[1]:
            if frame.device_time_s < prev[1]:  # its clock went back, its counter on: afresh
                self._clock_from, self._still_from = None, None
            elif self._still_from is None:
                self._still_from = prev[0]
        elif self._still_from is not None:  # its clock runs again: the pause is no rate
            if self.clock_stands_still:
                self._clock_from = None
            self._still_from = None
        self._clock_last = (frame.counter, frame.device_time_s)  # (not below the last: rebased)
        if self._clock_from is None:
            self._clock_from = self._clock_last
        self._host = self._arrival(self._host, (frame.counter, frame.host_time_s))
        if self._first_counter is None:
            self._first_counter = frame.counter
        if self._direction is None:
            self._pending.append(frame)
            if len(self._pending) < self._axis_n:
                return []
            block = np.array([[f.values[i] for i in self._columns] for f in self._pending])
            block = block[np.isfinite(block).all(axis=1)]
            if block.shape[0] >= 16 and block.shape[1] >= 2:
                try:
                    self._direction = self._principal_axis(
                        block, self.fs_hz, self.band_hz
                    ).direction
                except Exception:  # too little data for the filter: take the first axis
                    self._direction = np.eye(block.shape[1])[0]
            else:
                self._direction = np.eye(len(self._columns))[0]
            self._weights = tuple(float(v) for v in self._direction)
            pending, self._pending = self._pending, []
            out: list[Point] = []
            for f in pending:
                out.extend(self._track(f))
            self._tracking = True  # (after: a newest valid sample is known when it says so)
            return out
        return self._track(frame)

    def _track(self, frame: Frame) -> list[Point]:
        out: list[Point] = []
        if self._last_counter is not None:
            gap = frame.counter - self._last_counter - 1
            if gap > self.max_gap:
                self._restart_tracker()  # a long outage: start afresh
                self.missing += gap
                self.samples += gap
            elif gap > 0:
                for k in range(gap):
                    t = (self._last_counter + 1 + k - (self._first_counter or 0)) * self.dt_s
                    out.append(self._step(math.nan, t, frame.host_time_s))
                    self.missing += 1
            elif gap < 0:
                return []  # a repeated or late frame: already covered
        self._last_counter = frame.counter
        if self._direction is None:  # feed() sets it before any frame is tracked
            return out
        values = [frame.values[i] for i in self._columns]
        # a plain-Python dot product: for 3 values it is cheaper than a NumPy call
        try:
            raw = math.fsum(d * v for d, v in zip(self._weights, values, strict=True))
        except (ValueError, OverflowError):  # fsum raises on inf − inf and on an overflow
            raw = math.nan
        if not math.isfinite(raw):
            raw = math.nan
            self._without_value_s.append(frame.host_time_s)
        else:
            self._without_value_s.clear()
        out.append(self._step(raw, self.time_of(frame), frame.host_time_s))
        return out

    def _step(self, raw: float, t_s: float, host_time_s: float) -> Point:
        est = self.tracker.step(raw)
        if self.unit == "rad/s":
            # tremor angle: dθ/dt = s_t − θ/τ (leaky integral of the tremor's rate)
            self._angle += (est.s_t - self._angle / _ANGLE_LEAK_S) * self.dt_s
            angle = self._angle
        elif self.unit == "rad":  # an angle channel (WitMotion's roll, pitch, yaw): s_t is it
            angle = est.s_t
        else:  # an acceleration's integral is a velocity, not an angle
            angle = math.nan
        self.samples += 1
        valid = math.isfinite(raw)
        recent, (valid_n, _) = self._recent, self._recent_stats
        if len(recent) == self._recent_n:
            valid_n -= recent[0]
        recent.append(int(valid))
        self._recent_stats = (valid_n + valid, len(recent))
        if valid:
            self.last_valid_host_s = host_time_s
        point = Point(t_s, raw, est, angle, host_time_s)
        self.last = point
        return point

    # -- updates ---------------------------------------------------------------------------------
    def add_point(self, point: Point, *, u: float = 0.0, pulse_width_us: float = 0.0) -> None:
        """Queue a processed point (with the stimulation in force) for the next update."""
        self._buffer.add(point, u, pulse_width_us)

    def take_points(self) -> dict[str, list[float | None]]:
        """The points since the last call, decimated to at most ``max_points``, JSON-safe."""
        buf, self._buffer = self._buffer, _Buffer()
        n = len(buf)
        step = max(1, math.ceil(n / self.max_points)) if n else 1
        out: dict[str, list[float | None]] = {}
        for key, values in buf.columns.items():
            picked = values[step - 1 :: step] if step > 1 else values
            out[key] = [v if math.isfinite(v) else None for v in picked]
        return out

    def frames_without_value_until(self, host_time_s: float, *, after_s: float = -math.inf) -> int:
        """How many frames without a value had come by ``host_time_s`` since the newest valid
        sample (and, of those, read after ``after_s``); 0 when that is no longer known: a valid
        one has come since ``host_time_s``, or more than the 2 s kept have come. Safe from
        another thread (the reader clears the frames before it moves ``last_valid_host_s``:
        read before and after, a valid sample landing between the two reads is seen)."""
        newest_valid = self.last_valid_host_s
        try:
            came = tuple(self._without_value_s)
        except RuntimeError:  # the reader's append landed mid-copy (a collection between)
            return 0
        if len(came) == self._without_value_s.maxlen:
            return 0  # (the oldest may have been dropped: not said rather than said short)
        # (the same float object read again unless the reader assigned a new one: NaN too)
        landed = self.last_valid_host_s is not newest_valid
        if landed or newest_valid > host_time_s:
            return 0  # (a valid sample landed meanwhile, or after the moment asked about)
        return sum(1 for t in came if after_s < t <= host_time_s)

    def _jumped(self, frame: Frame, prev: tuple[int, float]) -> bool:
        """The device's clock stepped forward by more than ``CLOCK_JUMP_S`` and by more than ten
        times what the counters give at the rate its clock has shown since the measurement
        began (the session's rate before it has shown one: a device truly slower than that is
        not jumping at each outage)."""
        step_s = frame.device_time_s - prev[1]
        if not step_s > CLOCK_JUMP_S:  # NaN too
            return False
        c0, t0 = self._clock_from if self._clock_from is not None else prev
        counted, span_s = prev[0] - c0, prev[1] - t0
        # (the session's rate over fewer than 4 counts: two frames stamped in a burst read a
        # rate far above it, and an ordinary outage had read as a jump)
        per_count_s = span_s / counted if counted >= 4 and span_s > 0 else self.dt_s
        return step_s > 10 * (frame.counter - prev[0]) * per_count_s

    def _restart_tracker(self) -> None:
        """A fresh tracker after an outage or a device restart; its estimates rest on nothing
        yet, so the last second counts as missing (:attr:`recent_missing_fraction`)."""
        self.tracker = self._factory(self.fs_hz)
        self.restarts += 1
        self._recent.extend((0,) * self._recent_n)
        self._recent_stats = (0, self._recent_n)
