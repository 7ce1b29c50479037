"""Units of recorded channels and their conversion to SI.

Files carry the units a device or clinic uses (g, deg/s, mV); inside TremorLab every sample is in
SI (m/s², rad/s, V). A :class:`UnitSpec` says how to go from one to the other and which kind of
channel the unit implies. The original unit is kept on the channel for display and export.
"""

import math
import re
from dataclasses import dataclass
from typing import Final, Literal, get_args

from tremorlab.errors import RecordingError, excerpt

__all__ = [
    "CHANNEL_KINDS",
    "SENSOR_LIMITS_SI",
    "STANDARD_GRAVITY_M_PER_S2",
    "ChannelKind",
    "UnitSpec",
    "known_units",
    "lookup_unit",
]

ChannelKind = Literal["acc", "gyro", "emg", "angle", "other"]
CHANNEL_KINDS: Final[tuple[ChannelKind, ...]] = get_args(ChannelKind)

STANDARD_GRAVITY_M_PER_S2: Final = 9.80665
_DEG: Final = math.pi / 180.0

SENSOR_LIMITS_SI: Final[dict[ChannelKind, float]] = {
    "acc": 1e7,  # m/s², about 10⁶ g: shock accelerometers read 10⁵ g, a wrist IMU 16 g
    "gyro": 1e4,  # rad/s, about 570,000 deg/s: MEMS gyroscopes read up to 4000 deg/s (70 rad/s)
    "emg": 1e3,  # V: EMG is µV to mV at the skin, a few V after an amplifier
    "angle": 1e6,  # rad: a goniometer reads a few rad; an unwrapped angle over days stays below
    "other": 1e100,  # anything in a unit TremorLab does not know: only values near overflow
}
"""The largest magnitude, in SI, a sensor of each kind could report, with a wide margin: a
sample beyond it is a corrupt value, not a measurement. One 1e200 rad/s sample in a 30 s
recording of a clear 5 Hz tremor flattened every spectrum, and the report said "no tremor"
without a word on why; such a sample is refused, with where it is."""


@dataclass(frozen=True, slots=True)
class UnitSpec:
    """A unit as written in files, with its SI counterpart.

    ``si_value = value * to_si``; ``kind`` is the channel kind the unit implies, or ``None`` when
    the unit alone does not say (a force, a length, a dimensionless number).
    """

    symbol: str
    si_unit: str
    to_si: float
    kind: ChannelKind | None


_UNITS: Final[tuple[UnitSpec, ...]] = (
    UnitSpec("g", "m/s²", STANDARD_GRAVITY_M_PER_S2, "acc"),
    UnitSpec("mg", "m/s²", STANDARD_GRAVITY_M_PER_S2 * 1e-3, "acc"),
    UnitSpec("m/s²", "m/s²", 1.0, "acc"),
    UnitSpec("deg/s", "rad/s", _DEG, "gyro"),
    UnitSpec("rad/s", "rad/s", 1.0, "gyro"),
    UnitSpec("V", "V", 1.0, "emg"),
    UnitSpec("mV", "V", 1e-3, "emg"),
    UnitSpec("µV", "V", 1e-6, "emg"),
    UnitSpec("deg", "rad", _DEG, "angle"),
    UnitSpec("rad", "rad", 1.0, "angle"),
    UnitSpec("m", "m", 1.0, None),
    UnitSpec("cm", "m", 1e-2, None),
    UnitSpec("mm", "m", 1e-3, None),
    UnitSpec("N", "N", 1.0, None),
    UnitSpec("N·m", "N·m", 1.0, None),
    UnitSpec("mA", "A", 1e-3, None),
    UnitSpec("us", "s", 1e-6, None),
    UnitSpec("ms", "s", 1e-3, None),
    UnitSpec("s", "s", 1.0, None),
    UnitSpec("1", "1", 1.0, None),
)

# Spellings seen in the wild (CSV headers, EDF physical dimensions, TSDF units) -> canonical.
_ALIASES: Final[dict[str, str]] = {
    "m/s^2": "m/s²",
    "m/s2": "m/s²",
    "m/s/s": "m/s²",
    "ms^-2": "m/s²",
    "ms-2": "m/s²",
    "G": "g",
    "mG": "mg",
    "dps": "deg/s",
    "°/s": "deg/s",
    "deg/sec": "deg/s",
    "degree/s": "deg/s",
    "degrees/s": "deg/s",
    "rad/sec": "rad/s",
    "uV": "µV",
    "μV": "µV",
    "microV": "µV",
    "°": "deg",
    "degree": "deg",
    "degrees": "deg",
    "Nm": "N·m",
    "N.m": "N·m",
    "N*m": "N·m",
    "µs": "us",
    "μs": "us",
    "": "1",
    "a.u.": "1",
    "au": "1",
    "unitless": "1",
    "-": "1",
}

_BY_SYMBOL: Final[dict[str, UnitSpec]] = {u.symbol: u for u in _UNITS}


def known_units() -> list[str]:
    """The canonical unit symbols TremorLab understands, for error messages and docs."""
    return [u.symbol for u in _UNITS]


def lookup_unit(text: str) -> UnitSpec:
    """Parse a unit as written in a file.

    Raises
    ------
    RecordingError
        If the unit is unknown; the message lists the known ones.
    """
    key = re.sub(r"\s+", "", text.strip())
    key = _ALIASES.get(key, key)
    spec = _BY_SYMBOL.get(key)
    if spec is None:
        # Case-insensitive second chance, except where case carries meaning (g vs G is an alias).
        lowered = {s.lower(): s for s in _BY_SYMBOL if s not in ("m", "mV", "mA")}
        canonical = lowered.get(key.lower())
        spec = _BY_SYMBOL.get(canonical) if canonical else None
    if spec is None:
        raise RecordingError(
            f"unknown unit '{excerpt(text)}': expected one of {', '.join(known_units())}"
        )
    return spec
