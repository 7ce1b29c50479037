"""``tlb``: TremorLab's binary IMU frame, for boards we flash ourselves (docs/protocol.md).

Version 1, 38 bytes, little-endian::

    offset  size  field
    0       2     sync: 0xA5 0x5A
    2       1     length L: bytes from `version` to the end of the payload (33 in version 1)
    3       1     version: 1
    4       4     sequence number, u32 (wraps at 2**32)
    8       4     device time, u32 microseconds (wraps every 2**32 µs, about 71.6 min)
    12      24    payload: 6 x float32: acc_x, acc_y, acc_z (m/s²), gyro_x, gyro_y, gyro_z (rad/s)
    36      2     CRC-16/CCITT-FALSE of bytes 2..35 (length to end of payload), u16

The parser looks for the sync bytes, checks the length and version, then the CRC. A candidate that
fails either check costs one byte (the search restarts at the next byte), so a false sync inside
a damaged frame never swallows the intact frame after it. Runs of aligned frames (the normal case
once in sync) are checked and decoded with numpy in one go; the CRC stays one C call per frame.
"""

import struct
from binascii import crc_hqx
from itertools import repeat
from typing import ClassVar

import numpy as np

from tremorlab.devices.frames import (
    IMU6_CHANNELS,
    LATE_FRAMES,
    Frame,
    FrameProtocol,
    SequenceTracker,
    TimeUnwrapper,
)
from tremorlab.devices.protocols.crc import CRC16_INIT, crc16_ccitt_false
from tremorlab.errors import DeviceError

__all__ = ["TLB_FRAME_BYTES", "TLB_SYNC", "TLB_VERSION", "TlbProtocol"]

TLB_SYNC = b"\xa5\x5a"
TLB_VERSION = 1
_BODY = struct.Struct("<BBII6f")  # length, version, sequence, t_us, payload (bytes 2..35)
_LENGTH = _BODY.size - 1  # 33: version .. end of payload
TLB_FRAME_BYTES = 2 + _BODY.size + 2  # 38
_HEAD = struct.Struct("<II")
_PAYLOAD = struct.Struct("<6f")
_CRC = struct.Struct("<H")
_U32 = 2**32
# The whole frame as a numpy record, for the vectorised path over runs of aligned frames.
_RECORD = np.dtype(
    [
        ("sync", "<u2"),
        ("length", "u1"),
        ("version", "u1"),
        ("seq", "<u4"),
        ("t_us", "<u4"),
        ("values", "<f4", (6,)),
        ("crc", "<u2"),
    ]
)
_SYNC_U16 = TLB_SYNC[0] | TLB_SYNC[1] << 8
_BULK_MIN = 8  # frames; below this the per-frame loop is as fast
_BULK_MAX = 256  # frames decoded at once: a stream whose counters keep going back (taken one
# by one) then costs each frame a copy of at most this many, not of the whole buffer


class TlbProtocol(FrameProtocol):
    """Parser and encoder of ``tlb`` version 1 frames (6 channels, SI units)."""

    name: ClassVar[str] = "tlb"

    def __init__(self) -> None:
        super().__init__()
        self.channels = IMU6_CHANNELS
        self._seq = SequenceTracker(modulus=_U32)
        self._clock = TimeUnwrapper(tick_s=1e-6, modulus=_U32)
        self._full_scale = np.array(self.full_scale_si)

    def _parse(self, host_time_s: float) -> list[Frame]:
        buf = self._buf
        n = len(buf)
        view = memoryview(buf)
        stats = self.stats
        out: list[Frame] = []
        i = 0
        try:
            while True:
                j = buf.find(TLB_SYNC, i)
                if j < 0:
                    # Keep a trailing 0xA5: it may be the first half of the next sync.
                    keep = n - 1 if n > i and buf[n - 1] == 0xA5 else n
                    self._discard(keep - i)
                    i = keep
                    break
                if j > i:
                    self._discard(j - i)
                if n - j < 4:
                    i = j
                    break
                if buf[j + 2] != _LENGTH or buf[j + 3] != TLB_VERSION:
                    stats.bad_lengths += 1
                    self._discard(1)
                    i = j + 1
                    continue
                if (n - j) // TLB_FRAME_BYTES >= _BULK_MIN:
                    taken = self._bulk(view, j, n, host_time_s, out)
                    if taken:
                        self._synced = True
                        i = j + taken * TLB_FRAME_BYTES
                        continue
                end = j + TLB_FRAME_BYTES
                if end > n:
                    i = j
                    break
                crc = buf[end - 2] | (buf[end - 1] << 8)
                if crc_hqx(view[j + 2 : end - 2], CRC16_INIT) != crc:  # CRC-16/CCITT-FALSE
                    stats.checksum_failures += 1
                    self._discard(1)
                    i = j + 1
                    continue
                seq, t_us = _HEAD.unpack_from(buf, j + 4)
                self._synced = True
                i = end
                if self._late(self._seq, seq, self._clock, t_us, TLB_FRAME_BYTES):
                    continue
                values = self._in_range(_PAYLOAD.unpack_from(buf, j + 12))
                out.append(
                    Frame(
                        self._seq.update(seq, stats),
                        self._clock.update(t_us),
                        host_time_s,
                        values,
                    )
                )
        finally:
            view.release()
        stats.frames_good += len(out)
        del buf[:i]
        return out

    def _bulk(self, view: memoryview, j: int, n: int, host_time_s: float, out: list[Frame]) -> int:
        """Decode the run of valid frames aligned from ``j``; the number taken (0: none)."""
        k = min((n - j) // TLB_FRAME_BYTES, _BULK_MAX)
        rec = np.frombuffer(bytes(view[j : j + k * TLB_FRAME_BYTES]), dtype=_RECORD)
        ok = (rec["sync"] == _SYNC_U16) & (rec["length"] == _LENGTH)
        ok &= rec["version"] == TLB_VERSION
        m = k if bool(ok.all()) else int(np.argmin(ok))
        if m == 0:
            return 0
        # up to the first frame that may be late (its counter 1 to LATE_FRAMES behind the one
        # before it): the loop in _parse takes that one on its own (a restart, or a counter
        # that stands still, stays here: update_many counts it). Found before the CRCs, so
        # each call costs only what it takes
        seqs = rec["seq"][:m].astype(np.int64)
        last = self._seq.last_raw
        back = -np.diff(seqs, prepend=seqs[0] if last is None else last) % _U32
        maybe_late = (back > 0) & (back <= LATE_FRAMES)
        if bool(maybe_late.any()):
            m = int(np.argmax(maybe_late))
            if m == 0:
                return 0
        crcs = [
            crc_hqx(view[q + 2 : q + TLB_FRAME_BYTES - 2], CRC16_INIT)
            for q in range(j, j + m * TLB_FRAME_BYTES, TLB_FRAME_BYTES)
        ]
        good = np.asarray(crcs) == rec["crc"][:m]
        m = m if bool(good.all()) else int(np.argmin(good))
        if m == 0:
            return 0
        rec = rec[:m]
        counters = self._seq.update_many(rec["seq"].astype(np.int64), self.stats)
        times = self._clock.update_many(rec["t_us"].astype(np.int64))
        values64 = rec["values"].astype(np.float64)
        with np.errstate(invalid="ignore"):  # (NaN: a missing value, left as it is)
            beyond = np.abs(values64) > self._full_scale
        if bool(beyond.any()):
            self.stats.out_of_range += int(beyond.sum())
            values64[beyond] = np.nan
        values = map(tuple, values64.tolist())
        out.extend(map(Frame, counters, times, repeat(host_time_s), values))
        return m

    def encode(self, frame: Frame) -> bytes:
        if len(frame.values) != 6:
            raise DeviceError(
                f"a tlb frame carries 6 values (acc xyz, gyro xyz) but {len(frame.values)} "
                "were given"
            )
        t_us = round(frame.device_time_s * 1e6) % _U32
        body = _BODY.pack(_LENGTH, TLB_VERSION, frame.counter % _U32, t_us, *frame.values)
        return TLB_SYNC + body + _CRC.pack(crc16_ccitt_false(body))
