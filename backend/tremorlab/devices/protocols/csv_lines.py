"""``csv``: text lines as an Arduino or similar board streams them (docs/protocol.md).

One frame per line, fields separated by commas, an optional NMEA-style checksum::

    seq,t_us,ax,ay,az,gx,gy,gz[,extra...][*HH]\\r\\n

``seq`` is the sample counter (an integer from 0 to 2**53 - 1; a decrease is a device restart),
``t_us`` the device clock in microseconds (a 32-bit ``micros()`` that wraps is unwrapped; below
2**53 too), then the
accelerometer and gyroscope axes in the units given to the parser (default m/s² and rad/s) and
the declared extra channels. ``*HH`` is the XOR of every byte before the ``*``, as two hex
digits. Lines may end in ``\\n`` or ``\\r\\n``; blank lines and ``#`` comments are ignored.

An 8-bit XOR detects every single-byte error but lets 1 in 256 multi-byte errors through; boards
that can afford it should stream ``tlb`` (CRC-16) instead.
"""

from collections.abc import Sequence
from functools import reduce
from operator import xor
from typing import ClassVar

from tremorlab.devices.frames import (
    IMU6_CHANNELS,
    Frame,
    FrameProtocol,
    SequenceTracker,
    TimeUnwrapper,
)
from tremorlab.errors import DeviceError
from tremorlab.recordings.model import Channel
from tremorlab.recordings.units import lookup_unit

__all__ = ["CsvProtocol", "xor_checksum"]

_U32 = 2**32
_MAX_INT = 2**53
"""A counter or clock at or above it is malformed (float64 holds every integer below it; 2**53
µs is 285 years): a 400-digit t_us overflowed the clock's conversion to seconds and ended the
reader's thread; a seq of 2**63 overflowed the recording's int64 column."""
_HEX = frozenset(b"0123456789abcdefABCDEF")


def xor_checksum(data: bytes) -> int:
    """XOR of all bytes of ``data`` (the ``*HH`` checksum, 0..255)."""
    return reduce(xor, data, 0)


class CsvProtocol(FrameProtocol):
    """Parser and encoder of CSV IMU lines.

    Parameters
    ----------
    acc_unit : str
        Unit of the accelerometer fields (``m/s²``, ``g``, ``mg``).
    gyro_unit : str
        Unit of the gyroscope fields (``rad/s``, ``deg/s``).
    extra_channels : sequence of (name, unit)
        Columns after ``gz``; every line must carry exactly these.
    require_checksum : bool, optional
        Refuse lines without ``*HH`` (counted as checksum failures). By default (None) a line
        without one is accepted until the first line that has one: from then on the stream is
        known to carry checksums and a line without one (a fragment cut by a damaged byte that
        became a newline) is refused.
    max_line_bytes : int
        A longer run without a newline is garbage and skipped.
    """

    name: ClassVar[str] = "csv"

    def __init__(
        self,
        *,
        acc_unit: str = "m/s²",
        gyro_unit: str = "rad/s",
        extra_channels: Sequence[tuple[str, str]] = (),
        require_checksum: bool | None = None,
        max_line_bytes: int = 512,
    ) -> None:
        super().__init__()
        acc, gyro = lookup_unit(acc_unit), lookup_unit(gyro_unit)
        if acc.kind != "acc" or gyro.kind != "gyro":
            raise DeviceError(
                f"csv units must be an acceleration and an angular rate but are "
                f"'{acc_unit}' and '{gyro_unit}'"
            )
        self.channels = (
            *(Channel(f"acc_{a}", acc.symbol, "acc") for a in "xyz"),
            *(Channel(f"gyro_{a}", gyro.symbol, "gyro") for a in "xyz"),
            *(Channel.parse(name, unit) for name, unit in extra_channels),
        )
        self.imu_channels = len(IMU6_CHANNELS)  # (the extra columns: any sensor's range)
        self._to_si = tuple(c.to_si for c in self.channels)
        self._n_fields = 2 + len(self.channels)
        self.require_checksum = require_checksum
        self._seen_checksum = False
        self.max_line_bytes = max_line_bytes
        self._seq = SequenceTracker(modulus=None)
        self._clock = TimeUnwrapper(tick_s=1e-6, modulus=_U32)
        self._first_line = True  # the first line after a (re)start may be a fragment
        self._skipping = False  # inside an overlong line: drop up to the next newline

    def reset(self) -> None:
        super().reset()
        self._first_line = True
        self._skipping = False

    def _parse(self, host_time_s: float) -> list[Frame]:
        buf = self._buf
        out: list[Frame] = []
        start = 0
        while True:
            nl = buf.find(b"\n", start)
            if nl < 0:
                if len(buf) - start > self.max_line_bytes:
                    self._discard(len(buf) - start)
                    start = len(buf)
                    self._skipping = True
                break
            raw = bytes(buf[start : nl + 1])
            start = nl + 1
            if self._skipping:
                self._discard(len(raw))
                self._skipping = False
                continue
            frame = self._line(raw, host_time_s)
            if frame is not None:
                out.append(frame)
        del buf[:start]
        self.stats.frames_good += len(out)
        return out

    def _line(self, raw: bytes, host_time_s: float) -> Frame | None:
        first, self._first_line = self._first_line, False
        line = raw.rstrip(b"\r\n")
        stats = self.stats
        if not line.strip() or line.startswith(b"#"):
            stats.ignored += 1
            stats.bytes_ignored += len(raw)
            return None
        star = line.rfind(b"*")
        if star >= 0:
            cs = line[star + 1 :]
            data = line[:star]
            ok = len(cs) == 2 and all(c in _HEX for c in cs) and int(cs, 16) == xor_checksum(data)
            self._seen_checksum = self._seen_checksum or ok
        else:
            data = line
            required = self.require_checksum
            ok = not (self._seen_checksum if required is None else required)
        fields = data.split(b",")
        reason = None if ok else "checksum"
        if reason is None and len(fields) != self._n_fields:
            reason = "length"
        if reason is None:
            try:
                seq = int(fields[0])
                t_us = int(fields[1])
                if not (0 <= seq < _MAX_INT and 0 <= t_us < _MAX_INT):
                    raise ValueError
                values = tuple(float(f) * k for f, k in zip(fields[2:], self._to_si, strict=True))
            except ValueError:
                reason = "malformed"
        if reason is not None:
            # A fragment at the start of the stream is a resync, not a corrupted frame.
            if not first:
                if reason == "checksum":
                    stats.checksum_failures += 1
                elif reason == "length":
                    stats.bad_lengths += 1
                else:
                    stats.malformed += 1
            self._discard(len(raw))
            return None
        self._synced = True
        if self._late(self._seq, seq, self._clock, t_us, len(raw)):
            return None
        values = self._in_range(values)
        return Frame(self._seq.update(seq, stats), self._clock.update(t_us), host_time_s, values)

    def encode(self, frame: Frame) -> bytes:
        if len(frame.values) != len(self.channels):
            raise DeviceError(
                f"a csv frame of this parser carries {len(self.channels)} values but "
                f"{len(frame.values)} were given"
            )
        t_us = round(frame.device_time_s * 1e6) % _U32
        fields = [str(frame.counter), str(t_us)]
        fields += [f"{v / k:.7g}" for v, k in zip(frame.values, self._to_si, strict=True)]
        data = ",".join(fields).encode("ascii")
        return data + b"*%02X\r\n" % xor_checksum(data)
