"""Every recording reader fuzzed with random and mutated real files.

Seeds: our CSV convention (with a time column, and with ``# fs_hz`` comments), an EDF+ and a
BDF+ written by pyedflib, the ParaDigMa TSDF recording (its prepared float64 form and its raw
int16 form with nested sensor groups, quality flags and ``time_delta_ms``; the first rows of the
real binaries, so a case stays small), as a directory and as a zip, and our native ``.tlrec``
(whole, and with a header whose CRC is right but whose JSON is mutated). Each case goes through
``read_recording`` (what an upload meets) and must end, within a time bound, in a Recording of
consistent shape or a :class:`~tremorlab.errors.TremorLabError` whose text is one sentence:
never another exception, never a hang.
"""

import io
import json
import shutil
import struct
import zipfile
import zlib
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyedflib
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import PARADIGMA
from tests.hardening.fuzzing import MutationOps, fuzz, mutate, mutations, read_outcome
from tests.store.samples import sine_csv
from tremorlab.recordings import NativeWriter, read_recording
from tremorlab.recordings.model import Channel
from tremorlab.recordings.native import NATIVE_MAGIC

ROWS = 400  # rows of the real TSDF binaries kept per seed


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz-readers")


class Case:
    """A fresh file (or directory) per case, in one scratch directory."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.n = 0

    def _fresh(self) -> Path:
        shutil.rmtree(self.root / f"c{self.n}", ignore_errors=True)  # the previous case
        self.n += 1
        d = self.root / f"c{self.n}"
        d.mkdir()
        return d

    def file(self, name: str, data: bytes) -> Path:
        p = self._fresh() / name
        p.write_bytes(data)
        return p

    def directory(self, files: dict[str, bytes]) -> Path:
        d = self._fresh()
        for name, data in files.items():
            (d / name).write_bytes(data)
        return d


@pytest.fixture(scope="module")
def case(work: Path) -> Iterator[Case]:
    yield Case(work)


# --- seeds -----------------------------------------------------------------------------------
def _csv_seeds() -> list[bytes]:
    timed = sine_csv(duration_s=2.0)
    untimed = b"# fs_hz: 100\n# start_time: 2026-01-31T10:00:00Z\n" + sine_csv(
        duration_s=2.0, time_column=False
    )
    return [timed, untimed]


def _edf_seed(tmp: Path, file_type: int, name: str) -> bytes:
    path = tmp / name
    rng = np.random.default_rng(3)
    fs = 100
    headers = [
        {
            "label": label,
            "dimension": unit,
            "sample_frequency": fs if k < 2 else fs // 2,
            "physical_min": -500.0,
            "physical_max": 500.0,
            "digital_min": -32768,
            "digital_max": 32767,
            "transducer": "",
            "prefilter": "",
        }
        for k, (label, unit) in enumerate((("gyro_x", "deg/s"), ("acc_z", "g"), ("emg", "uV")))
    ]
    w = pyedflib.EdfWriter(str(path), 3, file_type=file_type)
    try:
        w.setSignalHeaders(headers)
        w.writeSamples(
            [
                30 * np.sin(np.arange(3 * fs) / 10) + rng.normal(0, 0.1, 3 * fs),
                rng.normal(0, 1, 3 * fs),
                rng.normal(0, 10, 3 * fs // 2),
            ]
        )
        w.writeAnnotation(0.5, 1.0, "rest")
    finally:
        w.close()
    return path.read_bytes()


def _tsdf_seeds() -> list[dict[str, bytes]]:
    """The two ParaDigMa TSDF forms, cut to their first ROWS rows."""
    out = []
    for sub in ("1.prepared_data", "0.raw_data"):
        d = PARADIGMA / sub / "imu"
        meta = json.loads((d / "imu_meta.json").read_text())
        meta["rows"] = ROWS
        files = {"imu_meta.json": json.dumps(meta, indent=1).encode()}
        for group in _sensors(meta):
            bits = int(group["bits"]) // 8 * len(group["channels"])
            files[group["file_name"]] = (d / group["file_name"]).read_bytes()[: ROWS * bits]
        out.append(files)
    return out


def _sensors(meta: dict[str, Any]) -> Iterator[dict[str, Any]]:
    inherited = {k: v for k, v in meta.items() if k != "sensors"}
    for s in meta.get("sensors", []):
        merged = {**inherited, **s}
        if "sensors" in s:
            yield from _sensors(merged)
        else:
            yield merged


def _native_seed(tmp: Path) -> bytes:
    path = tmp / "seed.tlrec"
    chans = [Channel("acc_x", "m/s²", "acc"), Channel("gyro_z", "rad/s", "gyro")]
    rng = np.random.default_rng(5)
    with NativeWriter(path, chans, 100.0, device={"protocol": "tlb"}) as w:
        for block in range(4):
            idx = np.arange(block * 50, block * 50 + 50)
            if block == 2:
                idx = idx + 7  # a sequence gap, filled with NaN rows
            w.append_block(idx, idx / 100.0, idx / 100.0, rng.normal(0, 1, (50, 2)))
    return path.read_bytes()


@pytest.fixture(scope="module")
def seeds(work: Path) -> dict[str, Any]:
    return {
        "csv": _csv_seeds(),
        "edf": _edf_seed(work, pyedflib.FILETYPE_EDFPLUS, "seed.edf"),
        "bdf": _edf_seed(work, pyedflib.FILETYPE_BDFPLUS, "seed.bdf"),
        "tsdf": _tsdf_seeds(),
        "native": _native_seed(work),
    }


def test_the_seeds_read(seeds: dict[str, Any], case: Case) -> None:
    """The unmutated seeds are valid files (else the mutations test little)."""
    for data in seeds["csv"]:
        assert read_recording(case.file("s.csv", data), fs_hz=None).n_samples == 200
    for fmt in ("edf", "bdf"):
        rec = read_recording(case.file(f"s.{fmt}", seeds[fmt]))
        assert rec.samples.shape == (300, 3)
    for files in seeds["tsdf"]:
        rec = read_recording(case.directory(files))
        assert rec.samples.shape == (ROWS, 6)
    assert read_recording(case.file("s.tlrec", seeds["native"])).samples.shape == (207, 2)


# --- CSV ---------------------------------------------------------------------------------------
CSV_OUT: Counter[str] = Counter()


@fuzz(150, CSV_OUT, ("refused",))
@given(data=st.binary(max_size=2048))
def test_random_bytes_as_csv(data: bytes, case: Case) -> None:
    read_outcome(lambda: read_recording(case.file("r.csv", data)), CSV_OUT)


@fuzz(200, CSV_OUT, ("refused",))
@given(
    text=st.text(
        alphabet=st.sampled_from(list("0123456789.,-+eE#:[]_ \n\rnaifgxyz/")), max_size=600
    ),
    fs=st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True)),
)
def test_random_csv_like_text(text: str, fs: float | None, case: Case) -> None:
    read_outcome(lambda: read_recording(case.file("t.csv", text.encode()), fs_hz=fs), CSV_OUT)


@fuzz(250, CSV_OUT, ("read", "refused"))
@given(which=st.integers(0, 1), ops=mutations(), fs=st.sampled_from([None, 100.0, -1.0, 0.0]))
def test_mutated_csv(
    which: int, ops: MutationOps, fs: float | None, seeds: dict[str, Any], case: Case
) -> None:
    data = mutate(seeds["csv"][which], ops, region=(0, 400) if ops[0][2] % 2 else None)
    read_outcome(lambda: read_recording(case.file("m.csv", data), fs_hz=fs), CSV_OUT)


# --- EDF+ / BDF+ -------------------------------------------------------------------------------
EDF_OUT: Counter[str] = Counter()


@fuzz(300, EDF_OUT, ("read", "refused"))
@given(fmt=st.sampled_from(["edf", "bdf"]), ops=mutations(), header=st.booleans())
def test_mutated_edf_and_bdf(
    fmt: str, ops: MutationOps, header: bool, seeds: dict[str, Any], case: Case
) -> None:
    seed: bytes = seeds[fmt]
    n_signals = int(seed[252:256])
    region = (0, 256 * (1 + n_signals)) if header else None  # the ASCII header fields
    data = mutate(seed, ops, region=region)
    read_outcome(lambda: read_recording(case.file(f"m.{fmt}", data)), EDF_OUT)


@fuzz(100, EDF_OUT, ("refused",))
@given(data=st.binary(max_size=1024), fmt=st.sampled_from(["edf", "bdf"]))
def test_random_bytes_as_edf(data: bytes, fmt: str, case: Case) -> None:
    prefix = b"0       " if fmt == "edf" else b"\xffBIOSEMI"
    read_outcome(lambda: read_recording(case.file(f"r.{fmt}", prefix + data)), EDF_OUT)


# --- TSDF (directory and zip) ------------------------------------------------------------------
TSDF_OUT: Counter[str] = Counter()


def _zip(files: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in files.items():
            archive.writestr(name, data)
    return buf.getvalue()


JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=12),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4)
    ),
    max_leaves=12,
)
META_KEYS = (
    "rows",
    "bits",
    "data_type",
    "endianness",
    "channels",
    "units",
    "file_name",
    "scale_factors",
    "start_iso8601",
    "sensors",
)


@fuzz(200, TSDF_OUT, ("read", "refused"))
@given(
    which=st.integers(0, 1),
    edits=st.lists(st.tuples(st.sampled_from(META_KEYS), st.integers(0, 99), JSON), max_size=4),
)
def test_tsdf_metadata_with_wrong_values(
    which: int, edits: list[tuple[str, int, Any]], seeds: dict[str, Any], case: Case
) -> None:
    """Structured: the real metadata with fields replaced by random JSON, at any depth."""
    files = dict(seeds["tsdf"][which])
    meta = json.loads(files["imu_meta.json"])
    for key, where, value in edits:
        targets = [meta, *_nodes(meta)]
        target = targets[where % len(targets)]
        target[key] = value
    files["imu_meta.json"] = json.dumps(meta).encode()
    read_outcome(lambda: read_recording(case.directory(files)), TSDF_OUT)


def _nodes(meta: dict[str, Any]) -> list[dict[str, Any]]:
    out = []
    for s in meta.get("sensors", []) if isinstance(meta.get("sensors"), list) else []:
        if isinstance(s, dict):
            out.append(s)
            out.extend(_nodes(s))
    return out


@fuzz(200, TSDF_OUT, ("read", "refused"))
@given(
    which=st.integers(0, 1),
    target=st.integers(0, 3),
    ops=mutations(),
    as_zip=st.booleans(),
)
def test_mutated_tsdf_files(
    which: int, target: int, ops: MutationOps, as_zip: bool, seeds: dict[str, Any], case: Case
) -> None:
    """Byte mutations of the metadata or of one binary, as a directory or as an upload zip."""
    files = dict(seeds["tsdf"][which])
    name = sorted(files)[target % len(files)]
    files[name] = mutate(files[name], ops)
    if as_zip:
        path = case.file("upload.zip", _zip(files))
        read_outcome(lambda: read_recording(path, max_bytes=50 * 2**20), TSDF_OUT)
    else:
        read_outcome(lambda: read_recording(case.directory(files)), TSDF_OUT)


@fuzz(100, TSDF_OUT, ("refused",))
@given(which=st.integers(0, 1), ops=mutations())
def test_mutated_tsdf_zip_archives(
    which: int, ops: MutationOps, seeds: dict[str, Any], case: Case
) -> None:
    """The zip container itself damaged (its headers, sizes, compressed data)."""
    data = mutate(_zip(seeds["tsdf"][which]), ops)
    read_outcome(lambda: read_recording(case.file("m.zip", data), max_bytes=50 * 2**20), TSDF_OUT)


# --- native .tlrec -----------------------------------------------------------------------------
NATIVE_OUT: Counter[str] = Counter()


@fuzz(200, NATIVE_OUT, ("read", "refused"))
@given(ops=mutations(), header=st.booleans())
def test_mutated_native(ops: MutationOps, header: bool, seeds: dict[str, Any], case: Case) -> None:
    seed: bytes = seeds["native"]
    (size,) = struct.unpack_from("<I", seed, 8)
    data = mutate(seed, ops, region=(0, 16 + size) if header else None)
    read_outcome(lambda: read_recording(case.file("m.tlrec", data)), NATIVE_OUT)


@fuzz(200, NATIVE_OUT, ("read", "refused"))
@given(
    edits=st.lists(
        st.tuples(
            st.sampled_from(
                [
                    *("format", "version", "fs_hz", "channels", "metadata", "created_utc"),
                    *("device", "created_monotonic_s", "values"),
                ]
            ),
            JSON | st.sampled_from([1e9, 1e300, -1.0, 0.0, 1e-300, float("nan")]),
        ),
        min_size=1,
        max_size=3,
    ),
    whole=st.one_of(st.none(), JSON),
    ops=st.one_of(st.none(), mutations(3)),
)
def test_native_headers_with_a_valid_crc(
    edits: list[tuple[str, Any]],
    whole: Any,
    ops: MutationOps | None,
    seeds: dict[str, Any],
    case: Case,
) -> None:
    """Structured: the header JSON changed and its CRC recomputed, so the reader trusts it;
    the blocks after it intact or mutated."""
    seed: bytes = seeds["native"]
    (size,) = struct.unpack_from("<I", seed, 8)
    header = json.loads(seed[12 : 12 + size])
    for key, value in edits:
        header[key] = value
    text = json.dumps(whole if whole is not None else header).encode()
    blocks = seed[12 + size + 4 :]
    if ops is not None:
        blocks = mutate(blocks, ops)
    data = NATIVE_MAGIC + struct.pack("<I", len(text)) + text
    data += struct.pack("<I", zlib.crc32(text)) + blocks
    read_outcome(lambda: read_recording(case.file("h.tlrec", data)), NATIVE_OUT)
