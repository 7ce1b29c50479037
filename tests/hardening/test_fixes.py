"""One test per bug the fuzzing and fault tests found, at the smallest scale that shows it."""

import io
import json
import struct
import warnings
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import PARADIGMA
from tremorlab.errors import RecordingError, excerpt
from tremorlab.recordings import Channel, NativeWriter, Recording, read_recording
from tremorlab.recordings.model import SIOverflowError
from tremorlab.recordings.native import NATIVE_MAGIC
from tremorlab.store.recordings import clean_original_name

CHANNELS = [Channel("acc_x", "m/s²", "acc")]


def test_excerpt_keeps_a_quoted_fragment_on_one_printable_line() -> None:
    assert excerpt("a\rb\x00c\u2028d") == "a\\rb\\x00c\\u2028d"
    assert excerpt("x" * 100, 10) == "x" * 9 + "…"


def test_a_csv_header_with_a_control_character_is_refused_in_one_line(tmp_path: Path) -> None:
    # (a carriage return is a line end: classic Mac files end their lines in one)
    path = tmp_path / "r.csv"
    path.write_bytes(b"0\x0b0\n1\n")
    with pytest.raises(RecordingError) as err:
        read_recording(path)
    assert str(err.value) == (
        "column 1 '0\\x0b0' is not of the form name[unit] (such as acc_x[g], gyro_z[deg/s], "
        "emg_ecr[mV])"
    )


def test_values_that_overflow_in_si_are_refused_as_such() -> None:
    # before, left as inf for check_finite, which called them "infinite": the file held 1e308
    values = np.array([[1.0], [1e308], [-1e308]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no RuntimeWarning raised on the way
        with pytest.raises(SIOverflowError) as err:
            Recording.from_display_units(values, 100.0, [Channel.parse("a", "g")])
    assert str(err.value) == (
        "sample 1 (0.010 s) holds 1e+308 g in a, too large to convert to m/s² (2 such samples)"
    )
    assert isinstance(err.value, RecordingError) and err.value.sample == 1


def _zip_of_paradigma() -> bytes:
    d = PARADIGMA / "1.prepared_data" / "imu"
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("imu_meta.json", (d / "imu_meta.json").read_bytes())
        z.writestr("imu_time.bin", (d / "imu_time.bin").read_bytes()[:8000])
    return buf.getvalue()


def test_a_zip_with_damaged_compressed_data_is_a_recording_error(tmp_path: Path) -> None:
    data = bytearray(_zip_of_paradigma())
    start = data.index(b"imu_time.bin") + len(b"imu_time.bin")  # the member's deflate data
    data[start + 10 : start + 40] = b"\xff" * 30
    path = tmp_path / "damaged.zip"
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=r"^damaged\.zip (is not a readable zip|could not)"):
        read_recording(path)


def test_a_zip_member_name_that_is_not_utf8_is_a_recording_error(tmp_path: Path) -> None:
    # found by atheris (2026-12-23): a local file header flagged UTF-8 whose name is not; before,
    # zipfile's UnicodeDecodeError escaped the reader
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as archive:
        archive.writestr("x_meta.json", b"{}")
    data = bytearray(buf.getvalue())
    assert data[:4] == b"PK\x03\x04"  # the local header: its flags at 6, its name at 30
    data[6:8] = struct.pack("<H", struct.unpack_from("<H", data, 6)[0] | 0x800)
    data[30:32] = b"\xcf\x28"  # not UTF-8
    path = tmp_path / "names.zip"
    path.write_bytes(bytes(data))
    with pytest.raises(
        RecordingError,
        match=r"^names\.zip could not be unpacked: a damaged zip archive\? \(a file name in it "
        r"is not valid UTF-8\)$",
    ):
        read_recording(path)


def test_a_zip_member_without_a_name_is_left_out(tmp_path: Path) -> None:
    # found by atheris (2026-12-25): a member whose name is empty; before, zipfile's is_dir()
    # raised IndexError out of the reader. It is no file of the recording: left out, as a
    # hidden file is, and the recording reads
    path = tmp_path / "nameless.zip"
    with zipfile.ZipFile(path, "w") as z:
        for f in sorted((PARADIGMA / "1.prepared_data" / "imu").iterdir()):
            z.write(f, f.name)
        z.writestr(zipfile.ZipInfo(""), b"nameless")
        # names of blanks alone, twice (before: refused as "more than one file named    ")
        z.writestr("a/   ", b"blank")
        z.writestr("b/   ", b"blank")
    with zipfile.ZipFile(path) as z:
        assert [m.filename for m in z.infolist()][-3:] == ["", "a/   ", "b/   "]
    assert read_recording(path).n_samples == 72947


def _native(tmp_path: Path, header: object) -> Path:
    seed = tmp_path / "seed.tlrec"
    with NativeWriter(seed, CHANNELS, 100.0) as w:
        w.append_block(np.arange(5), np.arange(5) / 100, np.arange(5) / 100, np.ones((5, 1)))
    raw = seed.read_bytes()
    (size,) = struct.unpack_from("<I", raw, 8)
    text = json.dumps(header).encode()
    out = tmp_path / "h.tlrec"
    out.write_bytes(
        NATIVE_MAGIC
        + struct.pack("<I", len(text))
        + text
        + struct.pack("<I", zlib.crc32(text))
        + raw[12 + size + 4 :]
    )
    seed.unlink()
    return out


def _good_header(**changes: object) -> dict[str, object]:
    header: dict[str, object] = {
        "format": "tremorlab-native",
        "version": 1,
        "fs_hz": 100.0,
        "channels": [{"name": "acc_x", "unit": "m/s²", "kind": "acc"}],
        "created_utc": "2026-01-01T00:00:00+00:00",
        "metadata": {},
    }
    header.update(changes)
    return header


@pytest.mark.parametrize(
    ("header", "message"),
    [
        ([1, 2], "has a header that is not a JSON object"),
        (_good_header(fs_hz=None), "whose fs_hz is None: expected a positive number"),
        (_good_header(fs_hz=float("nan")), "whose fs_hz is nan"),
        (_good_header(fs_hz=1e300), r"up to 1e\+06"),
        (_good_header(fs_hz=True), "whose fs_hz is True"),
        (_good_header(metadata=None), "whose metadata is not a JSON object"),
        (_good_header(channels=[]), "without a list of channels"),
        (_good_header(channels=[{"name": 3, "unit": "g", "kind": "acc"}]), "header channel"),
    ],
)
def test_native_headers_with_a_valid_crc_but_wrong_content_are_refused(
    tmp_path: Path, header: object, message: str
) -> None:
    with pytest.raises(RecordingError, match=message):
        read_recording(_native(tmp_path, header))


def test_a_damaged_monotonic_time_does_not_crash_the_start_time(tmp_path: Path) -> None:
    path = _native(tmp_path, _good_header(created_monotonic_s=-1e300))
    assert read_recording(path).start_time is not None


def test_gap_filling_is_bounded_per_file(tmp_path: Path) -> None:
    """A file of a few frames cannot make the reader allocate without limit: past the budget a
    gap starts a segment instead of being filled with NaN rows."""
    path = tmp_path / "gaps.tlrec"
    with NativeWriter(path, CHANNELS, 1e6) as w:  # a crafted rate: 600 s would be 6e8 rows
        counters = np.array([0, 1, 500_000_000, 500_000_001])
        w.append_block(counters, counters / 1e6, counters / 1e6, np.ones((4, 1)))
    rec = read_recording(path)
    assert rec.n_samples == 4 and rec.metadata["discontinuities"][0]["at_sample"] == 2
    small = tmp_path / "small-gap.tlrec"
    with NativeWriter(small, CHANNELS, 100.0) as w:  # a real 10 s outage is still filled
        counters = np.array([0, 1, 1001, 1002])
        w.append_block(counters, counters / 100, counters / 100, np.ones((4, 1)))
    assert read_recording(small).n_samples == 1003


@pytest.mark.parametrize(
    ("name", "clean"),
    [
        ("../../etc/passwd.csv", "passwd.csv"),
        ("C:\\Users\\x\\a.edf", "a.edf"),
        ("a\x00b.csv", "a_b.csv"),
        ("..", ""),
        ("/", ""),
        ("x" * 300 + ".csv", "x" * 251 + ".csv"),
    ],
)
def test_uploaded_file_names_are_cleaned(name: str, clean: str) -> None:
    assert clean_original_name(name) == clean


def test_a_keepalive_notices_a_stimulator_that_stopped_answering() -> None:
    """The keep-alive is acknowledged (GetStimulationMode), so a deaf device is noticed even
    while the output stays the same and nothing else is sent."""
    from tremorlab.errors import DeviceError
    from tremorlab.fes.stimulators.emulator import ScienceMode2Emulator
    from tremorlab.fes.stimulators.rehastim2 import RehaStim2

    with ScienceMode2Emulator() as em, RehaStim2(em.port, ack_timeout_s=0.3) as dev:
        dev.start([1, 2], 30.0)
        dev.keepalive()  # answered
        em.set_deaf()
        with pytest.raises(DeviceError, match="no acknowledgement of GET_STIMULATION_MODE"):
            dev.keepalive()
        em.set_deaf(False)
        dev.keepalive()


def test_thread_computations_are_limited_to_their_slots() -> None:
    """With report_isolation = "thread", ten computations at once run at most
    compute.MAX_CONCURRENT at a time (the rest wait)."""
    import threading
    import time

    from tremorlab.api import compute

    running = 0
    most = 0
    lock = threading.Lock()

    def build() -> None:
        nonlocal running, most
        with lock:
            running += 1
            most = max(most, running)
        time.sleep(0.05)
        with lock:
            running -= 1

    threads = [threading.Thread(target=compute.run, args=(build, "thread")) for _ in range(10)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert most == compute.MAX_CONCURRENT


def test_reports_are_computed_in_a_worker_process(tmp_path: Path) -> None:
    """The default isolation computes in another process; its errors come back as raised, and
    a worker that dies fails that request with one sentence, the next one gets a new worker."""
    import os

    from tremorlab.api import compute
    from tremorlab.errors import AnalysisError, RecordingError
    from tremorlab.recordings import write_recording
    from tremorlab.recordings.synthetic import paper_shaped_recording
    from tremorlab.reports import build_report_from_file

    assert compute.run(os.getpid, "process") != os.getpid()
    assert compute.run(os.getpid, "thread") == os.getpid()
    with pytest.raises(RecordingError, match="does not exist"):
        compute.run(build_report_from_file, "process", str(tmp_path / "gone.csv"), None, {}, {})
    with pytest.raises(AnalysisError, match="stopped before it was done"):
        compute.run(os._exit, "process", 3)
    rec, _truth = paper_shaped_recording(seed=7, duration_s=20.0)
    path = write_recording(rec, tmp_path / "paper.edf", fmt="edf")
    result = compute.run(build_report_from_file, "process", str(path), None, {}, {"name": "p"})
    assert abs(result["dominant"]["peak_frequency_hz"] - 6.6) < 0.1


def test_the_errors_with_fields_cross_a_process_boundary_intact() -> None:
    # a report worker process sends its error back pickled: before, these two could not be
    # unpickled (their constructors take more than the message), breaking the worker pool
    import pickle

    from tremorlab.fes.safety import SiteLimitError

    err = pickle.loads(pickle.dumps(SiteLimitError("channel 1: too much", "max_current_ma")))
    assert str(err) == "channel 1: too much" and err.ceiling == "max_current_ma"
    over = SIOverflowError(Channel.parse("acc_x", "g"), 3, 1e308, 1, 100.0)
    back = pickle.loads(pickle.dumps(over))
    assert str(back) == str(over) and back.sample == 3 and back.what == over.what
