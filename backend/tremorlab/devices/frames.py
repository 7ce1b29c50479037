"""Frames, parser counters and the interface every IMU frame protocol implements.

A protocol is a pure bytes-in, frames-out parser (no threads, no ports, after pyserial's
``serial.threaded`` split of protocol and transport): :meth:`FrameProtocol.feed` takes whatever
bytes arrived and returns the complete, valid frames among them, keeping a partial frame for the
next call. It resynchronises after garbage and counts what it rejected in :class:`ParserStats`.
:meth:`FrameProtocol.encode` is the inverse, used by the virtual patient and the tests.

Every frame carries the device's counter, the device's clock (s) and the host's monotonic
receive time (s, ``time.monotonic()``), and its values in SI units (m/s², rad/s, rad), in the
order of the protocol's fixed channel list :attr:`FrameProtocol.channels`.
"""

import math
import time
from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass
from typing import ClassVar, NamedTuple

import numpy as np
import numpy.typing as npt

from tremorlab.recordings.model import Channel
from tremorlab.recordings.units import SENSOR_LIMITS_SI, ChannelKind

__all__ = [
    "IMU6_CHANNELS",
    "IMU_FULL_SCALE_SI",
    "LATE_CLOCK_S",
    "LATE_FRAMES",
    "Frame",
    "FrameProtocol",
    "ParserStats",
    "SequenceTracker",
    "TimeUnwrapper",
    "arrival_rate_hz",
]


class Frame(NamedTuple):
    """One sample from a device.

    Attributes
    ----------
    counter : int
        The device's sample counter, unwrapped past its modulus (a 32-bit counter keeps counting
        after 2**32). Restarts at the device's value after a device reset.
    device_time_s : float, s
        The device's clock, unwrapped (microsecond counters wrap every 2**32 µs).
    host_time_s : float, s
        ``time.monotonic()`` on the host when the bytes completing the frame were read.
    values : tuple of float
        One value per channel of the protocol, in SI units (m/s², rad/s, rad).
    """

    counter: int
    device_time_s: float
    host_time_s: float
    values: tuple[float, ...]


@dataclass(slots=True)
class ParserStats:
    """What a parser saw.

    For ``csv`` and ``tlb`` every byte fed is in a good frame, discarded, ignored (a late
    frame's too) or pending;
    WitMotion accounts by packet (a valid packet of a cycle that is later dropped is neither).

    Attributes
    ----------
    bytes_in : int
        Bytes fed so far.
    frames_good : int
        Frames that passed every check and were returned.
    checksum_failures : int
        Candidate frames (sync and length plausible) whose checksum or CRC did not match.
    bad_lengths : int
        Candidates refused for their length or version field (binary), or their number of
        fields (CSV).
    malformed : int
        Candidates with a valid checksum but content that cannot be decoded (CSV: a field that
        is not a number; WitMotion: a time packet with an impossible date).
    resyncs : int
        Times the parser lost frame alignment and had to skip bytes to find the next frame: one
        per run of discarded bytes between good frames.
    bytes_discarded : int
        Bytes skipped while resynchronising or inside rejected frames.
    ignored : int
        Valid units that carry no sample (CSV comment and blank lines, WitMotion packet types
        other than time, acceleration, angular rate and angle).
    bytes_ignored : int
        Bytes of those units.
    incomplete : int
        WitMotion only: sample cycles closed with one of their three packets missing.
    late_frames : int
        Frames at most ``LATE_FRAMES`` behind the newest (swapped in the device's buffer):
        dropped, their slot a missing sample; their bytes count in ``bytes_ignored``.
    sequence_gaps : int
        Times the device counter jumped forward by more than one.
    frames_missing : int
        Counter values skipped over all gaps (the frames lost).
    counter_resets : int
        Times the counter went backwards or repeated (the device restarted).
    out_of_range : int
        Values beyond what a wrist IMU reads (:data:`IMU_FULL_SCALE_SI`) in frames that passed
        every other check (a sensor fault, a firmware bug): each is passed on as NaN, a missing
        value, and the frame is kept.
    """

    bytes_in: int = 0
    frames_good: int = 0
    checksum_failures: int = 0
    bad_lengths: int = 0
    malformed: int = 0
    resyncs: int = 0
    bytes_discarded: int = 0
    ignored: int = 0
    bytes_ignored: int = 0
    incomplete: int = 0
    sequence_gaps: int = 0
    frames_missing: int = 0
    counter_resets: int = 0
    out_of_range: int = 0
    late_frames: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


LATE_FRAMES = 8
"""A frame whose counter is at most this far behind the newest is late (a board's buffer sent
two frames swapped), not a device restart: it is dropped, its slot a missing sample. Before, one
swapped pair restarted the tracker, counted a restart and two missing samples, and paused the
FES controller for about 1.5 s. A restart sets the counter back further (to 0), except one
within 8 frames of the device's previous start: its first frames are then dropped as late
until the counter passes the last one (at most 8), without a tracker restart."""
LATE_CLOCK_S = 1.0
"""A device clock that goes back by less than this is a late frame's (see ``LATE_FRAMES``)."""


class SequenceTracker:
    """Unwraps a device counter and counts gaps and resets.

    With ``modulus`` (2**32 for a ``u32`` counter), a step ``d = (raw - last) mod modulus`` of 1
    is normal, ``1 < d < modulus / 2`` is a gap of ``d - 1`` frames, anything else (0, or a step
    backwards) is a device restart. Without a modulus the counter is an unbounded integer.
    """

    def __init__(self, modulus: int | None = None) -> None:
        self.modulus = modulus
        self._last_raw: int | None = None
        self._last: int = 0

    def update(self, raw: int, stats: ParserStats) -> int:
        """The unwrapped counter for ``raw``; updates the gap and reset counters in ``stats``."""
        if self._last_raw is None:
            self._last_raw, self._last = raw, raw
            return raw
        if self.modulus is None:
            d = raw - self._last_raw
            backwards = d <= 0
        else:
            d = (raw - self._last_raw) % self.modulus
            backwards = d == 0 or d >= self.modulus // 2
        self._last_raw = raw
        if backwards:
            stats.counter_resets += 1
            self._last = raw
            return raw
        if d > 1:
            stats.sequence_gaps += 1
            stats.frames_missing += d - 1
        self._last += d
        return self._last

    @property
    def last_raw(self) -> int | None:
        """The last raw counter taken (None before the first)."""
        return self._last_raw

    def behind(self, raw: int) -> int:
        """How many counts ``raw`` is behind the last counter (0: not behind, or the first)."""
        if self._last_raw is None:
            return 0
        if self.modulus is None:
            return max(0, self._last_raw - raw)
        back = (self._last_raw - raw) % self.modulus
        return back if back < self.modulus // 2 else 0

    def update_many(self, raw: npt.NDArray[np.int64], stats: ParserStats) -> list[int]:
        """:meth:`update` for many counters; vectorised when they simply count up by one."""
        if self.modulus is not None and self._last_raw is not None and raw.size:
            steps = np.diff(raw, prepend=self._last_raw) % self.modulus
            if bool((steps == 1).all()):
                first = self._last + 1
                self._last_raw, self._last = int(raw[-1]), self._last + int(raw.size)
                return list(range(first, self._last + 1))
        return [self.update(int(r), stats) for r in raw]


class TimeUnwrapper:
    """Unwraps a device clock that counts ``ticks`` modulo ``modulus`` into seconds.

    A forward step of less than half the modulus is time passing; a larger one is the clock going
    backwards (a device restart), after which the raw value is taken as is.
    """

    def __init__(self, *, tick_s: float = 1e-6, modulus: int = 2**32) -> None:
        self.tick_s = tick_s
        self.modulus = modulus
        self._last_raw: int | None = None
        self._ticks = 0

    def update(self, raw: int) -> float:
        """Seconds on the unwrapped device clock for the raw tick count ``raw``."""
        if self._last_raw is None:
            self._ticks = raw
        else:
            d = (raw - self._last_raw) % self.modulus
            self._ticks = self._ticks + d if d < self.modulus // 2 else raw
        self._last_raw = raw
        return self._ticks * self.tick_s

    def step_s(self, raw: int) -> float:
        """Seconds from the last raw value to ``raw`` as :meth:`update` would read them (a step
        back is negative; a restart's is too), without taking it (0 for the first)."""
        if self._last_raw is None:
            return 0.0
        d = (raw - self._last_raw) % self.modulus
        return (d if d < self.modulus // 2 else d - self.modulus) * self.tick_s

    def update_many(self, raw: npt.NDArray[np.int64]) -> list[float]:
        """:meth:`update` for many raw values; vectorised when no step goes backwards."""
        if self._last_raw is not None and raw.size:
            steps = np.diff(raw, prepend=self._last_raw) % self.modulus
            if bool((steps < self.modulus // 2).all()):
                ticks = self._ticks + np.cumsum(steps)
                self._last_raw, self._ticks = int(raw[-1]), int(ticks[-1])
                return (ticks * self.tick_s).tolist()  # type: ignore[no-any-return]
        return [self.update(int(r)) for r in raw]


def arrival_rate_hz(frames: list[Frame]) -> float:
    """The rate ``frames`` were sampled at by the host clock, Hz, from the frames that arrived
    least late: arrival is sampling plus a delay that is never negative, so the line under
    the arrivals, not through the first and last, is the sampling's. The least-late frame of
    the first and of the last quarter, found at the rate the previous pair gives (four
    rounds). The first and last alone read a correct 200 Hz WitMotion as 212 Hz on a loaded
    machine (its first frame late), and as 245 Hz after a 0.1 s backlog.

    Raises
    ------
    ValueError
        Fewer than 2 frames, or frames whose counter or host time does not advance.
    """
    c = np.array([f.counter for f in frames], dtype=np.float64)
    h = np.array([f.host_time_s for f in frames], dtype=np.float64)
    if c.size < 2 or not (c[-1] > c[0] and h[-1] > h[0]):
        raise ValueError("the frames' counter or host time does not advance")
    rate = (c[-1] - c[0]) / (h[-1] - h[0])
    quarter = max(1, c.size // 4)
    for _ in range(4):
        late = h - c / rate
        i = int(np.argmin(late[:quarter]))
        j = c.size - quarter + int(np.argmin(late[-quarter:]))
        if not (c[j] > c[i] and h[j] > h[i]):
            break
        rate = (c[j] - c[i]) / (h[j] - h[i])
    return float(rate)


IMU_FULL_SCALE_SI: dict[ChannelKind, float] = {
    "acc": 400.0,  # m/s², about 41 g: the widest wrist IMUs read ±32 g (314 m/s²)
    "gyro": 80.0,  # rad/s, about 4600 deg/s: the widest read ±4000 deg/s (70 rad/s)
    "angle": 7.0,  # rad, about 400 deg: an orientation sensor's angles lie within ±180 deg
}
"""The largest magnitude, in SI, a live IMU's own channel of each kind can carry; a board's extra
columns (an EMG, a force, a goniometer) are bounded by
:data:`~tremorlab.recordings.units.SENSOR_LIMITS_SI`, and a channel in raw counts (``a.u.``) only
near overflow. A value beyond it is no measurement: one
``tlb`` frame with a valid CRC and a gyroscope value of 3.4e38 (float32's largest) drove the
EKF's tremor power to 1e71 for more than two minutes, and the FES controller stimulated on it
with the safety layer armed. Such a value is passed on as NaN: a missing value, which the
tracker only predicts over, and which stops stimulation when no valid sample comes for 150 ms."""


def _limits(channels: tuple[Channel, ...], imu: int | None) -> tuple[float, ...]:
    """Each channel's range: the IMU's full scale for its first ``imu`` (its own axes), any
    sensor's for the rest (a board's extra columns), as its unit allows
    (:meth:`Channel.range_limit_si`: raw counts are bounded only near overflow)."""
    return tuple(
        c.range_limit_si(IMU_FULL_SCALE_SI if imu is None or i < imu else SENSOR_LIMITS_SI)
        for i, c in enumerate(channels)
    )


IMU6_CHANNELS: tuple[Channel, ...] = (
    Channel("acc_x", "m/s²", "acc"),
    Channel("acc_y", "m/s²", "acc"),
    Channel("acc_z", "m/s²", "acc"),
    Channel("gyro_x", "rad/s", "gyro"),
    Channel("gyro_y", "rad/s", "gyro"),
    Channel("gyro_z", "rad/s", "gyro"),
)


class FrameProtocol(ABC):
    """A byte-stream frame protocol: :meth:`feed` parses, :meth:`encode` builds.

    Attributes
    ----------
    name : str
        The protocol's name on the command line (``csv``, ``tlb``, ``witmotion``).
    channels : tuple of Channel
        The fixed channel list; :attr:`Frame.values` follow it, in SI units. A channel's
        ``unit`` is the unit the device sends (kept for display and export).
    stats : ParserStats
    """

    name: ClassVar[str]
    channels: tuple[Channel, ...]
    imu_channels: int | None = None
    """How many of :attr:`channels`, from the first, are the IMU's own axes (bounded by its
    full scale, ``IMU_FULL_SCALE_SI``); the rest are a board's extra columns. None: all."""

    def __init__(self) -> None:
        self.stats = ParserStats()
        self._buf = bytearray()
        self._synced = True
        self._bounds: tuple[tuple[Channel, ...], tuple[float, ...], float] | None = None

    @property
    def channel_names(self) -> list[str]:
        return [c.name for c in self.channels]

    @property
    def pending_bytes(self) -> int:
        """Bytes held back as the start of a frame not yet complete."""
        return len(self._buf)

    def feed(self, data: bytes, host_time_s: float | None = None) -> list[Frame]:
        """Parse ``data`` (any split of the stream); return the complete valid frames in it.

        Parameters
        ----------
        data : bytes
        host_time_s : float, s, optional
            Receive time stamped on the frames; default ``time.monotonic()`` now.
        """
        now = time.monotonic() if host_time_s is None else host_time_s
        self.stats.bytes_in += len(data)
        self._buf += data
        return self._parse(now)

    @property
    def full_scale_si(self) -> tuple[float, ...]:
        """The largest magnitude each channel can carry (:data:`IMU_FULL_SCALE_SI`)."""
        return self._range()[0]

    def _range(self) -> tuple[tuple[float, ...], float]:
        """Each channel's limit and the smallest of them, for :attr:`channels` as they are."""
        if self._bounds is None or self._bounds[0] is not self.channels:
            limits = _limits(self.channels, self.imu_channels)
            self._bounds = (self.channels, limits, min(limits, default=math.inf))
        return self._bounds[1], self._bounds[2]

    def _in_range(self, values: tuple[float, ...]) -> tuple[float, ...]:
        """``values`` with each one beyond its channel's full scale made NaN (counted in
        ``out_of_range``): a parser whose fields can carry such values calls it on every
        frame (``tlb``'s float32, ``csv``'s text; WitMotion's int16 fields cannot)."""
        limits, lowest = self._range()
        if values and -lowest <= min(values) and max(values) <= lowest:
            # the common case, at C speed (a NaN first makes max and min NaN, and this False;
            # a NaN elsewhere is skipped over by both, and left as it is)
            return values
        if not any(abs(v) > lim for v, lim in zip(values, limits, strict=True)):
            return values  # (abs(NaN) > limit is False: a NaN stays as it is, uncounted)
        beyond = [abs(v) > lim for v, lim in zip(values, limits, strict=True)]
        self.stats.out_of_range += sum(beyond)
        return tuple(math.nan if b else v for v, b in zip(values, beyond, strict=True))

    def _late(
        self, seq: SequenceTracker, counter: int, clock: TimeUnwrapper, ticks: int, nbytes: int
    ) -> bool:
        """True (and counted, its ``nbytes`` as ignored) for a late frame: its counter at most
        ``LATE_FRAMES`` behind the last and its clock behind by less than ``LATE_CLOCK_S`` (a
        restart sets both back further). The caller drops it, and neither tracker takes it:
        before, one swapped pair was a device restart."""
        if not 0 < seq.behind(counter) <= LATE_FRAMES:
            return False
        if not -LATE_CLOCK_S < clock.step_s(ticks) <= 0.0:
            return False
        self.stats.late_frames += 1
        self.stats.bytes_ignored += nbytes
        return True

    def reset(self) -> None:
        """Drop a partial frame (after a reconnect); counters and the sequence state stay."""
        if self._buf:
            self._discard(len(self._buf))
            self._buf.clear()

    @abstractmethod
    def _parse(self, host_time_s: float) -> list[Frame]:
        """Consume ``self._buf`` as far as possible."""

    @abstractmethod
    def encode(self, frame: Frame) -> bytes:
        """The bytes a device sends for ``frame`` (values in SI, :attr:`channels` order)."""

    def _discard(self, n: int) -> None:
        """Count ``n`` skipped bytes; a run of them after a good frame is one resync."""
        if n <= 0:
            return
        self.stats.bytes_discarded += n
        if self._synced:
            self.stats.resyncs += 1
            self._synced = False
