"""The in-memory recording: samples in SI, a sampling rate, named channels with units and kinds."""

import math
import re
import unicodedata
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np
import numpy.typing as npt

from tremorlab.errors import RecordingError, excerpt
from tremorlab.recordings.units import (
    CHANNEL_KINDS,
    SENSOR_LIMITS_SI,
    ChannelKind,
    UnitSpec,
    lookup_unit,
)

# a channel's axis letter at the end of its name (acc_x, accelerometer_x, gyroZ, wrist-y)
_AXIS_LETTER = re.compile(r"^(.+?)[_\-. ]?[xyzXYZ]$")

__all__ = [
    "MAX_CHANNELS",
    "MAX_CHANNEL_NAME_CHARS",
    "MAX_FS_HZ",
    "MIN_FS_HZ",
    "TIME_OFFSET_KEY",
    "Channel",
    "FloatArray",
    "Recording",
    "SIOverflowError",
    "infer_kind",
    "span_text",
]

FloatArray = npt.NDArray[np.float64]

MAX_FS_HZ = 1e6
"""Highest sampling rate of a recording, Hz (the native header's and the API's bound too)."""

TIME_OFFSET_KEY = "time_offset_s"
"""Metadata: the time, s, a file's own time column gives its first sample where that is not 0
(a recording's times count from its first sample)."""

MIN_FS_HZ = 1e-3
"""Lowest sampling rate of a recording, Hz: a rate such as 1e-308 Hz made a duration of inf
(stored, then exported as times of inf). Low, as every reader checks it, those of stored
recordings too (a slow side recording stored before the bound reads as it did)."""

MAX_CHANNELS = 1024
"""Most channels of a recording (a high-density EMG grid has a few hundred): a CSV header of
100,000 columns kept a server thread busy for 80 s."""

MAX_CHANNEL_NAME_CHARS = 1024
"""Longest channel name: six names of 100,000 characters made every listing 600 kB larger
(high, as every reader checks it, those of stored recordings too)."""

_KIND_HINTS: tuple[tuple[ChannelKind, tuple[str, ...]], ...] = (
    ("gyro", ("gyro", "rotation", "angular_rate", "angvel", "rate_")),
    ("acc", ("acc", "acceleration")),
    ("emg", ("emg",)),
    ("angle", ("angle", "theta", "goniometer")),
)


_KIND_NAMES: dict[ChannelKind, str] = {
    "acc": "accelerometer",
    "gyro": "gyroscope",
    "emg": "EMG amplifier",
    "angle": "angle sensor",
    "other": "sensor",
}


def infer_kind(name: str, unit: UnitSpec) -> ChannelKind:
    """The kind of a channel: from its unit where the unit says, else from hints in its name."""
    if unit.kind is not None:
        return unit.kind
    lowered = name.lower()
    for kind, hints in _KIND_HINTS:
        if any(h in lowered for h in hints):
            return kind
    return "other"


@dataclass(frozen=True, slots=True)
class Channel:
    """One recorded channel.

    Attributes
    ----------
    name : str
        Unique within a recording (``acc_x``, ``gyro_z``, ``emg_ecr``).
    unit : str
        The unit of the source file, canonical spelling (``g``, ``deg/s``, ``mV``); kept for
        display and export. Samples in a :class:`Recording` are in :attr:`si_unit`.
    kind : {"acc", "gyro", "emg", "angle", "other"}
    """

    name: str
    unit: str
    kind: ChannelKind

    def __post_init__(self) -> None:
        if not self.name or not self.name.strip():
            raise RecordingError("a channel needs a non-empty name")
        if len(self.name) > MAX_CHANNEL_NAME_CHARS:
            raise RecordingError(
                f"channel '{excerpt(self.name)}' has a name of {len(self.name)} characters: at "
                f"most {MAX_CHANNEL_NAME_CHARS}"
            )
        if any(unicodedata.category(ch) == "Cc" for ch in self.name):
            # a NUL or another control character: PostgreSQL cannot store a NUL in text (the
            # upload failed with a 500 there, and was taken on SQLite)
            shown = excerpt(self.name.encode("unicode_escape").decode("ascii"))
            raise RecordingError(f"channel '{shown}' has a control character in its name")
        if self.kind not in CHANNEL_KINDS:
            raise RecordingError(
                f"channel '{excerpt(self.name)}' has kind '{excerpt(str(self.kind))}': expected "
                f"one of {', '.join(CHANNEL_KINDS)}"
            )
        lookup_unit(self.unit)  # refuses unknown units early

    @classmethod
    def parse(cls, name: str, unit: str, kind: ChannelKind | None = None) -> "Channel":
        """A channel from a name and a unit as written in a file (aliases allowed)."""
        spec = lookup_unit(unit)
        return cls(name=name, unit=spec.symbol, kind=kind or infer_kind(name, spec))

    @property
    def unit_spec(self) -> UnitSpec:
        return lookup_unit(self.unit)

    def range_limit_si(self, limits: Mapping[ChannelKind, float] = SENSOR_LIMITS_SI) -> float:
        """The largest magnitude this channel can hold (its kind's in ``limits``), where its
        unit makes its values SI of that kind; otherwise (a unit such as ``a.u.`` or ``1``,
        the kind guessed from the name: an ADC's raw counts) ``SENSOR_LIMITS_SI["other"]``."""
        if self.unit_spec.kind == self.kind:
            return limits.get(self.kind, SENSOR_LIMITS_SI[self.kind])
        return SENSOR_LIMITS_SI["other"]

    @property
    def si_unit(self) -> str:
        return self.unit_spec.si_unit

    @property
    def to_si(self) -> float:
        """Factor from the file's unit to SI: ``si = value * to_si``."""
        return self.unit_spec.to_si

    def to_dict(self) -> dict[str, str]:
        return {"name": self.name, "unit": self.unit, "si_unit": self.si_unit, "kind": self.kind}


class SIOverflowError(RecordingError):
    """A finite sample too large for float64 once in SI (1e308 g is inf in m/s²); a reader with
    line numbers says where in its own terms (:attr:`sample` from 0)."""

    def __init__(self, channel: Channel, sample: int, value: float, count: int, fs_hz: float):
        self.channel, self.sample, self.value, self.count = channel, sample, value, count
        self._fs_hz = fs_hz
        self.what = (
            f"{value:g} {channel.unit} in {channel.name}, too large to convert to "
            f"{channel.si_unit}" + (f" ({count} such samples)" if count > 1 else "")
        )
        super().__init__(f"sample {sample} ({sample / fs_hz:.3f} s) holds {self.what}")

    def __reduce__(self) -> tuple[Any, ...]:  # back from a report worker process intact
        return (type(self), (self.channel, self.sample, self.value, self.count, self._fs_hz))


def utc_text(instant: datetime) -> str:
    """An instant as ISO 8601 in UTC with ``Z`` (one without a zone taken as UTC, as EDF's and
    the store's are): docs/api.md promises UTC; before, an EDF's start had no zone (read as local
    time by JavaScript's Date) and a CSV's kept the file's offset."""
    aware = instant.replace(tzinfo=UTC) if instant.tzinfo is None else instant.astimezone(UTC)
    return aware.isoformat().replace("+00:00", "Z")


def span_text(start_s: float | None, end_s: float | None) -> str:
    """A time span as a message says it: ``5-10 s``, ``from 5 s to the end``."""
    if end_s is None:
        return f"from {start_s or 0:g} s to the end"
    return f"{start_s or 0:g}-{end_s:g} s"


@dataclass(frozen=True, slots=True)
class Recording:
    """A uniformly sampled multichannel recording.

    Attributes
    ----------
    samples : (n, c) float64 array
        In SI units (m/s², rad/s, V, rad, ...), one column per channel. May hold NaN where a
        device reported a gap; :meth:`check_finite` refuses those for analyses that need them.
    fs_hz : float, Hz
    channels : tuple of Channel, length c
    start_time : datetime or None
        Wall-clock time of the first sample, when the source says.
    metadata : mapping
        Free metadata from the source (device, subject code, annotations, ...), JSON-safe.
    """

    samples: FloatArray
    fs_hz: float
    channels: tuple[Channel, ...]
    start_time: datetime | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        samples = np.asarray(self.samples, dtype=np.float64)
        if samples.ndim == 1:
            samples = samples[:, None]
        if samples.ndim != 2:
            raise RecordingError(
                f"samples must be an (n, c) array but have {samples.ndim} dimensions"
            )
        object.__setattr__(self, "samples", samples)
        object.__setattr__(self, "channels", tuple(self.channels))
        if samples.shape[1] != len(self.channels):
            raise RecordingError(
                f"expected {len(self.channels)} sample columns (one per channel) "
                f"but found {samples.shape[1]}"
            )
        if not len(self.channels):
            raise RecordingError("a recording needs at least one channel")
        if len(self.channels) > MAX_CHANNELS:
            raise RecordingError(
                f"a recording holds at most {MAX_CHANNELS} channels, not {len(self.channels)}"
            )
        if not (math.isfinite(self.fs_hz) and MIN_FS_HZ <= self.fs_hz <= MAX_FS_HZ):
            # above it, the analyses' anti-aliasing filters alone would not fit in memory
            raise RecordingError(
                f"sampling rate must be a number of Hz from {MIN_FS_HZ:g} to {MAX_FS_HZ:g}, "
                f"not {self.fs_hz:g}"
            )
        seen = Counter(c.name for c in self.channels)  # (names.count() made it quadratic)
        dupes = sorted(n for n, k in seen.items() if k > 1)
        if dupes:
            raise RecordingError(f"channel names must be unique; repeated: {', '.join(dupes)}")

    # --- construction -------------------------------------------------------------------------
    @classmethod
    def from_display_units(
        cls,
        values: npt.ArrayLike,
        fs_hz: float,
        channels: Sequence[Channel],
        *,
        start_time: datetime | None = None,
        metadata: Mapping[str, Any] | None = None,
        owned: bool = False,
    ) -> "Recording":
        """A recording from samples in each channel's file unit (converted to SI here).

        ``owned``: ``values`` is a float64 array the caller hands over, converted in place
        where no value can overflow (a reader's own array: no second copy of a large file).
        """
        arr = np.asarray(values, dtype=np.float64)  # copied below: SI, or as it is
        if arr.ndim == 1:
            arr = arr[:, None]
        scale = np.array([c.to_si for c in channels])
        if (
            owned
            and arr is values
            and arr.ndim == 2
            and arr.shape[1] == len(channels)
            and arr.size
            and arr.flags.writeable
        ):
            with np.errstate(over="ignore", invalid="ignore"):
                ends = np.concatenate([arr.max(axis=0) * scale, arr.min(axis=0) * scale])
            if np.isfinite(ends).all():  # (a NaN or a value that overflows: as below)
                arr *= scale
                return cls(arr, float(fs_hz), tuple(channels), start_time, dict(metadata or {}))
        if arr.ndim == 2 and arr.shape[1] == len(channels):
            with np.errstate(over="ignore"):
                si = arr * scale
            # a value near the float64 limit overflows in SI (1e308 g is inf in m/s²): said as
            # such, not as an infinite sample that the file does not hold
            over = np.isfinite(arr) & ~np.isfinite(si)
            if over.any():
                k, i = (int(v) for v in np.argwhere(over)[0])
                raise SIOverflowError(channels[i], k, float(arr[k, i]), int(over.sum()), fs_hz)
            arr = si
        else:
            arr = arr.copy()  # the constructor says why it is refused
        return cls(arr, float(fs_hz), tuple(channels), start_time, dict(metadata or {}))

    # --- views --------------------------------------------------------------------------------
    @property
    def n_samples(self) -> int:
        return int(self.samples.shape[0])

    @property
    def duration_s(self) -> float:
        return self.n_samples / self.fs_hz

    @property
    def channel_names(self) -> list[str]:
        return [c.name for c in self.channels]

    def time_s(self) -> FloatArray:
        """Sample times from the first sample, s: ``(n,)``."""
        return np.arange(self.n_samples, dtype=np.float64) / self.fs_hz

    def index(self, name: str) -> int:
        for i, c in enumerate(self.channels):
            if c.name == name:
                return i
        raise RecordingError(
            f"no channel named '{name}': the recording has {', '.join(self.channel_names)}"
        )

    def channel(self, name: str) -> FloatArray:
        """One channel's samples in SI, ``(n,)`` (a view)."""
        return self.samples[:, self.index(name)]

    def of_kind(self, kind: ChannelKind) -> list[Channel]:
        return [c for c in self.channels if c.kind == kind]

    def sensors(self, kind: ChannelKind) -> list[tuple[str, list[int]]]:
        """The channels of ``kind`` by sensor: ``(name, column indices)`` in column order.

        Names that differ only in a last x, y or z (``acc_left_x``, ``acc_left_y``) are one
        sensor's axes, named by what comes before (``acc_left``). When the channels make two or
        more such sensors of two or more axes each (two wrists), each is its own; otherwise
        (one sensor, or names without axis letters) every channel of the kind is one sensor,
        named by the kind.
        """
        idx = [i for i, c in enumerate(self.channels) if c.kind == kind]
        groups: dict[str, list[int]] = {}
        for i in idx:
            m = _AXIS_LETTER.match(self.channels[i].name)
            groups.setdefault(m.group(1) if m else f"\0{i}", []).append(i)
        several = [(stem, cols) for stem, cols in groups.items() if len(cols) >= 2]
        if len(several) >= 2:
            return several
        return [(kind, idx)] if idx else []

    def display_samples(self) -> FloatArray:
        """Samples converted back to each channel's file unit, ``(n, c)``."""
        return np.asarray(
            self.samples / np.array([c.to_si for c in self.channels]), dtype=np.float64
        )

    def select(self, names: Iterable[str]) -> "Recording":
        idx = [self.index(n) for n in names]
        return replace(
            self,
            samples=self.samples[:, idx],
            channels=tuple(self.channels[i] for i in idx),
        )

    def slice_time(self, start_s: float | None = None, end_s: float | None = None) -> "Recording":
        """The part between ``start_s`` (inclusive) and ``end_s`` (exclusive), s from the start
        (its ``start_time`` that of its first sample)."""
        i0 = 0 if start_s is None else max(0, math.ceil(start_s * self.fs_hz - 1e-9))
        i1 = (
            self.n_samples
            if end_s is None
            else min(self.n_samples, math.ceil(end_s * self.fs_hz - 1e-9))
        )
        if i1 <= i0:
            offset = self.metadata.get(TIME_OFFSET_KEY)
            hint = ""
            if isinstance(offset, int | float) and math.isfinite(offset) and offset:
                hint = (
                    f" (times count from its first sample; the file's own time column begins "
                    f"at {offset:g} s, so its {span_text(start_s, end_s)} is "
                    f"{span_text(_minus(start_s, offset), _minus(end_s, offset))} here)"
                )
            raise RecordingError(
                f"the time span {span_text(start_s, end_s)} holds no samples of this "
                f"{self.duration_s:.3f} s recording{hint}"
            )
        return self._from_sample(i0, i1)

    def _from_sample(self, i0: int, i1: int) -> "Recording":
        """Samples ``i0:i1``, their ``start_time`` that of sample ``i0``."""
        start = self.start_time
        if start is not None and i0:
            start += timedelta(seconds=i0 / self.fs_hz)
        return replace(self, samples=self.samples[i0:i1], start_time=start)

    def check_finite(self, *, missing_ok: bool = False) -> None:
        """Refuse NaN or infinite samples, saying how many and where (with ``missing_ok``,
        infinite ones only: NaN then marks a missing sample, as the live recorder writes a
        gap); and samples beyond what any sensor of their channel's kind reads
        (:data:`~tremorlab.recordings.units.SENSOR_LIMITS_SI`, :meth:`Channel.range_limit_si`),
        unless ``missing_ok``: such a sample is then missing as a NaN is
        (:meth:`beyond_range_as_missing`).

        Raises
        ------
        RecordingError
        """
        bad = np.isinf(self.samples) if missing_ok else ~np.isfinite(self.samples)
        if bad.any():
            what = "infinite" if missing_ok else "NaN or infinite"
            raise RecordingError(
                f"the recording has {int(bad.sum())} {what} samples ({self._where(bad)})"
            )
        if missing_ok:
            return  # beyond the range: missing as a NaN is (:meth:`beyond_range_as_missing`)
        beyond = self._beyond_range()
        if beyond.any():
            i = int(np.flatnonzero(beyond.any(axis=0))[0])
            c = self.channels[i]
            k = int(np.argmax(beyond[:, i]))
            value = float(self.samples[k, i])
            limit = c.range_limit_si()
            sensor = _KIND_NAMES[c.kind] if c.unit_spec.kind == c.kind else "sensor"
            n = int(beyond.sum())
            raise RecordingError(
                f"the recording has {n} sample{'' if n == 1 else 's'} beyond any sensor's range "
                f"({self._where(beyond)}): {c.name} holds {value:g} {c.si_unit}, and no "
                f"{sensor} reads more than {limit:g} {c.si_unit}; such a "
                f"value is corrupt, not a measurement"
            )

    def _beyond_range(self) -> npt.NDArray[np.bool_]:
        """Where a sample is beyond its channel's range (bool arrays only: the samples' size
        again in float64, for |x|, was 120 MB at its peak for 96 MB of samples)."""
        limits = np.array([c.range_limit_si() for c in self.channels])
        return (self.samples > limits) | (self.samples < -limits)  # (NaN: False in both)

    def beyond_range_as_missing(self) -> tuple["Recording", int]:
        """The recording with each sample beyond its channel's range made NaN, a missing
        sample, and how many there were (itself when none): for a format whose NaN marks a
        gap (TremorLab's own, where a live session stored a sensor's fault as it came)."""
        beyond = self._beyond_range()
        n = int(np.count_nonzero(beyond))
        if not n:
            return self, 0
        samples = self.samples.copy()
        samples[beyond] = np.nan
        return replace(self, samples=samples), n

    def _where(self, bad: npt.NDArray[np.bool_]) -> str:
        """How many flagged samples each channel holds and where its first is."""
        per_channel = bad.sum(axis=0)
        parts = []
        for i in np.flatnonzero(per_channel):
            first = int(np.argmax(bad[:, i]))
            parts.append(
                f"{self.channels[i].name}: {int(per_channel[i])} "
                f"(first at sample {first}, {first / self.fs_hz:.3f} s)"
            )
        return "; ".join(parts)

    def longest_complete_stretch(self) -> tuple["Recording", int, int]:
        """The longest run of samples with every channel finite, with its first sample and the
        number of samples (instants) at which any channel is missing in the whole recording;
        the recording itself when none is missing. (Before, the missing values were counted:
        a 6-channel gap of 640 samples read as 3840, against the recording's own 640.)"""
        complete = np.isfinite(self.samples).all(axis=1)
        if complete.all():
            return self, 0, 0
        edges = np.flatnonzero(np.diff(np.concatenate([[0], complete.astype(np.int8), [0]])))
        starts, ends = edges[::2], edges[1::2]
        missing = int(complete.size - np.count_nonzero(complete))
        if starts.size == 0:
            return replace(self, samples=self.samples[:0]), 0, missing
        k = int(np.argmax(ends - starts))
        i0, i1 = int(starts[k]), int(ends[k])
        return self._from_sample(i0, i1), i0, missing

    def describe(self) -> dict[str, Any]:
        """A JSON-safe summary (no samples)."""
        return {
            "duration_s": self.duration_s,
            "fs_hz": self.fs_hz,
            "n_samples": self.n_samples,
            "channels": [c.to_dict() for c in self.channels],
            "start_time": utc_text(self.start_time) if self.start_time else None,
        }


def _minus(value: float | None, offset: float) -> float | None:
    return None if value is None else value - offset
