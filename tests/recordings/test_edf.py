from pathlib import Path

import numpy as np
import pyedflib
import pytest

from tremorlab.errors import RecordingError
from tremorlab.recordings import Channel, Recording, read_recording, write_recording
from tremorlab.recordings.synthetic import paper_shaped_recording


@pytest.mark.parametrize("suffix", [".edf", ".bdf"])
def test_round_trip_within_quantisation(tmp_path: Path, suffix: str) -> None:
    rec, _ = paper_shaped_recording(seed=2, duration_s=4.0, fs_hz=1000.0)
    rec = Recording(
        rec.samples,
        rec.fs_hz,
        rec.channels,
        metadata={"annotations": [{"onset_s": 1.5, "duration_s": 0.5, "text": "trial postural"}]},
    )
    path = write_recording(rec, tmp_path / f"x{suffix}")
    back = read_recording(path)
    assert back.fs_hz == 1000.0
    assert [c.name for c in back.channels] == [c.name for c in rec.channels]
    assert [c.unit for c in back.channels] == [c.unit for c in rec.channels]
    bits = 16 if suffix == ".edf" else 24
    span = rec.samples.max(axis=0) - rec.samples.min(axis=0)
    err = np.abs(back.samples - rec.samples).max(axis=0)
    assert np.all(err <= 1.1 * span / 2**bits + 1e-12)
    assert back.metadata["annotations"][0]["text"] == "trial postural"
    assert back.metadata["annotations"][0]["onset_s"] == pytest.approx(1.5)


def test_reads_a_file_written_by_pyedflib_with_mixed_rates(tmp_path: Path) -> None:
    path = tmp_path / "clinic.edf"
    headers: list[dict[str, str | int | float | None]] = [
        {
            "label": "ACC Y",
            "dimension": "g",
            "sample_frequency": 100,
            "physical_min": -4,
            "physical_max": 4,
            "digital_min": -32768,
            "digital_max": 32767,
            "transducer": "",
            "prefilter": "",
        },
        {
            "label": "EMG ECR",
            "dimension": "uV",
            "sample_frequency": 1000,
            "physical_min": -5000,
            "physical_max": 5000,
            "digital_min": -32768,
            "digital_max": 32767,
            "transducer": "",
            "prefilter": "",
        },
    ]
    t_acc = np.arange(1000) / 100.0
    t_emg = np.arange(10000) / 1000.0
    with pyedflib.EdfWriter(str(path), 2, file_type=pyedflib.FILETYPE_EDFPLUS) as w:
        w.setSignalHeaders(headers)
        w.writeSamples([np.sin(2 * np.pi * 5 * t_acc), 1000 * np.sin(2 * np.pi * 50 * t_emg)])
    rec = read_recording(path)
    assert rec.fs_hz == 1000.0
    assert [c.kind for c in rec.channels] == ["acc", "emg"]
    assert rec.metadata["resampled_channels"] == ["ACC Y"]
    acc = rec.channel("ACC Y") / 9.80665
    # the 5 Hz sine survives the 10x polyphase upsampling
    t = np.arange(rec.n_samples) / 1000.0
    mid = slice(1000, 9000)
    np.testing.assert_allclose(acc[mid], np.sin(2 * np.pi * 5 * t[mid]), atol=2e-3)


def test_truncated_edf_is_refused(tmp_path: Path) -> None:
    rec, _ = paper_shaped_recording(seed=3, duration_s=5.0, fs_hz=500.0)
    path = write_recording(rec, tmp_path / "x.edf")
    data = path.read_bytes()
    bad = tmp_path / "cut.edf"
    bad.write_bytes(data[:300])
    with pytest.raises(RecordingError, match="cut.edf is not a readable EDF/BDF file"):
        read_recording(bad)


def test_an_unreadable_edf_is_named_without_its_directory(tmp_path: Path) -> None:
    # on a server the directory is where the upload was staged: before, the sentence said it
    staged = tmp_path / "recordings" / ".incoming" / "3f2a"
    staged.mkdir(parents=True)
    (staged / "good.edf").write_text("time_s,acc_x[g]\n0,1\n")
    with pytest.raises(RecordingError) as err:
        read_recording(staged / "good.edf")
    assert str(err.value).startswith("good.edf is not a readable EDF/BDF file (")
    assert str(tmp_path) not in str(err.value) and ".incoming" not in str(err.value)


def test_edf_writer_refuses_what_edf_cannot_hold(tmp_path: Path) -> None:
    chans = (Channel.parse("acc_x", "g"),)
    with pytest.raises(RecordingError, match="EDF cannot store NaN"):
        write_recording(Recording(np.array([[0.0], [np.nan]]), 100.0, chans), tmp_path / "a.edf")
    with pytest.raises(RecordingError, match="EDF cannot store 99.8187 Hz"):
        write_recording(Recording(np.zeros((10, 1)), 99.8187, chans), tmp_path / "b.edf")


def test_length_survives_padding_to_whole_data_records(tmp_path: Path) -> None:
    chans = (Channel.parse("acc_x", "g"),)
    values = np.random.default_rng(0).standard_normal((1256, 1))
    path = write_recording(Recording(values, 1000.0, chans), tmp_path / "odd.edf")
    back = read_recording(path)
    assert back.n_samples == 1256
    np.testing.assert_allclose(back.samples, values, atol=float(np.ptp(values)) / 2**15)


def _two_rate_edf(path: Path, rates: tuple[int, int], seconds: int = 10) -> Path:
    headers: list[dict[str, str | int | float | None]] = [
        {
            "label": f"GYRO {k}",
            "dimension": "deg/s",
            "sample_frequency": rate,
            "physical_min": -100,
            "physical_max": 100,
            "digital_min": -32768,
            "digital_max": 32767,
            "transducer": "",
            "prefilter": "",
        }
        for k, rate in enumerate(rates)
    ]
    signals = [50 * np.sin(2 * np.pi * 5 * np.arange(seconds * r) / r) for r in rates]
    with pyedflib.EdfWriter(str(path), 2, file_type=pyedflib.FILETYPE_EDFPLUS) as w:
        w.setSignalHeaders(headers)
        w.writeSamples(signals)
    return path


def test_mixed_rates_whose_ratio_is_not_a_small_fraction(tmp_path: Path) -> None:
    # 2048/2047 has no approximation with a denominator up to 1000 that keeps the length:
    # the slower signal must still be brought to exactly 2048 samples per second
    rec = read_recording(_two_rate_edf(tmp_path / "odd.edf", (2048, 2047)))
    assert rec.fs_hz == 2048.0 and rec.n_samples == 10 * 2048
    assert rec.metadata["resampled_channels"] == ["GYRO 1"]
    t = np.arange(rec.n_samples) / 2048.0
    mid = slice(2048, 8 * 2048)
    expected = np.radians(50 * np.sin(2 * np.pi * 5 * t[mid]))
    np.testing.assert_allclose(rec.channel("GYRO 1")[mid], expected, atol=2e-3)
    # a ratio no small polyphase filter holds (70001/70000 samples per record) is refused by name
    with pytest.raises(RecordingError, match=r"signal 2 'GYRO 1' at 70000 Hz cannot be brought"):
        read_recording(_two_rate_edf(tmp_path / "odder.edf", (70001, 70000), seconds=1))
