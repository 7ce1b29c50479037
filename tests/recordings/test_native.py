"""The native .tlrec format: round trip, gaps as NaN rows, recovery of torn and damaged files."""

import math
from datetime import UTC, datetime
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from tremorlab.errors import RecordingError
from tremorlab.recordings import (
    Channel,
    NativeWriter,
    Recording,
    detect_format,
    native,
    read_native,
    read_recording,
    write_recording,
)
from tremorlab.recordings.native import NATIVE_MAGIC, read_native_frames

CHANNELS = (
    Channel("acc_x", "m/s²", "acc"),
    Channel("acc_y", "g", "acc"),
    Channel("gyro_z", "deg/s", "gyro"),
)


def _rows(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(0, 3, (n, len(CHANNELS)))


def _write(path: Path, counters: list[int], values: np.ndarray, *, block: int = 0) -> None:
    """Rows appended one by one; a block is written every ``block`` rows (0: one at close)."""
    with NativeWriter(path, CHANNELS, 100.0, device={"protocol": "tlb"}) as w:
        for k, (c, v) in enumerate(zip(counters, values, strict=True)):
            w.append(c, c / 100, 1000.0 + c / 100, v.tolist())
            if block and (k + 1) % block == 0:
                w.flush()


def test_round_trip_with_a_gap_as_nan_rows(tmp_path: Path) -> None:
    path = tmp_path / "a.tlrec"
    counters = [*range(10, 20), *range(23, 30)]  # 20, 21, 22 were lost
    values = _rows(len(counters))
    _write(path, counters, values)
    rec = read_native(path)
    assert rec.fs_hz == 100.0
    assert rec.channels == CHANNELS
    assert rec.n_samples == 20
    np.testing.assert_array_equal(rec.samples[:10], values[:10])
    assert np.isnan(rec.samples[10:13]).all()
    np.testing.assert_array_equal(rec.samples[13:], values[10:])
    m = rec.metadata
    assert (m["frames"], m["missing_samples"], m["first_counter"]) == (17, 3, 10)
    assert m["device"] == {"protocol": "tlb"}
    assert m["recovery"] == {"damaged_blocks": 0, "torn_tail_bytes": 0}
    frames = read_native_frames(path)
    np.testing.assert_array_equal(frames.counter, counters)
    np.testing.assert_allclose(frames.host_time_s, 1000.0 + np.array(counters) / 100)


def test_a_torn_tail_is_cut_off_at_every_offset(tmp_path: Path) -> None:
    path = tmp_path / "full.tlrec"
    values = _rows(9, 1)
    _write(path, list(range(9)), values, block=3)
    data = path.read_bytes()
    block_bytes = 12 + 3 * (24 + 8 * len(CHANNELS))
    last = len(data) - block_bytes
    for cut in range(last, len(data)):
        torn = tmp_path / f"cut{cut}.tlrec"
        torn.write_bytes(data[:cut])
        d = read_native_frames(torn)
        assert d.counter.tolist() == list(range(6)), cut
        np.testing.assert_array_equal(d.values, values[:6])
        assert d.torn_tail_bytes == cut - last
        torn.unlink()
    assert read_native_frames(path).counter.tolist() == list(range(9))


def test_garbage_and_damaged_blocks(tmp_path: Path) -> None:
    path = tmp_path / "d.tlrec"
    values = _rows(12, 2)
    _write(path, list(range(12)), values, block=3)
    data = bytearray(path.read_bytes())
    block_bytes = 12 + 3 * (24 + 8 * len(CHANNELS))
    second = len(data) - 3 * block_bytes
    data[second + 40] ^= 0xFF  # one flipped bit pattern inside the second block's rows
    data += b"TLBK\x05\x00\x00\x00garbage"  # a half-written block header and noise
    path.write_bytes(bytes(data))
    d = read_native_frames(path)
    assert d.counter.tolist() == [0, 1, 2, 6, 7, 8, 9, 10, 11]
    assert d.damaged_blocks == 1
    assert d.torn_tail_bytes == len(b"TLBK\x05\x00\x00\x00garbage")
    rec = read_native(path)
    assert np.isnan(rec.samples[3:6]).all() and rec.metadata["missing_samples"] == 3


def test_a_counter_reset_starts_a_segment(tmp_path: Path) -> None:
    path = tmp_path / "r.tlrec"
    _write(path, [5, 6, 7, 0, 1], _rows(5, 3))
    rec = read_native(path)
    assert rec.n_samples == 5
    assert rec.metadata["discontinuities"] == [
        {"at_sample": 3, "counter_before": 7, "counter_after": 0}
    ]


def test_refusals(tmp_path: Path) -> None:
    path = tmp_path / "x.tlrec"
    _write(path, [0, 1], _rows(2))
    with pytest.raises(RecordingError, match="never overwritten"):
        NativeWriter(path, CHANNELS, 100.0)
    with pytest.raises(RecordingError, match="expected 3 values per frame but found 2"):
        NativeWriter(tmp_path / "y.tlrec", CHANNELS, 100.0).append(0, 0.0, 0.0, [1.0, 2.0])
    damaged = bytearray(path.read_bytes())
    damaged[15] ^= 0x20
    (tmp_path / "h.tlrec").write_bytes(bytes(damaged))
    with pytest.raises(RecordingError, match="damaged header"):
        read_native(tmp_path / "h.tlrec")
    (tmp_path / "n.tlrec").write_bytes(b"not a recording at all")
    with pytest.raises(RecordingError, match="not a TremorLab native recording"):
        read_native(tmp_path / "n.tlrec")
    (tmp_path / "t.tlrec").write_bytes(path.read_bytes()[:20])
    with pytest.raises(RecordingError, match="ends inside its header"):
        read_native(tmp_path / "t.tlrec")
    NativeWriter(tmp_path / "e.tlrec", CHANNELS, 100.0).close()
    with pytest.raises(RecordingError, match="holds no complete frame"):
        read_native(tmp_path / "e.tlrec")


def test_rows_reach_the_disk_within_the_flush_interval(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # on a fake clock: before, on the real one, a 50 ms preemption between the writer's creation
    # and the first append made that append flush, and "buffered" failed
    now = [100.0]
    monkeypatch.setattr(native, "time", SimpleNamespace(monotonic=lambda: now[0]))
    path = tmp_path / "live.tlrec"
    w = NativeWriter(path, CHANNELS, 100.0, flush_interval_s=0.05)
    w.append(0, 0.0, 0.0, [1.0, 2.0, 3.0])
    assert read_native_frames(path).counter.size == 0  # buffered, less than 0.05 s old
    now[0] += 0.04
    w.poll()
    assert read_native_frames(path).counter.size == 0  # not yet due
    now[0] += 0.02
    w.poll()  # no new frame came: poll writes what waits
    assert read_native_frames(path).counter.tolist() == [0]
    now[0] += 0.06
    w.append(1, 0.01, 0.0, [1.0, 2.0, 3.0])  # the append itself syncs once the interval passed
    assert read_native_frames(path).counter.tolist() == [0, 1]
    w.close()
    assert w.n_blocks == 2 and w.n_rows == 2


def test_readers_dispatch_and_edf_export(tmp_path: Path) -> None:
    path = tmp_path / "s.tlrec"
    values = _rows(500, 4)
    start = datetime(2026, 1, 31, 10, 0, tzinfo=UTC)
    with NativeWriter(path, CHANNELS, 100.0, start_time=start) as w:
        w.append_block(np.arange(500), np.arange(500) / 100, np.full(500, math.nan), values)
    assert detect_format(path) == "native"
    renamed = tmp_path / "s.bin"
    renamed.write_bytes(path.read_bytes())
    assert detect_format(renamed) == "native"  # by its first bytes
    assert path.read_bytes().startswith(NATIVE_MAGIC)
    rec = read_recording(path)
    assert rec.start_time == start
    np.testing.assert_array_equal(rec.samples, values)
    edf = write_recording(rec, tmp_path / "s.edf")
    back = read_recording(edf)
    assert back.channel_names == rec.channel_names
    step = (values.max(axis=0) - values.min(axis=0)) / 2**15
    np.testing.assert_allclose(back.samples, values, atol=float(step.max()) * 1.01)
    # and a Recording written as .tlrec reads back exactly
    again = write_recording(
        Recording(values, 250.0, CHANNELS, metadata={"subject": "P01"}), tmp_path / "w.tlrec"
    )
    rec2 = read_recording(again)
    np.testing.assert_array_equal(rec2.samples, values)
    assert rec2.fs_hz == 250.0 and rec2.metadata["subject"] == "P01"
