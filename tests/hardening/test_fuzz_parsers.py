"""Every frame parser fuzzed with random and mutated byte streams, cut into random chunks.

The IMU protocols (``tlb``, ``csv``, ``witmotion``) and the ScienceMode2 packet parser of the
stimulator driver. Whatever the bytes: no exception escapes ``feed``, what comes out is
well-formed, and the counters stay consistent with what went in:

- ``bytes_in`` is every byte fed; ``frames_good`` is every frame returned;
- every byte is accounted for (``tlb``: 38 per good frame + discarded + pending; ``csv``: the
  good lines hold at least 16 bytes each, nothing else is left; ``witmotion``: whole 11-byte
  packets, at least three per frame);
- the partial frame held back is shorter than a frame (a line for ``csv``);
- a gap counts at least one missing frame, a resync at least one discarded byte;
- the frames do not depend on how the stream was cut into chunks.
"""

import math
from collections import Counter
from typing import Any

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from tests.hardening.fuzzing import MutationOps, bounded, fuzz, mutate, mutations
from tremorlab.devices.frames import Frame, FrameProtocol
from tremorlab.devices.protocols import (
    TLB_FRAME_BYTES,
    CsvProtocol,
    TlbProtocol,
    WitMotionProtocol,
    make_protocol,
)
from tremorlab.fes.stimulators.sciencemode2 import (
    Command,
    Packet,
    PacketParser,
    ParseError,
    encode_packet,
)

OUT: Counter[str] = Counter()


def _clean_stream(name: str, n: int, seed: int) -> bytes:
    """``n`` valid frames of protocol ``name`` (seeded values, counting counters)."""
    enc = _parser(name, {})
    rng = np.random.default_rng(seed)
    k = len(enc.channels)
    vals = rng.normal(0, 3, (n, k)).astype(np.float32).astype(np.float64)
    return b"".join(enc.encode(Frame(i, i * 0.01, math.nan, tuple(vals[i]))) for i in range(n))


def _parser(name: str, options: dict[str, Any]) -> FrameProtocol:
    return make_protocol(name, **options)


CSV_OPTIONS = st.fixed_dictionaries(
    {},
    optional={
        "require_checksum": st.sampled_from([None, True, False]),
        "extra_channels": st.sampled_from([(), (("emg", "mV"),)]),
        "acc_unit": st.sampled_from(["m/s²", "g", "mg"]),
        "max_line_bytes": st.integers(16, 600),
    },
)


def _chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    out, last = [], 0
    for p in [*points, len(data)]:
        out.append(data[last:p])
        last = p
    return out


def _feed_all(p: FrameProtocol, chunks: list[bytes]) -> list[Frame]:
    frames: list[Frame] = []
    for chunk in chunks:
        frames += p.feed(chunk, 0.0)
    return frames


def _check(p: FrameProtocol, frames: list[Frame], fed: int) -> None:
    s = p.stats
    assert s.bytes_in == fed
    assert s.frames_good == len(frames)
    for f in frames:
        assert isinstance(f.counter, int) and isinstance(f.device_time_s, float)
        assert len(f.values) == len(p.channels)
    assert s.frames_missing >= s.sequence_gaps and s.resyncs <= s.bytes_discarded
    pending = p.pending_bytes
    if isinstance(p, TlbProtocol):
        assert pending < TLB_FRAME_BYTES
        good = TLB_FRAME_BYTES * s.frames_good
        assert s.bytes_in == good + s.bytes_discarded + s.bytes_ignored + pending
        # (a late frame, dropped, is the only unit tlb ignores)
        assert s.ignored == 0 and s.bytes_ignored == TLB_FRAME_BYTES * s.late_frames
    elif isinstance(p, CsvProtocol):
        assert pending <= p.max_line_bytes
        good = s.bytes_in - s.bytes_discarded - s.bytes_ignored - pending
        assert good >= 16 * s.frames_good and (good == 0) == (s.frames_good == 0)
        assert s.bytes_ignored >= s.ignored
    elif isinstance(p, WitMotionProtocol):
        assert pending < 11
        packets = s.bytes_in - s.bytes_discarded - pending
        assert packets % 11 == 0 and packets >= 33 * s.frames_good
        assert s.bytes_ignored == 11 * s.ignored


def _run(name: str, options: dict[str, Any], data: bytes, cuts: list[int]) -> None:
    def case() -> bool:
        whole = _parser(name, options)
        frames_whole = _feed_all(whole, [data])
        _check(whole, frames_whole, len(data))
        split = _parser(name, options)
        frames_split = _feed_all(split, _chunks(data, cuts))
        _check(split, frames_split, len(data))
        chunk_free = not isinstance(split, CsvProtocol) or all(
            len(line) < split.max_line_bytes for line in data.split(b"\n")
        )
        if chunk_free:  # an overlong CSV line is cut where the chunks end: not comparable
            assert [(f.counter, f.values) for f in frames_split] == [
                (f.counter, f.values) for f in frames_whole
            ]
            assert split.stats == whole.stats
        split.reset()
        assert split.pending_bytes == 0
        _check(split, frames_split, len(data))
        return bool(frames_whole)

    decoded = bounded(case)
    OUT[f"{name} {'frames' if decoded else 'no frames'}"] += 1


@fuzz(300, OUT, ("csv no frames", "tlb no frames", "witmotion no frames"))
@given(
    name=st.sampled_from(["tlb", "csv", "witmotion"]),
    data=st.binary(max_size=3000),
    cuts=st.lists(st.integers(0, 4000), max_size=12),
    options=CSV_OPTIONS,
)
def test_random_streams(name: str, data: bytes, cuts: list[int], options: dict[str, Any]) -> None:
    _run(name, options if name == "csv" else {}, data, cuts)


@fuzz(600, OUT, ("csv frames", "tlb frames", "witmotion frames"))
@given(
    name=st.sampled_from(["tlb", "csv", "witmotion"]),
    n=st.integers(1, 60),
    seed=st.integers(0, 9),
    ops=mutations(10),
    cuts=st.lists(st.integers(0, 4000), max_size=12),
    options=CSV_OPTIONS,
)
def test_mutated_streams(
    name: str, n: int, seed: int, ops: MutationOps, cuts: list[int], options: dict[str, Any]
) -> None:
    opts = options if name == "csv" else {}
    if name == "csv" and opts.get("extra_channels"):
        opts = {**opts, "extra_channels": ()}  # the clean stream has the 6 IMU fields only
    data = mutate(_clean_stream(name, n, seed), ops)
    _run(name, opts, data, cuts)


@fuzz(200, OUT, ("csv frames", "tlb frames", "witmotion frames"))
@given(
    name=st.sampled_from(["tlb", "csv", "witmotion"]),
    n=st.integers(1, 40),
    junk=st.lists(st.tuples(st.integers(0, 10_000), st.binary(min_size=1, max_size=40))),
    cuts=st.lists(st.integers(0, 4000), max_size=12),
)
def test_clean_streams_with_garbage_between_frames(
    name: str, n: int, junk: list[tuple[int, bytes]], cuts: list[int]
) -> None:
    data = bytearray(_clean_stream(name, n, 1))
    for pos, blob in junk:
        data[pos % (len(data) + 1) : pos % (len(data) + 1)] = blob
    _run(name, {}, bytes(data), cuts)


def _check_sciencemode(p: PacketParser, items: list[Packet | ParseError]) -> None:
    assert p.packets == sum(isinstance(i, Packet) for i in items)
    assert p.errors == sum(isinstance(i, ParseError) for i in items)
    for i in items:
        if isinstance(i, Packet):
            assert 0 <= i.number <= 255 and 0 <= i.command <= 255
        else:
            assert i.reason


def _run_sciencemode(data: bytes, cuts: list[int]) -> None:
    def case() -> bool:
        whole = PacketParser()
        items = whole.feed(data)
        _check_sciencemode(whole, items)
        split = PacketParser()
        items_split: list[Packet | ParseError] = []
        for chunk in _chunks(data, cuts):
            items_split += split.feed(chunk)
        _check_sciencemode(split, items_split)
        assert items_split == items
        return any(isinstance(i, Packet) for i in items)

    decoded = bounded(case)
    OUT["packets" if decoded else "no packets"] += 1


@fuzz(300, OUT, ("no packets",))
@given(data=st.binary(max_size=2000), cuts=st.lists(st.integers(0, 3000), max_size=10))
def test_sciencemode2_random_bytes(data: bytes, cuts: list[int]) -> None:
    _run_sciencemode(data, cuts)


@fuzz(400, OUT, ("packets", "no packets"))
@given(
    packets=st.lists(
        st.tuples(
            st.integers(0, 255),
            st.sampled_from(list(Command)),
            st.lists(st.integers(0, 255), max_size=30),
        ),
        min_size=1,
        max_size=20,
    ),
    ops=st.one_of(st.just([]), mutations(8)),
    cuts=st.lists(st.integers(0, 3000), max_size=10),
)
def test_sciencemode2_mutated_packets(
    packets: list[tuple[int, Command, list[int]]], ops: MutationOps, cuts: list[int]
) -> None:
    clean = b"".join(encode_packet(n, int(c), d) for n, c, d in packets)
    data = mutate(clean, ops) if ops else clean
    _run_sciencemode(data, cuts)
    if not ops:  # intact packets all come back, in order
        got = [i for i in PacketParser().feed(clean) if isinstance(i, Packet)]
        assert [(p.number, p.command, list(p.data)) for p in got] == [
            (n, int(c), d) for n, c, d in packets
        ]
