import re
import tempfile
from pathlib import Path

import numpy as np
import pyedflib
import pytest

from tremorlab.errors import RecordingError
from tremorlab.recordings import Channel, Recording, read_recording, write_recording
from tremorlab.recordings.synthetic import paper_shaped_recording
from tremorlab.reports.build import build_report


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
    assert back.metadata["format"] == suffix[1:]  # (a BDF's had said "edf")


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
    with pytest.raises(RecordingError, match=r"^cut.edf is truncated: its header alone is"):
        read_recording(bad)


@pytest.mark.parametrize("kind", ["edf", "bdf"])
def test_a_file_cut_short_is_said_so_and_nothing_reaches_stdout(
    tmp_path: Path, capfd: pytest.CaptureFixture[str], kind: str
) -> None:
    # before: "cut.edf is not a readable EDF/BDF file (the file is not EDF(+) or BDF(+)
    # compliant (Filesize))", and pyedflib's C library printed "filesize 1234 != 1000*5+768" on
    # standard output, into the JSON of `tremorlab report cut.edf > report.json`
    rec, _ = paper_shaped_recording(seed=3, duration_s=5.0, fs_hz=500.0)
    data = write_recording(rec, tmp_path / f"x.{kind}").read_bytes()
    bad = tmp_path / f"cut.{kind}"
    bad.write_bytes(data[: len(data) // 2 + 7])
    with pytest.raises(RecordingError) as err:
        read_recording(bad)
    assert re.fullmatch(
        rf"cut\.{kind} is truncated: its header declares \d+ data records \([\d.]+ KiB\), the "
        r"file holds [\d.]+ KiB \(\d+ whole records\); copy it again from its source",
        str(err.value),
    ), err.value
    assert capfd.readouterr().out == ""
    padded = tmp_path / f"padded.{kind}"  # a longer file pyedflib reads is still read
    padded.write_bytes(data + b"\0" * 10)
    assert read_recording(padded).n_samples == rec.n_samples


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
    gappy = Recording(np.array([[0.0], [np.nan], [np.nan], [1.0]]), 100.0, chans)
    for suffix in ("edf", "bdf"):
        with pytest.raises(RecordingError) as err:
            write_recording(gappy, tmp_path / f"a.{suffix}")
        assert str(err.value) == (
            f"{suffix.upper()} cannot hold missing samples, and this recording has 2 (NaN, the "
            "first at 0.01 s: where the sensor sent nothing): download it as CSV, which writes "
            "them as nan"
        )
        assert not (tmp_path / f"a.{suffix}").exists()
    with pytest.raises(RecordingError, match="EDF cannot store 99.8187 Hz"):
        write_recording(Recording(np.zeros((10, 1)), 99.8187, chans), tmp_path / "b.edf")


def test_length_survives_padding_to_whole_data_records(tmp_path: Path) -> None:
    chans = (Channel.parse("acc_x", "g"),)
    values = np.random.default_rng(0).standard_normal((1256, 1))
    path = write_recording(Recording(values, 1000.0, chans), tmp_path / "odd.edf")
    back = read_recording(path)
    assert back.n_samples == 1256
    np.testing.assert_allclose(back.samples, values, atol=float(np.ptp(values)) / 2**15)


def _edf(path: Path, signals: list[tuple[str, str, int, np.ndarray]], *, plus: bool = True) -> Path:
    """An EDF+ (or, without ``plus``, a plain EDF) written with pyedflib: each signal's (label,
    unit, rate in Hz, samples)."""
    headers: list[dict[str, str | int | float | None]] = [
        {
            "label": label,
            "dimension": unit,
            "sample_frequency": rate,
            "physical_min": -100,
            "physical_max": 100,
            "digital_min": -32768,
            "digital_max": 32767,
            "transducer": "",
            "prefilter": "",
        }
        for label, unit, rate, _samples in signals
    ]
    kind = pyedflib.FILETYPE_EDFPLUS if plus else pyedflib.FILETYPE_EDF
    with pyedflib.EdfWriter(str(path), len(signals), file_type=kind) as w:
        w.setSignalHeaders(headers)
        w.writeSamples([samples for *_head, samples in signals])
    return path


def _two_rate_edf(path: Path, rates: tuple[int, int], seconds: int = 10) -> Path:
    return _edf(
        path,
        [
            (f"GYRO {k}", "deg/s", r, 50 * np.sin(2 * np.pi * 5 * np.arange(seconds * r) / r))
            for k, r in enumerate(rates)
        ],
    )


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


def _edf_with_units(path: Path, units: list[tuple[str, str]]) -> Path:
    t = np.arange(2000) / 100.0
    return _edf(
        path,
        [
            (label, unit, 100, (k + 1) * 10 * np.sin(2 * np.pi * 5 * t))
            for k, (label, unit) in enumerate(units)
        ],
    )


def test_signals_in_units_tremorlab_does_not_read_are_skipped_and_named(tmp_path: Path) -> None:
    # a clinical EDF carries side signals (a skin temperature in degC, SpO2 in %); before, the
    # whole file was refused for the first of them
    path = _edf_with_units(
        tmp_path / "clinic.edf", [("Temp", "degC"), ("GYRO X", "deg/s"), ("SpO2", "%")]
    )
    rec = read_recording(path)
    assert [c.name for c in rec.channels] == ["GYRO X"] and rec.channels[0].kind == "gyro"
    t = np.arange(rec.n_samples) / 100.0
    expected = np.radians(20 * np.sin(2 * np.pi * 5 * t))  # the second signal's samples
    np.testing.assert_allclose(rec.samples[:, 0], expected, atol=1e-3)
    skipped = rec.metadata["skipped_signals"]
    assert [(s["signal"], s["label"], s["unit"]) for s in skipped] == [
        (1, "Temp", "degC"),
        (3, "SpO2", "%"),
    ]
    assert all("unknown unit" in s["reason"] for s in skipped)
    # the report says what it leaves out
    notes = build_report(rec)["notes"]
    assert "Not in this report: the file's signals Temp (degC), SpO2 (%), in units" in notes[0]
    # with no signal left, the file is refused, naming the first one
    with pytest.raises(RecordingError, match=r"no signal TremorLab can read \(signal 1 'Temp'"):
        read_recording(_edf_with_units(tmp_path / "side.edf", [("Temp", "degC"), ("SpO2", "%")]))


def _set_header_field(path: Path, offset: int, width: int, signal: int, value: str) -> None:
    """Overwrite one signal's field of an EDF header (offset and width per signal, x ns)."""
    raw = bytearray(path.read_bytes())
    ns = int(raw[252:256].decode().strip())
    at = 256 + ns * offset + signal * width
    raw[at : at + width] = value.ljust(width).encode("ascii")
    path.write_bytes(bytes(raw))


def test_a_signal_without_a_digital_range_is_skipped_and_named(tmp_path: Path) -> None:
    """Digital minimum == maximum: in a plain EDF pyedflib gave the raw counts as physical
    values (a report of 174 deg where the wrist moved 0.5 deg), without a word; an EDF+ it
    refuses to open, and the whole file was refused. Both now skip that signal, naming it."""
    t = np.arange(2000) / 100.0
    gyro = [(f"GYRO {a}", "deg/s", 100, 10 * np.sin(2 * np.pi * 5 * t)) for a in "XY"]
    for plus in (True, False):
        path = _edf(tmp_path / f"x{plus}.edf", gyro, plus=plus)
        for field in (120, 128):  # digital minimum, maximum of signal 1
            _set_header_field(path, field, 8, 0, "0")
        rec = read_recording(path)
        assert [c.name for c in rec.channels] == ["GYRO Y"], plus
        np.testing.assert_allclose(rec.samples[:, 0], np.deg2rad(gyro[1][3]), atol=1e-3)
        (skipped,) = rec.metadata["skipped_signals"]
        assert skipped["label"] == "GYRO X" and skipped["signal"] == 1
        assert "digital minimum and maximum are both 0" in skipped["reason"], skipped
        notes = build_report(rec)["notes"]
        assert any(
            n.startswith("Not in this report: the file's signal GYRO X: its digital minimum")
            for n in notes
        ), notes


def test_a_signal_without_a_physical_range_is_skipped_and_named(tmp_path: Path) -> None:
    """pyedflib refuses to open a file with an empty physical range on any signal (a flat
    side signal: a marker channel, say): the whole recording was refused."""
    path = _edf_with_units(tmp_path / "x.edf", [("GYRO X", "deg/s"), ("GYRO Y", "deg/s")])
    before = read_recording(path)
    for field in (104, 112):  # physical minimum, maximum of signal 2
        _set_header_field(path, field, 8, 1, "1")
    unchanged = path.read_bytes()
    rec = read_recording(path)
    assert path.read_bytes() == unchanged  # read from a copy: the upload is as it came
    assert [c.name for c in rec.channels] == ["GYRO X"]
    np.testing.assert_array_equal(rec.samples[:, 0], before.samples[:, 0])
    (skipped,) = rec.metadata["skipped_signals"]
    assert skipped == {
        "signal": 2,
        "label": "GYRO Y",
        "unit": "deg/s",
        "reason": "its physical minimum and maximum are both 1: its samples cannot be scaled "
        "to physical units",
    }
    # every signal flat: refused, naming the first
    _set_header_field(path, 104, 8, 0, "1")
    _set_header_field(path, 112, 8, 0, "1")
    with pytest.raises(
        RecordingError,
        match=r"^x\.edf has no signal TremorLab can read \(signal 1 'GYRO X': its physical "
        r"minimum and maximum are both 1",
    ):
        read_recording(path)
    # flat and discontinuous too: refused as an EDF+D is
    raw = bytearray(unchanged)
    raw[192:197] = b"EDF+D"
    path.write_bytes(bytes(raw))
    with pytest.raises(RecordingError, match=r"^x\.edf is an EDF\+D \(discontinuous\) file"):
        read_recording(path)


_SIGNAL_FIELD_WIDTHS = (16, 80, 8, 8, 8, 8, 8, 80, 8, 32)  # an EDF header's, per signal


def _annotations_first(path: Path) -> None:
    """Move an EDF+'s last signal (pyedflib writes its annotation signal last) to the front, in
    the header and in every data record, as EDF+ allows."""
    raw = path.read_bytes()
    ns, records = int(raw[252:256]), int(raw[236:244])
    order = [ns - 1, *range(ns - 1)]
    at, columns = 256, []
    for width in _SIGNAL_FIELD_WIDTHS:
        columns.append([raw[at + i * width : at + (i + 1) * width] for i in range(ns)])
        at += width * ns
    header = raw[:256] + b"".join(b"".join(col[i] for i in order) for col in columns)
    sizes = [2 * int(n) for n in columns[8]]  # samples per record, 2 bytes each
    body, record, out = raw[256 * (ns + 1) :], sum(sizes), []
    for r in range(records):
        chunk, parts, o = body[r * record : (r + 1) * record], [], 0
        for size in sizes:
            parts.append(chunk[o : o + size])
            o += size
        out.append(b"".join(parts[i] for i in order))
    path.write_bytes(header + b"".join(out))


def test_a_flat_signal_after_the_annotation_signal_is_the_one_skipped(tmp_path: Path) -> None:
    """pyedflib numbers the signals without the annotation signal: counted among all of the
    header's, a flat signal after an annotation signal at the front skipped its neighbour
    instead, and was read itself in raw counts (a review's check: 3277 deg/s for 10)."""
    path = _edf_with_units(
        tmp_path / "x.edf", [("GYRO X", "deg/s"), ("GYRO Y", "deg/s"), ("GYRO Z", "deg/s")]
    )
    _annotations_first(path)
    before = read_recording(path)  # the moved file reads as it did
    assert [c.name for c in before.channels] == ["GYRO X", "GYRO Y", "GYRO Z"]
    for field in (104, 112):  # physical minimum, maximum of GYRO Y, now header signal 3
        _set_header_field(path, field, 8, 2, "1")
    rec = read_recording(path)
    assert [c.name for c in rec.channels] == ["GYRO X", "GYRO Z"]
    np.testing.assert_array_equal(rec.samples, before.samples[:, [0, 2]])
    (skipped,) = rec.metadata["skipped_signals"]
    assert (skipped["signal"], skipped["label"]) == (2, "GYRO Y"), skipped


def test_a_flat_annotation_signal_leaves_the_file_readable(tmp_path: Path) -> None:
    # its digital range is the standard's (the library checks it): only its physical range is
    # given one in the working copy; before, the copy was refused for its "Digital Minimum"
    path = _edf_with_units(tmp_path / "x.edf", [("GYRO X", "deg/s"), ("GYRO Y", "deg/s")])
    with pyedflib.EdfReader(str(path)) as r:
        assert r.signals_in_file == 2  # the annotation signal is the header's third
    for field in (104, 112):
        _set_header_field(path, field, 8, 2, "1")
    rec = read_recording(path)
    assert [c.name for c in rec.channels] == ["GYRO X", "GYRO Y"]
    assert "skipped_signals" not in rec.metadata


def test_a_working_copy_that_cannot_be_made_is_one_sentence(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import shutil

    path = _edf_with_units(tmp_path / "x.edf", [("GYRO X", "deg/s"), ("GYRO Y", "deg/s")])
    for field in (104, 112):
        _set_header_field(path, field, 8, 1, "1")

    def full(*_args: object, **_kwargs: object) -> None:
        raise OSError(28, "No space left on device", "/tmp/tremorlab-edf-x/unflattened.edf")

    monkeypatch.setattr(shutil, "copyfile", full)
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    with pytest.raises(RecordingError) as err:
        read_recording(path)
    assert str(err.value) == (
        "x.edf has a signal without a range (its physical minimum and maximum are both 1), "
        "and the working copy it is read from could not be made on this computer "
        "(No space left on device)"
    )
    assert not list(scratch.iterdir())  # the working copy's directory went with it


def test_two_signals_with_one_label_are_both_read(tmp_path: Path) -> None:
    """Clinical EDFs often label two signals 'EMG': the whole file was refused ('channel names
    must be unique')."""
    path = _edf_with_units(tmp_path / "x.edf", [("EMG", "uV"), ("EMG", "uV"), ("EMG_2", "uV")])
    rec = read_recording(path)
    assert [c.name for c in rec.channels] == ["EMG", "EMG_2", "EMG_2_2"]
    np.testing.assert_allclose(
        rec.samples[:, 1] / rec.samples[:, 0].max(),
        2 * (rec.samples[:, 0] / rec.samples[:, 0].max()),
        atol=1e-3,
    )


def test_an_edf_plus_d_file_is_refused_saying_what_to_do(tmp_path: Path) -> None:
    path = _edf_with_units(tmp_path / "x.edf", [("GYRO X", "deg/s")])
    raw = bytearray(path.read_bytes())
    raw[192:197] = b"EDF+D"  # the reserved field: discontinuous (here the records are not)
    path.write_bytes(bytes(raw))
    with pytest.raises(
        RecordingError,
        match=r"^x\.edf is an EDF\+D \(discontinuous\) file, which TremorLab does not read: "
        r"export it as EDF\+C",
    ):
        read_recording(path)


def test_a_signal_of_one_sample_is_brought_to_the_fastest_rate_without_nan(
    tmp_path: Path,
) -> None:
    """A slow signal with a single sample in the file: its line through the ends is 0/0, and
    the resampler gave all NaN (the upload then refused the file)."""
    t = np.arange(100) / 100.0
    path = _edf(
        tmp_path / "x.edf",
        [("ACC X", "g", 100, 0.5 * np.sin(2 * np.pi * 5 * t)), ("ACC Y", "g", 1, np.array([0.25]))],
    )
    rec = read_recording(path)
    assert np.isfinite(rec.samples).all()
    np.testing.assert_allclose(rec.display_samples()[:, 1], 0.25, atol=5e-3)  # 16 bits of ±100


def _edf_start_fields(path: Path) -> tuple[bytes, bytes]:
    """The header's start date and time, and the first TAL's onset (EDF+'s sub-second start)."""
    data = path.read_bytes()
    header_bytes = int(data[184:192])
    tal = data[header_bytes:]
    return data[168:184], re.search(rb"\+[0-9.]+", tal).group(0)  # type: ignore[union-attr]


def test_the_start_is_written_in_utc_with_its_fraction_of_a_second(tmp_path: Path) -> None:
    # before: a start with an offset was written as its wall-clock time (10:00+02:00 read back
    # as 10:00 UTC, 2 h late), and pyedflib multiplies the fraction by 100, not 10: 0.345678 s
    # was refused and lost, 0.076460 s written as +0.7646 for any other reader
    from datetime import UTC, datetime, timedelta, timezone

    samples = np.zeros((200, 1))
    for start, tal in [
        (
            datetime(2025, 3, 4, 10, 11, 12, 345678, tzinfo=timezone(timedelta(hours=2))),
            b"+0.345678",
        ),
        (datetime(2026, 12, 24, 12, 39, 3, 76460, tzinfo=UTC), b"+0.076460"),
    ]:
        rec = Recording(samples, 100.0, (Channel("emg", "mV", "emg"),), start_time=start)
        path = write_recording(rec, tmp_path / "start.edf")
        header, onset = _edf_start_fields(path)
        utc = start.astimezone(UTC)
        assert header == utc.strftime("%d.%m.%y%H.%M.%S").encode()
        assert onset.startswith(tal), onset
        back = read_recording(path)
        assert back.start_time == utc  # the same instant, in UTC


def test_a_recording_without_a_start_is_written_the_same_every_time(tmp_path: Path) -> None:
    # before, pyedflib wrote the moment of writing: two exports of one recording differed at
    # byte 184, and the file read back claimed a start the recording never had
    import time

    rec = Recording(np.zeros((200, 1)), 100.0, (Channel("emg", "mV", "emg"),))
    one = write_recording(rec, tmp_path / "one.edf").read_bytes()
    time.sleep(1.1)
    two = write_recording(rec, tmp_path / "two.edf").read_bytes()
    assert one == two
    assert read_recording(tmp_path / "two.edf").start_time is None


def _set_global_field(path: Path, start: int, width: int, value: str) -> None:
    raw = bytearray(path.read_bytes())
    raw[start : start + width] = value.ljust(width).encode("ascii")
    path.write_bytes(bytes(raw))


def _gyro_edf(path: Path, *, plus: bool = False) -> Path:
    t = np.arange(1000) / 100.0
    return _edf(path, [("GYRO X", "deg/s", 100, 10 * np.sin(2 * np.pi * 5 * t))], plus=plus)


@pytest.mark.parametrize("duration", ["0", "-1"])
def test_data_records_of_no_duration_are_one_sentence(tmp_path: Path, duration: str) -> None:
    # before: pyedflib divided by it, a ZeroDivisionError (a traceback, the upload's 500)
    path = _gyro_edf(tmp_path / "x.edf")
    _set_global_field(path, 244, 8, duration)
    with pytest.raises(RecordingError) as err:
        read_recording(path)
    assert str(err.value) == (
        f"x.edf declares data records of {duration} s, so its signals have no sampling rate: "
        "re-export the file (an EDF+ of annotations alone has no samples to read)"
    )


def test_a_file_longer_than_its_header_declares_is_refused(tmp_path: Path) -> None:
    # before: read as the header said, without a word: half the data dropped (records), or
    # each record's first half read as the whole signal (samples per record: 3.39 Hz for 5)
    path = _gyro_edf(tmp_path / "x.edf")
    n_records = int(path.read_bytes()[236:244])
    _set_global_field(path, 236, 8, str(n_records // 2))
    with pytest.raises(RecordingError, match=r"^x\.edf is longer than its header declares: 5 "):
        read_recording(path)
    halved = _gyro_edf(tmp_path / "y.edf")
    _set_header_field(halved, 216, 8, 0, "50")  # samples per record of signal 1 (100)
    with pytest.raises(RecordingError, match=r"record\(s\) more\); its header is damaged"):
        read_recording(halved)


def test_an_inverted_digital_range_is_skipped_not_negated(tmp_path: Path) -> None:
    # the standard forbids it; before, every sample came back with its sign flipped
    t = np.arange(1000) / 100.0
    sine = 10 * np.sin(2 * np.pi * 5 * t)
    gyro = [("GYRO X", "deg/s", 100, sine), ("GYRO Y", "deg/s", 100, sine)]
    path = _edf(tmp_path / "x.edf", gyro, plus=False)  # (pyedflib refuses it in an EDF+)
    _set_header_field(path, 120, 8, 0, "32767")  # digital minimum of signal 1
    _set_header_field(path, 128, 8, 0, "-32768")  # its maximum
    rec = read_recording(path)
    assert [c.name for c in rec.channels] == ["GYRO Y"]
    (skipped,) = rec.metadata["skipped_signals"]
    assert skipped["reason"] == (
        "its digital minimum 32767 is above its maximum -32768: its samples' sign is unknown"
    )


def test_a_large_edf_is_read_into_one_array_converted_in_place(tmp_path: Path) -> None:
    # before: every signal's own array, their copy, then a copy in SI (14 times the file: an
    # 87 MB EDF peaked at 1.2 GB); now the samples' array is the one the reader filled
    import tracemalloc

    t = np.arange(60_000) / 1000.0
    gyro = [(f"GYRO {a}", "deg/s", 1000, 50 * np.sin(2 * np.pi * 5 * t)) for a in "XYZ"]
    path = _edf(tmp_path / "x.edf", gyro)
    tracemalloc.start()
    try:
        rec = read_recording(path)
        _now, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    samples_bytes = rec.samples.nbytes
    assert peak < 2.0 * samples_bytes, (peak, samples_bytes)  # before: about 3.4 times
    assert rec.samples[:, 0] == pytest.approx(np.deg2rad(50 * np.sin(2 * np.pi * 5 * t)), abs=2e-3)


def test_annotations_are_written_as_edf_plus_holds_them_and_said_so(tmp_path: Path) -> None:
    # edflib keeps 40 bytes of a text: before, a longer one was cut silently (mid-character),
    # and a 0x14 split one into two
    chans = (Channel.parse("acc_x", "g"),)
    long = "Postural task, arms outstretched, eyes open - trial 3 of 5 (after FES)"
    annotations = [
        {"onset_s": 1.0, "duration_s": None, "text": long},
        {"onset_s": 2.0, "duration_s": 0.5, "text": "é" * 30},
        {"onset_s": 3.0, "duration_s": None, "text": "one\x14two"},
        {"onset_s": -1.0, "duration_s": None, "text": "before"},
    ]
    rec = Recording(np.zeros((1000, 1)), 100.0, chans, metadata={"annotations": annotations})
    back = read_recording(write_recording(rec, tmp_path / "a.edf")).metadata["annotations"]
    texts = [a["text"] for a in back]
    assert texts == [long.encode()[:37].decode() + "…", "é" * 18 + "…", "one two"], texts
    assert all(len(t.encode()) <= 40 for t in texts)


def test_a_record_duration_field_it_cannot_read_leaves_the_size_checks_running(
    tmp_path: Path,
) -> None:
    # the duration field read with the others: one float() could not read ("0,5") skipped the
    # truncation checks too (a review of the change)
    path = _gyro_edf(tmp_path / "x.edf")
    _set_global_field(path, 244, 8, "0,5")
    path.write_bytes(path.read_bytes()[:-500])  # cut short
    with pytest.raises(RecordingError, match=r"^x\.edf is truncated: its header declares"):
        read_recording(path)
