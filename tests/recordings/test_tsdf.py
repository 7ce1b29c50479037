import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import PARADIGMA_PREPARED, PARADIGMA_RAW
from tremorlab.errors import RecordingError
from tremorlab.recordings import Recording, read_recording, write_recording


def test_reads_paradigma_prepared(paradigma: Recording) -> None:
    assert paradigma.n_samples == 72947
    assert paradigma.fs_hz == pytest.approx(99.82, abs=0.01)
    assert [c.kind for c in paradigma.channels] == ["acc"] * 3 + ["gyro"] * 3
    raw = np.fromfile(PARADIGMA_PREPARED.parent / "imu_values.bin", "<f8").reshape(-1, 6)
    np.testing.assert_allclose(paradigma.display_samples(), raw)
    assert paradigma.start_time is not None and paradigma.start_time.year == 2021


def test_reads_paradigma_raw_with_scale_factors_and_time_deltas(paradigma: Recording) -> None:
    raw = read_recording(PARADIGMA_RAW)
    assert raw.n_samples == paradigma.n_samples
    assert raw.fs_hz == pytest.approx(paradigma.fs_hz, rel=1e-6)
    # the prepared gyroscope is the raw one (scale factor applied), up to an axis sign flip
    np.testing.assert_allclose(
        np.abs(raw.display_samples()[:, 3:]), np.abs(paradigma.display_samples()[:, 3:]), atol=1e-6
    )


def test_directory_and_zip_forms(tmp_path: Path, paradigma: Recording) -> None:
    assert read_recording(PARADIGMA_PREPARED.parent).n_samples == paradigma.n_samples
    archive = tmp_path / "upload.zip"
    with zipfile.ZipFile(archive, "w") as z:
        for f in PARADIGMA_PREPARED.parent.iterdir():
            z.write(f, f"some/dir/{f.name}")
    assert read_recording(archive).n_samples == paradigma.n_samples


def test_round_trip(tmp_path: Path, paradigma: Recording) -> None:
    part = paradigma.slice_time(0, 10)
    meta = write_recording(part, tmp_path / "out")
    back = read_recording(meta)
    np.testing.assert_allclose(back.samples, part.samples, rtol=1e-12)
    assert back.fs_hz == pytest.approx(part.fs_hz, rel=1e-9)


def test_bad_tsdf(tmp_path: Path) -> None:
    d = tmp_path / "t"
    shutil.copytree(PARADIGMA_PREPARED.parent, d)
    (d / "imu_values.bin").write_bytes((d / "imu_values.bin").read_bytes()[:1000])
    with pytest.raises(
        RecordingError, match="imu_values.bin holds 1000 bytes but its metadata declares 72947 rows"
    ):
        read_recording(d / "imu_meta.json")
    (d / "imu_meta.json").write_text("{not json", encoding="utf-8")
    with pytest.raises(RecordingError, match="imu_meta.json is not valid JSON"):
        read_recording(d / "imu_meta.json")
    meta = json.loads(PARADIGMA_PREPARED.read_text())
    del meta["rows"]
    (d / "imu_meta.json").write_text(json.dumps(meta), encoding="utf-8")
    with pytest.raises(RecordingError, match="imu_meta.json is not valid TSDF metadata"):
        read_recording(d / "imu_meta.json")
    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"PK\x03\x04 this is not a zip")
    with pytest.raises(RecordingError, match="junk.zip is not a readable zip archive"):
        read_recording(junk)


def test_size_limit_is_enforced_before_reading(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match=r"imu is 3.9 MiB, over the 1.0 MiB limit"):
        read_recording(PARADIGMA_PREPARED.parent, max_bytes=2**20)


def _tsdf_naming(tmp_path: Path, values_name: str) -> Path:
    """A TSDF directory ``t`` whose value binary is given by ``values_name`` in its metadata."""
    d = tmp_path / "t"
    shutil.copytree(PARADIGMA_PREPARED.parent, d)
    meta = json.loads(PARADIGMA_PREPARED.read_text())
    meta["sensors"][1]["file_name"] = values_name
    (d / "imu_meta.json").write_text(json.dumps(meta), encoding="utf-8")
    return d


@pytest.mark.parametrize("how", ["absolute", "relative"])
def test_a_binary_outside_the_metadata_folder_is_not_read(tmp_path: Path, how: str) -> None:
    # any file of the right size would otherwise become the samples (an upload's are
    # downloadable again as CSV): a file of the server, named by an uploaded zip
    secret = tmp_path / "secret.bin"
    shutil.copy(PARADIGMA_PREPARED.parent / "imu_values.bin", secret)
    name = str(secret) if how == "absolute" else "../secret.bin"
    d = _tsdf_naming(tmp_path, name)
    (d / "imu_values.bin").unlink()
    with pytest.raises(RecordingError, match="is not in the folder of its metadata"):
        read_recording(d)
    archive = tmp_path / "upload.zip"
    with zipfile.ZipFile(archive, "w") as z:
        for f in d.iterdir():
            z.write(f, f.name)
    with pytest.raises(RecordingError, match="is not in the folder of its metadata"):
        read_recording(archive)


@pytest.mark.parametrize(
    ("rows", "declared"),
    [
        (100, "100 rows of 1 64-bit values (800 bytes)"),
        (72950, "72950 rows of 1 64-bit values (583600 bytes)"),  # read "569.9 KiB" twice
        (10**12, "(8000000000000 bytes)"),
    ],
)
def test_declared_rows_must_match_the_binaries(tmp_path: Path, rows: int, declared: str) -> None:
    # fewer rows than the binaries hold were read as a shorter recording without a word;
    # a huge count was refused as "does not match its metadata ()"
    d = tmp_path / "t"
    shutil.copytree(PARADIGMA_PREPARED.parent, d)
    meta = json.loads(PARADIGMA_PREPARED.read_text())
    meta["rows"] = rows
    (d / "imu_meta.json").write_text(json.dumps(meta), encoding="utf-8")
    with pytest.raises(RecordingError) as err:
        read_recording(d)
    assert str(err.value).startswith("the TSDF binary imu_time.bin holds 583576 bytes but its ")
    assert declared in str(err.value)


@pytest.mark.parametrize(
    "factors", [[1, 1, 1, 1, 1, "a"], [1, 1, 1, 1, 1, None], 5, [[1]] * 6], ids=str
)
def test_scale_factors_must_be_a_list_of_numbers(tmp_path: Path, factors: object) -> None:
    # "a", 5 and [[1]]*6 were bare ValueError/TypeError tracebacks (a 500 on upload); null
    # became NaN samples without a word
    d = tmp_path / "t"
    shutil.copytree(PARADIGMA_PREPARED.parent, d)
    meta = json.loads(PARADIGMA_PREPARED.read_text())
    meta["sensors"][1]["scale_factors"] = factors
    (d / "imu_meta.json").write_text(json.dumps(meta), encoding="utf-8")
    with pytest.raises(RecordingError, match=r"imu_values.bin: scale factors must be a list of"):
        read_recording(d)


def test_a_folder_that_is_no_tsdf_recording_is_named_as_such(tmp_path: Path) -> None:
    # before: a folder of other files (tremorlab report /tmp) was sized whole and refused as
    # "tmp is 5.5 GiB, over the limit" instead of as no recording
    other = tmp_path / "downloads"
    other.mkdir()
    (other / "big.bin").write_bytes(b"\0" * 4096)
    with pytest.raises(RecordingError, match=r"downloads must hold exactly one \*_meta.json"):
        read_recording(other, max_bytes=1024)


@pytest.mark.parametrize("metas", [0, 2])
def test_a_zip_without_one_metadata_file_is_named_as_the_zip(tmp_path: Path, metas: int) -> None:
    # before: "tremorlab-tsdf-si7qk_fb must hold exactly one ...", the temporary folder the
    # archive was unpacked into, a name the uploader never saw
    archive = tmp_path / "session3.zip"
    with zipfile.ZipFile(archive, "w") as z:
        z.writestr("notes.txt", "no recording here")
        for i in range(metas):
            z.write(PARADIGMA_PREPARED, f"part{i}_meta.json")
    with pytest.raises(
        RecordingError,
        match=rf"^session3\.zip must hold exactly one \*_meta\.json TSDF metadata file, "
        rf"found {metas}$",
    ):
        read_recording(archive)


def test_a_zip_of_two_recordings_is_refused_not_read_as_one_of_them(tmp_path: Path) -> None:
    """Unpacked flat, the second recording's files overwrote the first's: the zip of the
    prepared and the raw recording (each in its folder) read as the raw one without a word."""
    archive = tmp_path / "two.zip"
    with zipfile.ZipFile(archive, "w") as z:
        for folder, src in (("prepared", PARADIGMA_PREPARED), ("raw", PARADIGMA_RAW)):
            for f in src.parent.iterdir():
                if f.is_file():
                    z.write(f, f"{folder}/{f.name}")
    with pytest.raises(
        RecordingError, match=r"^two\.zip holds more than one file named imu_meta\.json"
    ):
        read_recording(archive)


@pytest.mark.parametrize("factors", [[1000], [0.001]], ids=str)
def test_a_time_binary_with_scale_factors_is_refused(tmp_path: Path, factors: object) -> None:
    # before: ignored, so integer ticks with a factor gave a wrong rate without a word
    d = tmp_path / "t"
    shutil.copytree(PARADIGMA_PREPARED.parent, d)
    meta = json.loads(PARADIGMA_PREPARED.read_text())
    (time,) = [s for s in meta["sensors"] if s["channels"] == ["time"]]
    time["scale_factors"] = factors
    (d / "imu_meta.json").write_text(json.dumps(meta), encoding="utf-8")
    with pytest.raises(RecordingError, match=r"imu_time.bin: its time channel has scale factors"):
        read_recording(d)
