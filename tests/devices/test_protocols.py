"""The frame protocols on bytes: round trips, resynchronisation, checksums, counters."""

import math
import struct
from functools import reduce

import numpy as np
import pytest

from tremorlab.devices import Frame, make_protocol
from tremorlab.devices.protocols import (
    TLB_FRAME_BYTES,
    CsvProtocol,
    TlbProtocol,
    WitMotionProtocol,
    crc16_ccitt_false,
)
from tremorlab.devices.protocols.crc import crc16_ccitt_false_bitwise
from tremorlab.errors import DeviceError

G = 9.80665
DEG = math.pi / 180


def _f32(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    """Values exactly representable in float32, so a tlb round trip is exact."""
    return rng.normal(0, 5, (n, k)).astype(np.float32).astype(np.float64)


def _frames(n: int, k: int = 6, seed: int = 0, start: int = 0) -> list[Frame]:
    vals = _f32(np.random.default_rng(seed), n, k)
    return [
        Frame(start + i, (start + i) * 1e-3, math.nan, tuple(vals[i].tolist())) for i in range(n)
    ]


def _feed_split(p: object, data: bytes, seed: int) -> list[Frame]:
    """Feed ``data`` in random pieces of 1 to 100 bytes."""
    rng = np.random.default_rng(seed)
    out: list[Frame] = []
    i = 0
    while i < len(data):
        k = int(rng.integers(1, 101))
        out += p.feed(data[i : i + k], 0.0)  # type: ignore[attr-defined]
        i += k
    return out


# --- CRC ----------------------------------------------------------------------------------------
def test_crc16_ccitt_false_check_value() -> None:
    # The catalogue check value of CRC-16/CCITT-FALSE (CRC-16/IBM-3740) for "123456789".
    assert crc16_ccitt_false(b"123456789") == 0x29B1
    assert crc16_ccitt_false_bitwise(b"123456789") == 0x29B1
    data = np.random.default_rng(1).integers(0, 256, 1000, dtype=np.uint8).tobytes()
    assert crc16_ccitt_false(data) == crc16_ccitt_false_bitwise(data)


# --- tlb ----------------------------------------------------------------------------------------
def test_tlb_round_trip_any_split() -> None:
    frames = _frames(500)
    enc = TlbProtocol()
    data = b"".join(enc.encode(f) for f in frames)
    assert len(data) == 500 * TLB_FRAME_BYTES == 500 * 38
    for seed in range(3):
        p = TlbProtocol()
        got = _feed_split(p, data, seed)
        assert [f.counter for f in got] == list(range(500))
        assert [f.values for f in got] == [f.values for f in frames]
        assert [f.device_time_s for f in got] == pytest.approx([i * 1e-3 for i in range(500)])
        assert p.stats.frames_good == 500
        assert p.stats.bytes_discarded == p.stats.resyncs == p.stats.sequence_gaps == 0
        assert p.pending_bytes == 0
    # in one piece too (the vectorised path)
    p = TlbProtocol()
    assert [f.values for f in p.feed(data, 1.5)] == [f.values for f in frames]
    assert p.stats.frames_good == 500


def test_tlb_layout_by_hand() -> None:
    frame = Frame(7, 0.5, math.nan, (1.0, -2.0, 9.75, 0.5, 0.25, -0.125))
    data = TlbProtocol().encode(frame)
    assert data[:2] == b"\xa5\x5a" and data[2] == 33 and data[3] == 1
    seq, t_us = struct.unpack_from("<II", data, 4)
    assert (seq, t_us) == (7, 500_000)
    assert struct.unpack_from("<6f", data, 12) == frame.values
    assert struct.unpack_from("<H", data, 36)[0] == crc16_ccitt_false_bitwise(data[2:36])


def test_tlb_resyncs_after_garbage_and_rejects_bad_frames() -> None:
    frames = _frames(4)
    enc = TlbProtocol()
    good = [enc.encode(f) for f in frames]
    bad_crc = bytearray(good[1])
    bad_crc[20] ^= 0x01
    bad_len = bytearray(good[2])
    bad_len[2] = 40
    bad_ver = bytearray(good[2])
    bad_ver[3] = 2
    garbage = b"\x00\x11\x22\x33\xa5"  # ends with half a sync
    data = garbage + good[0] + bytes(bad_crc) + bytes(bad_len) + bytes(bad_ver) + good[3]
    p = TlbProtocol()
    got = _feed_split(p, data, 4)
    assert [f.counter for f in got] == [0, 3]
    s = p.stats
    assert s.checksum_failures == 1
    assert s.bad_lengths == 2
    assert s.bytes_discarded == len(garbage) + 3 * TLB_FRAME_BYTES
    assert s.resyncs == 2  # the leading garbage, then the run of three rejected frames
    assert s.sequence_gaps == 1 and s.frames_missing == 2
    assert s.frames_good == 2


def test_tlb_counter_and_clock_wrap_and_reset() -> None:
    enc = TlbProtocol()
    top = 2**32
    t_top = (top - 1500) * 1e-6  # the µs clock wraps between the 2nd and 3rd frame
    raw = [
        Frame(top - 2, t_top, 0, (0.0,) * 6),
        Frame(top - 1, t_top + 1e-3, 0, (0.0,) * 6),
        Frame(0, t_top + 2e-3, 0, (0.0,) * 6),
        Frame(1, t_top + 3e-3, 0, (0.0,) * 6),
        Frame(15, t_top + 4e-3, 0, (0.0,) * 6),  # 2 to 14 lost
        Frame(2, 1e-3, 0, (0.0,) * 6),  # device restarted
    ]
    p = TlbProtocol()
    got = [f for fr in raw for f in p.feed(enc.encode(fr), 0.0)]
    assert [f.counter for f in got] == [top - 2, top - 1, top, top + 1, top + 15, 2]
    assert np.diff([f.device_time_s for f in got[:5]]) == pytest.approx([1e-3] * 4, abs=2e-6)
    assert got[5].device_time_s == pytest.approx(1e-3)
    assert p.stats.sequence_gaps == 1 and p.stats.frames_missing == 13
    assert p.stats.counter_resets == 1 and p.stats.late_frames == 0


@pytest.mark.parametrize("protocol", ["tlb", "csv"])
@pytest.mark.parametrize("start", [0, 2**32 - 6])  # (the swap across the u32 counter's wrap)
def test_a_late_frame_is_dropped_not_a_device_restart(protocol: str, start: int) -> None:
    # a board's buffer sends two frames swapped: before, the second was a device restart (the
    # tracker restarted, two samples counted missing, FES paused for 1.5 s)
    p = make_protocol(protocol)
    order = [0, 1, 2, 3, 5, 4, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20]
    frames = [
        Frame(
            (start + k) % 2**32 if protocol == "tlb" else start + k,  # (a csv counter: no wrap)
            k * 0.01,
            math.nan,
            (0.0, 0.0, 9.8, 0.1, 0.2, 0.3),
        )
        for k in order
    ]
    for data in (b"".join(p.encode(f) for f in frames), None):  # at once, then frame by frame
        if data is None:
            p = make_protocol(protocol)
            got = [g for f in frames for g in p.feed(p.encode(f), 0.0)]
        else:
            got = p.feed(data, 0.0)
        assert [g.counter - start for g in got] == [k for k in order if k != 4]
        assert [round(g.device_time_s * 100) for g in got] == [k for k in order if k != 4]
        s = p.stats
        assert (s.late_frames, s.counter_resets, s.sequence_gaps, s.frames_missing) == (1, 0, 1, 1)
        # its bytes are ignored ones: every byte is in a good frame, discarded, ignored or pending
        assert s.ignored == 0 and s.bytes_ignored == len(p.encode(frames[5]))


def test_tlb_encode_refuses_wrong_channel_count() -> None:
    with pytest.raises(DeviceError, match="6 values"):
        TlbProtocol().encode(Frame(0, 0.0, 0.0, (1.0, 2.0)))


def test_unknown_protocol_is_refused() -> None:
    with pytest.raises(DeviceError, match="expected one of csv, tlb, witmotion"):
        make_protocol("xbus")


# --- csv ----------------------------------------------------------------------------------------
def _line(text: str) -> bytes:
    data = text.encode()
    return data + b"*%02X\r\n" % reduce(lambda a, b: a ^ b, data, 0)


def test_csv_line_in_g_and_deg_s() -> None:
    p = CsvProtocol(acc_unit="g", gyro_unit="deg/s", extra_channels=[("emg", "mV")])
    got = p.feed(b"\n" + _line("41,1000250,0.5,-1,0.25,90,-45,180,1.5"), 3.0)
    assert len(got) == 1
    f = got[0]
    assert (f.counter, f.device_time_s, f.host_time_s) == (41, pytest.approx(1.00025), 3.0)
    assert f.values == pytest.approx(
        (0.5 * G, -G, 0.25 * G, math.pi / 2, -math.pi / 4, math.pi, 1.5e-3)
    )
    assert [c.unit for c in p.channels] == ["g"] * 3 + ["deg/s"] * 3 + ["mV"]


def test_csv_round_trip_and_checksum_optional() -> None:
    frames = _frames(200, seed=3)
    p = CsvProtocol()
    data = b"".join(p.encode(f) for f in frames)
    got = _feed_split(CsvProtocol(), data, 1)
    assert [f.counter for f in got] == list(range(200))
    for a, b in zip(got, frames, strict=True):
        assert a.values == pytest.approx(b.values, rel=1e-6)
    plain = CsvProtocol().feed(b"1,2,0,0,9.8,0,0,0\n2,3,0,0,9.8,0,0,0\n", 0.0)
    assert [f.counter for f in plain] == [1, 2]
    strict = CsvProtocol(require_checksum=True)
    assert strict.feed(b"# boot\n1,2,0,0,9.8,0,0,0\n", 0.0) == []
    assert strict.stats.checksum_failures == 1 and strict.stats.ignored == 1


def test_csv_rejections_are_counted_apart() -> None:
    p = CsvProtocol()
    first_fragment = b"0,0,0,9.8,0,0,0*5A\r\n"  # joined mid-line: a resync, not an error
    good = _line("1,1000,0,0,9.8,0,0,0")
    bad_cs = bytearray(_line("2,2000,0,0,9.8,0,0,0"))
    bad_cs[5] = ord("7")
    short = _line("3,3000,0,0,9.8,0,0")
    nan_text = _line("4,4000,0,zero,9.8,0,0,0")
    comment = b"# calibrating\r\n"
    good2 = _line("6,6000,0,0,9.8,0,0,0")
    data = first_fragment + good + bytes(bad_cs) + short + nan_text + comment + good2
    got = p.feed(data, 0.0)
    assert [f.counter for f in got] == [1, 6]
    s = p.stats
    assert (s.checksum_failures, s.bad_lengths, s.malformed, s.ignored) == (1, 1, 1, 1)
    assert s.resyncs == 2
    assert s.bytes_discarded == len(first_fragment) + len(bad_cs) + len(short) + len(nan_text)
    assert s.sequence_gaps == 1 and s.frames_missing == 4


def test_csv_counters_and_clocks_beyond_2_to_53_are_malformed() -> None:
    # before: a 400-digit t_us raised OverflowError out of feed() (the reader's thread died),
    # and a seq of 2**63 overflowed the recording's int64 column for the rest of the session
    p = CsvProtocol()
    lines = [
        _line("1,1000,0,0,9.8,0,0,0"),
        _line(f"2,{'9' * 400},0,0,9.8,0,0,0"),
        _line(f"{2**63},3000,0,0,9.8,0,0,0"),
        _line(f"{2**53},3000,0,0,9.8,0,0,0"),
        _line(f"{2**53 - 1},{2**53 - 1},0,0,9.8,0,0,0"),
    ]
    got = p.feed(b"".join(lines), 0.0)
    assert [f.counter for f in got] == [1, 2**53 - 1]
    assert p.stats.malformed == 3


@pytest.mark.parametrize("protocol", ["tlb", "csv"])  # (WitMotion's int16 fields cannot)
def test_values_beyond_a_wrist_imus_full_scale_are_missing(protocol: str) -> None:
    # a frame that passes every check but carries 3.4e38 (float32's largest) on a gyroscope
    # axis: before, passed on as it was, and the EKF's tremor power went to 1e71 for minutes
    from tremorlab.devices.frames import IMU_FULL_SCALE_SI

    p = make_protocol(protocol)
    kinds = [c.kind for c in p.channels]
    gyro, acc = kinds.index("gyro"), kinds.index("acc")
    values = [0.0] * len(kinds)
    values[acc] = 9.8
    frames = []
    for i, (g, a) in enumerate([(1.0, 9.8), (3.4e38, 9.8), (-1e4, 1e6), (-70.0, -300.0)]):
        v = list(values)
        v[gyro], v[acc] = g, a
        frames.append(Frame(i, i * 0.01, math.nan, tuple(v)))
    got = p.feed(b"".join(p.encode(f) for f in frames) + p.encode(frames[0]._replace(counter=4)))
    assert len(got) == 5
    assert got[0].values[gyro] == pytest.approx(1.0, rel=1e-3)
    assert math.isnan(got[1].values[gyro]) and got[1].values[acc] == pytest.approx(9.8, rel=1e-3)
    assert math.isnan(got[2].values[gyro]) and math.isnan(got[2].values[acc])
    assert got[3].values[gyro] == pytest.approx(-70.0, rel=1e-3)  # within 80 rad/s
    assert got[3].values[acc] == pytest.approx(-300.0, rel=1e-3)  # within 400 m/s²
    assert p.stats.out_of_range == 3
    assert IMU_FULL_SCALE_SI["gyro"] == 80.0 and IMU_FULL_SCALE_SI["acc"] == 400.0
    # 40 frames at once (tlb's vectorised path, from 8) give what one frame at a time gives
    many = [f._replace(counter=10 + i) for i, f in enumerate(frames * 10)]
    whole, single = make_protocol(protocol), make_protocol(protocol)
    at_once = whole.feed(b"".join(single.encode(f) for f in many), 0.0)
    one_by_one = [g for f in many for g in single.feed(single.encode(f), 0.0)]
    assert len(at_once) == len(one_by_one) == 40
    assert repr(at_once) == repr(one_by_one)  # (NaN where each has NaN)
    assert whole.stats.out_of_range == single.stats.out_of_range == 30


def test_a_unit_that_gives_no_si_scale_is_bounded_only_near_overflow() -> None:
    # a board's extra column in raw counts (a 12-bit ADC's EMG, 2048; an encoder's angle):
    # its kind is guessed from its name, its values are no volts or radians. A review found
    # them NaN in every frame (the EMG's 1000 V, an angle's 7 rad), with a sensor-fault event
    p = CsvProtocol(extra_channels=[("emg", "a.u."), ("angle", "1"), ("knee_angle", "deg")])
    assert p.full_scale_si[6:] == (1e100, 1e100, 1e6)  # (a goniometer's deg: any sensor's)
    (got,) = p.feed(_line("1,1000,0,0,9.8,0,0,0,2048,100000,720"), 0.0)
    assert got.values[6:8] == (2048.0, 100000.0) and got.values[8] == pytest.approx(4 * math.pi)
    assert p.stats.out_of_range == 0


def test_csv_overlong_garbage_is_skipped() -> None:
    p = CsvProtocol(max_line_bytes=64)
    junk = bytes(range(256)).replace(b"\n", b"") * 2
    got = p.feed(junk, 0.0) + p.feed(b"tail\n" + _line("9,9,0,0,9.8,0,0,0"), 0.0)
    assert [f.counter for f in got] == [9]
    assert p.stats.bytes_discarded == len(junk) + len(b"tail\n")


def test_csv_units_must_fit_their_axes() -> None:
    with pytest.raises(DeviceError, match="acceleration and an angular rate"):
        CsvProtocol(acc_unit="deg/s")


# --- WitMotion, from the manufacturer's documented layout --------------------------------------
def _packet(kind: int, payload: bytes) -> bytes:
    """``0x55 TYPE`` + 8 data bytes + SUM = low byte of the sum of the 10 bytes (datasheet)."""
    assert len(payload) == 8
    head = bytes([0x55, kind]) + payload
    return head + bytes([sum(head) & 0xFF])


# Acceleration: Ax = 0x0800 = 2048 -> 2048/32768*16 g = 1 g; Ay = 0xF800 = -2048 -> -1 g;
# Az = 0x4000 = 16384 -> 8 g; T = 0x09C4 = 2500 -> 25.00 °C.
ACC = _packet(0x51, bytes([0x00, 0x08, 0x00, 0xF8, 0x00, 0x40, 0xC4, 0x09]))
# Angular rate: wx = 0x0400 = 1024 -> 62.5 °/s; wy = 0xFF00 = -256 -> -15.625 °/s;
# wz = 0x7FFF = 32767 -> 1999.939 °/s.
GYRO = _packet(0x52, bytes([0x00, 0x04, 0x00, 0xFF, 0xFF, 0x7F, 0xC4, 0x09]))
# Angle: roll = 0x2000 = 8192 -> 45°; pitch = 0xC000 = -16384 -> -90°; yaw = 0x8000 -> -180°.
ANGLE = _packet(0x53, bytes([0x00, 0x20, 0x00, 0xC0, 0x00, 0x80, 0x00, 0x00]))
EXPECTED = (
    G,
    -G,
    8 * G,
    62.5 * DEG,
    -15.625 * DEG,
    32767 / 32768 * 2000 * DEG,
    45 * DEG,
    -90 * DEG,
    -180 * DEG,
)


def test_witmotion_documented_layout() -> None:
    assert ACC.hex(" ") == "55 51 00 08 00 f8 00 40 c4 09 " + f"{sum(ACC[:10]) & 0xFF:02x}"
    p = WitMotionProtocol(output_rate_hz=200)
    got = p.feed(ACC + GYRO + ANGLE, 2.0)
    assert len(got) == 1
    assert got[0].values == pytest.approx(EXPECTED, rel=1e-12)
    assert (got[0].counter, got[0].device_time_s) == (0, 0.0)
    assert [c.unit for c in p.channels] == ["g"] * 3 + ["deg/s"] * 3 + ["deg"] * 3
    # The encoder produces the same bytes (temperature 25.00 °C, version 0).
    assert WitMotionProtocol().encode(got[0]) == ACC + GYRO + ANGLE


def test_witmotion_cycles_gaps_and_other_packets() -> None:
    mag = _packet(0x54, bytes(8))
    cycle = ACC + GYRO + ANGLE + mag  # a WT901 also sends the magnetometer (ignored)
    broken = bytearray(cycle)
    broken[2 * 11 + 4] ^= 0xFF  # this cycle's angle packet fails its checksum
    data = cycle + cycle + bytes(broken) + cycle + cycle
    p = WitMotionProtocol(output_rate_hz=100)
    got = _feed_split(p, data, 2)
    assert [f.counter for f in got] == [0, 1, 3, 4]
    assert [f.device_time_s for f in got] == pytest.approx([0.0, 0.01, 0.03, 0.04])
    s = p.stats
    assert s.checksum_failures == 1 and s.incomplete == 1
    assert s.sequence_gaps == 1 and s.frames_missing == 1
    assert s.ignored == 5  # one magnetometer packet per cycle, all intact
    assert s.bytes_discarded == 11


def test_witmotion_time_packet_sets_device_time() -> None:
    # 2024-03-05 10:20:30.250 : YY=24 MM=3 DD=5 hh=10 mm=20 ss=30 ms=250 (0x00FA)
    time_packet = _packet(0x50, bytes([24, 3, 5, 10, 20, 30, 0xFA, 0x00]))
    got = WitMotionProtocol().feed(time_packet + ACC + GYRO + ANGLE, 0.0)
    assert got[0].device_time_s == pytest.approx(1709634030.25)


def test_witmotion_never_mixes_two_cycles() -> None:
    # Cycle 1 loses its angle, cycle 2 its acceleration and rate: the parser must not join
    # cycle 1's acceleration and rate with cycle 2's angle.
    data = ACC + GYRO + b"\x00" * 11 + b"\x00" * 22 + ANGLE + ACC + GYRO + ANGLE
    got = WitMotionProtocol().feed(data, 0.0)
    assert len(got) == 1


def test_the_arrival_rate_comes_from_the_frames_that_came_least_late() -> None:
    # a correct 200 Hz device whose first frame came 50 ms late (a loaded machine): the first
    # and last frames alone read 220 Hz (`tremorlab record` said 212 Hz in a CI run); after a
    # 0.1 s backlog, 245 Hz; USB's 16 ms packets read 195 Hz
    from tremorlab.devices.frames import arrival_rate_hz

    rng = np.random.default_rng(0)
    k = np.arange(110)
    t = k / 200.0
    cases = {
        "first late": np.where(k == 0, 0.05, t),
        "backlog": np.where(t < 0.1, 0.1, t),
        "usb packets": np.ceil(t / 0.016) * 0.016,
        "jitter": t + rng.exponential(0.004, k.size),
    }
    for name, host in cases.items():
        frames = [Frame(int(c), 0.0, float(h), ()) for c, h in zip(k, host, strict=True)]
        assert arrival_rate_hz(frames) == pytest.approx(200.0, rel=0.005), name
    with pytest.raises(ValueError, match="does not advance"):
        arrival_rate_hz([Frame(3, 0.0, 1.0, ()), Frame(3, 0.0, 2.0, ())])
