from pathlib import Path

import numpy as np
import pytest

from tremorlab.errors import RecordingError
from tremorlab.recordings import read_recording, write_recording
from tremorlab.recordings.synthetic import paper_shaped_recording


def _write(tmp_path: Path, text: str, name: str = "rec.csv") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_header_convention_with_time_column(tmp_path: Path) -> None:
    t = np.arange(500) / 250.0
    rows = "\n".join(f"{ti:.6f},{np.sin(ti):.6f},{10 * ti:.4f},{0.1:.3f}" for ti in t)
    p = _write(
        tmp_path, "# subject: P01\ntime_s,acc_x[g],gyro_z[deg/s],emg_ecr[mV]\n" + rows + "\n"
    )
    rec = read_recording(p)
    assert rec.fs_hz == pytest.approx(250.0)
    assert [c.kind for c in rec.channels] == ["acc", "gyro", "emg"]
    assert [c.unit for c in rec.channels] == ["g", "deg/s", "mV"]
    assert rec.samples[-1, 1] == pytest.approx(10 * t[-1] * np.pi / 180, rel=1e-5)
    assert rec.metadata["subject"] == "P01"


def test_rate_from_fs_argument_or_comment(tmp_path: Path) -> None:
    body = "acc_x[g]\n" + "\n".join("0.1" for _ in range(20)) + "\n"
    assert read_recording(_write(tmp_path, body), fs_hz=100.0).fs_hz == 100.0
    assert read_recording(_write(tmp_path, "# fs_hz: 50\n" + body, "b.csv")).fs_hz == 50.0
    with pytest.raises(
        RecordingError,
        match="no time_s column and no sampling rate: give the sampling rate \\(the upload's ",
    ):
        read_recording(_write(tmp_path, body, "c.csv"))


def test_round_trip_keeps_units_and_values(tmp_path: Path) -> None:
    rec, _ = paper_shaped_recording(seed=1, duration_s=2.0, fs_hz=1000.0)
    path = write_recording(rec, tmp_path / "x.csv")
    back = read_recording(path)
    assert back.fs_hz == pytest.approx(1000.0, rel=1e-6)
    assert [c.unit for c in back.channels] == [c.unit for c in rec.channels]
    np.testing.assert_allclose(back.samples, rec.samples, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "is empty"),
        ("# only a comment\n", "has no header line"),
        ("time_s,acc_x[g]\n", "has a header but no samples"),
        (
            "time_s,acc_x[g]\n0,1\n0.01,2\n0.02,",
            "ends in the middle of line 4: the file looks truncated",
        ),
        ("time_s,acc_x\n0,1\n", "column 2 'acc_x' is not of the form name\\[unit\\]"),
        ("time_s,acc_x[furlong]\n0,1\n", "column 2 'acc_x\\[furlong\\]': unknown unit 'furlong'"),
        ("time_s,acc_x[g]\n0,1\n0.01,2\n0.01,3\n", "duplicated time 0.01 s at lines 3 and 4"),
        # the line, blank and comment lines counted (before: "lines 3 and 4")
        (
            "time_s,acc_x[g]\n0,1\n# c\n\n0.01,2\n0.01,3\n",
            "duplicated time 0.01 s at lines 5 and 6",
        ),
        ("time_s,acc_x[g]\n0,1\n0.02,2\n0.01,3\n", "time goes backwards at line 4"),
        (
            "time_s,acc_x[g]\n0,1\n0.01,2\n0.02,x\n",
            "rec.csv line 4 holds 'x' where a number was expected",
        ),
        # beyond float64: before, pandas' "cannot safely convert passed user dtype of float64
        # for object dtyped data in column 1"; a missing-value word before it is not blamed
        (
            "time_s,acc_x[g]\n0,1\n0.01,NA\n0.02,-1e400\n",
            "line 4 holds '-1e400', beyond the range of a 64-bit number",
        ),
        # a number in range that overflows in SI: before, "1 NaN or infinite samples"
        (  # its line, comment and blank lines counted
            "time_s,acc_x[g]\n# a note\n0,1\n\n0.01,1e308\n0.02,3\n",
            "line 5 holds 1e\\+308 g in acc_x, too large to convert to m/s²",
        ),
        ("time_s,acc_x[g]\n0,1\n0.01,2,5\n", "line 3 has 3 fields where the header has 2"),
        # another locale's export: before, "time_s;acc_x" was taken as one channel in g and
        # the rows refused as "line 2 has 2 fields where the header has 1" (their decimal comma)
        (
            "time_s;acc_x[g]\n0;0,5\n0,01;1,5\n",
            "the CSV header separates its columns with semicolons: expected commas",
        ),
        ("acc_x[g];acc_y[g]\n0,5;1\n", "separates its columns with semicolons"),
        ("time_s\tacc_x[g]\n0\t1\n0.01\t2\n", "separates its columns with tabs"),
        # too few: before, padded with NaN and read
        ("time_s,acc_x[g],acc_y[g]\n0,1,2\n0.01,2\n", "line 3 has 2 fields where the header has 3"),
        ("# c\ntime_s,acc_x[g],acc_y[g]\n0,1,2 # ok\n0.01,2\n", "line 4 has 2 fields"),
        (
            "time_s,acc_x[g]\n" + "".join(f"{i * 0.01:.2f},1\n" for i in range(10)) + "5.0,1\n",
            "jumps to 4.91 s at line 12",
        ),
    ],
)
def test_bad_csv_gets_one_sentence(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(RecordingError, match=message):
        read_recording(_write(tmp_path, text))


def _times_csv(tmp_path: Path, times: list[float], name: str = "t.csv") -> Path:
    return _write(tmp_path, "time_s,acc_x[g]\n" + "".join(f"{t:.6f},1\n" for t in times), name)


def test_one_missing_sample_is_a_gap_and_jitter_under_half_an_interval_is_not(
    tmp_path: Path,
) -> None:
    # rate_from_times: "a gap (an interval more than 50% away from the median interval)".
    # One lost sample doubles an interval (100% away): refused, or every time after it would
    # be one sample early. An interval 40% long is a jittering clock, read at the mean rate
    times = [k / 100 for k in range(20)]
    lost = times[:10] + times[11:]
    with pytest.raises(RecordingError, match=r"the sample interval jumps to 0\.02 s at line 12"):
        read_recording(_times_csv(tmp_path, lost))
    for late, ok in ((0.004, True), (0.006, False)):
        jittered = [*times[:10], times[10] + late, *times[11:]]
        path = _times_csv(tmp_path, jittered, f"j{late}.csv")
        if ok:
            assert read_recording(path).fs_hz == pytest.approx(19 / 0.19)
        else:
            with pytest.raises(RecordingError, match="has a gap or an irregular clock"):
                read_recording(path)


def test_a_given_rate_must_agree_with_the_time_column_within_one_percent(tmp_path: Path) -> None:
    # read_csv: "if it has one, the two must agree within 1%"
    p = _times_csv(tmp_path, [k / 100 for k in range(20)])  # 100 Hz
    assert read_recording(p, fs_hz=100.9).fs_hz == pytest.approx(100.0)
    for given in (101.5, 98.5):
        with pytest.raises(RecordingError, match=f"says {given:g} Hz but the time column"):
            read_recording(p, fs_hz=given)
    meta = _write(tmp_path, "# fs_hz: 98.5\n" + p.read_text(), "m.csv")
    with pytest.raises(RecordingError, match="'# fs_hz' says 98.5 Hz"):
        read_recording(meta)


def test_fs_argument_must_agree_with_time_column(tmp_path: Path) -> None:
    p = _write(tmp_path, "time_s,acc_x[g]\n0,1\n0.01,2\n0.02,3\n")
    with pytest.raises(
        RecordingError, match="the sampling rate given says 50 Hz but the time column gives 100 Hz"
    ):
        read_recording(p, fs_hz=50.0)
    # NaN (tremorlab report --fs nan) passed the comparison and was ignored without a word
    with pytest.raises(RecordingError, match="the sampling rate given says nan Hz but the time"):
        read_recording(p, fs_hz=float("nan"))
    with pytest.raises(RecordingError, match="'# fs_hz' says nan Hz but the time column"):
        read_recording(_write(tmp_path, "# fs_hz: nan\n" + p.read_text(), "b.csv"))


def test_nan_cells_are_kept_for_the_caller_to_judge(tmp_path: Path) -> None:
    p = _write(tmp_path, "time_s,acc_x[g]\n0,1\n0.01,nan\n0.02,3\n")
    rec = read_recording(p)
    assert np.isnan(rec.samples[1, 0])
    with pytest.raises(RecordingError, match="1 NaN or infinite samples"):
        rec.check_finite()


@pytest.mark.parametrize("newline", ["\r", "\r\n"])
def test_classic_mac_and_windows_line_ends(tmp_path: Path, newline: str) -> None:
    # a lone "\r" ends a line in Excel's "CSV (Macintosh)": before, the whole file was one
    # header line, refused as "column 2 'acc_x[g]\r0' is not of the form name[unit]"
    rows = [f"{i / 100:.2f},{np.sin(i / 10):.6f}" for i in range(300)]
    text = newline.join(["# fs_hz: 100", "time_s,acc_x[g]", *rows]) + newline
    p = tmp_path / "mac.csv"
    p.write_bytes(text.encode())
    rec = read_recording(p)
    assert (rec.n_samples, rec.fs_hz, rec.channel_names) == (300, pytest.approx(100.0), ["acc_x"])
    assert rec.samples[-1, 0] == pytest.approx(np.sin(29.9) * 9.80665, rel=1e-5)
    bad = text.replace(f"{newline}0.05,", f"{newline}0.05,x", 1)
    p.write_bytes(bad.encode())
    with pytest.raises(RecordingError, match="mac.csv line 8 holds 'x0"):
        read_recording(p)


@pytest.mark.parametrize(("header", "step"), [("time[ms]", 10.0), ("t [us]", 1e4)])
def test_a_time_column_in_ms_or_us_gives_the_rate(tmp_path: Path, header: str, step: float) -> None:
    # before: "time" became a data channel in ms, and without --fs the file was refused as
    # having "no time_s column"
    rows = "".join(f"{i * step:g},{np.sin(i / 10):.6f}\n" for i in range(200))
    rec = read_recording(_write(tmp_path, f"{header},gyro_x[deg/s]\n" + rows))
    assert rec.fs_hz == pytest.approx(100.0)
    assert rec.channel_names == ["gyro_x"]
    with pytest.raises(RecordingError, match="says 50 Hz but the time column gives 100 Hz"):
        read_recording(_write(tmp_path, f"{header},gyro_x[deg/s]\n" + rows, "b.csv"), fs_hz=50)


def test_a_rate_above_1_mhz_is_refused(tmp_path: Path) -> None:
    # a time column in ns steps (1 GHz): before, read, and its report then asked for an
    # anti-aliasing filter of 4e8 taps (a MemoryError traceback, a 500 from the API)
    rows = "".join(f"{i * 1e-9:.12f},{np.sin(i):.4f}\n" for i in range(300))
    with pytest.raises(
        RecordingError, match="sampling rate must be a number of Hz from 0.001 to 1e\\+06, not 1e"
    ):
        read_recording(_write(tmp_path, "time_s,acc_x[g]\n" + rows))
    body = "acc_x[g]\n" + "".join("0.1\n" for _ in range(20))
    with pytest.raises(RecordingError, match="from 0.001 to 1e\\+06, not 2e\\+06"):
        read_recording(_write(tmp_path, body, "b.csv"), fs_hz=2e6)
    assert read_recording(_write(tmp_path, body, "c.csv"), fs_hz=1e6).fs_hz == 1e6


def test_quoted_header_names(tmp_path: Path) -> None:
    # R's write.csv(row.names = FALSE) quotes every name: before, refused as "column 1
    # '"time_s"' is not of the form name[unit]"
    rows = "".join(f'{i / 100:.2f},"{np.sin(i / 10):.6f}",{i}\n' for i in range(50))
    rec = read_recording(_write(tmp_path, '"time_s","acc_x[g]","gyro_z[deg/s]"\n' + rows))
    assert (rec.fs_hz, rec.channel_names) == (pytest.approx(100.0), ["acc_x", "gyro_z"])
    assert rec.samples[10, 0] == pytest.approx(np.sin(1.0) * 9.80665, rel=1e-5)
    assert rec.samples[10, 1] == pytest.approx(np.radians(10.0))


def test_a_given_rate_must_agree_with_the_files_own_fs_hz_line(tmp_path: Path) -> None:
    """Before, --fs (the API's fs_hz) overrode '# fs_hz' without a word: a 6 Hz tremor recorded
    at 100 Hz and read at 200 Hz was reported at 12 Hz."""
    p = _write(tmp_path, "# fs_hz: 100\nacc_x[g]\n" + "0.1\n" * 20)
    assert read_recording(p, fs_hz=100.5).fs_hz == 100.5  # within 1 %: the one given
    for given in (200.0, float("nan")):
        with pytest.raises(
            RecordingError,
            match=f"the sampling rate given says {given:g} Hz but the file's '# fs_hz' line "
            "says 100 Hz",
        ):
            read_recording(p, fs_hz=given)


def test_comment_lines_cannot_stand_in_for_what_the_readers_record(tmp_path: Path) -> None:
    """'# key: value' lines are the file's own metadata, kept as text; keys the readers give a
    structure (the format, an EDF's annotations and left-out signals) keep theirs. Before, a
    '# skipped_signals' line made the report fail with a traceback and an '# annotations' line
    made the EDF export fail (a 500 from the API)."""
    from tremorlab.reports import build_report

    p = _write(
        tmp_path,
        "# fs_hz: 100\n# format: edf\n# skipped_signals: none\n"
        "# annotations: finger tapping from 10 s\nacc_x[g]\n"
        + "".join(f"{0.01 * np.sin(2 * np.pi * 5 * k / 100):.6f}\n" for k in range(3000)),
    )
    rec = read_recording(p)
    assert rec.metadata["format"] == "csv" and rec.metadata["skipped_signals"] == "none"
    report = build_report(rec, include_spectra=False)
    assert not any("Not in this report" in n for n in report["notes"])
    edf = tmp_path / "out.edf"
    write_recording(rec, edf)
    assert [a["text"] for a in read_recording(edf).metadata["annotations"]] == [
        "finger tapping from 10 s"
    ]


def test_a_large_csv_is_read_from_its_bytes(tmp_path: Path) -> None:
    """The reader parses the samples from the file's bytes (no decoded copies of the whole
    file: bench/report.py measures its memory); lines, comments and CR-only line ends after the
    header still count as before."""
    text = "# fs_hz: 50\r# note: x\racc_x[g],acc_y[g]\r1,2\r# inline\r3,4 # end\r\r5,6\r"
    rec = read_recording(_write(tmp_path, text))
    np.testing.assert_allclose(rec.display_samples(), [[1, 2], [3, 4], [5, 6]])
    with pytest.raises(RecordingError, match="line 8 has 1 fields where the header has 2"):
        read_recording(_write(tmp_path, text.replace("5,6", "5"), "short.csv"))
    with pytest.raises(RecordingError, match="ends in the middle of line 9"):
        read_recording(_write(tmp_path, text.rstrip("\r") + "\r7,8", "cut.csv"))


def test_a_csv_export_keeps_the_recordings_metadata(tmp_path: Path) -> None:
    # before, a CSV export wrote only fs_hz and start_time: an EDF's annotations, a TSDF's
    # study and device, a CSV's own comment lines were lost, and EDF -> CSV -> EDF dropped them
    from tremorlab.recordings import Channel, Recording, write_recording

    annotations = [{"onset_s": 1.5, "duration_s": None, "text": "tremor onset"}]
    metadata = {
        "format": "edf",
        "annotations": annotations,
        "device": {"name": "Verily Study Watch", "id": 7},
        "subject": "S01\nsecond line",
        "not\na key": "dropped",
    }
    rec = Recording(
        np.zeros((300, 1)), 100.0, (Channel("gyro_x", "rad/s", "gyro"),), metadata=metadata
    )
    back = read_recording(write_recording(rec, tmp_path / "r.csv"))
    assert back.metadata["format"] == "csv"  # the reader's own
    assert back.metadata["annotations"] == annotations
    assert back.metadata["device"] == {"name": "Verily Study Watch", "id": 7}
    assert back.metadata["subject"] == "S01 second line"  # one line
    assert "not\na key" not in back.metadata and "not" not in back.metadata
    # and on to EDF+: the annotation is there
    edf = read_recording(write_recording(back, tmp_path / "r.edf"))
    assert [a["text"] for a in edf.metadata["annotations"]] == ["tremor onset"]
    assert edf.metadata["annotations"][0]["onset_s"] == pytest.approx(1.5)
    # a comment a person wrote that looks like JSON but is not stays text
    text = "# fs_hz: 100\n# note: [draft\ngyro_x[rad/s]\n" + "0\n" * 300
    (tmp_path / "n.csv").write_text(text)
    assert read_recording(tmp_path / "n.csv").metadata["note"] == "[draft"


def test_the_csv_export_of_a_recording_with_a_gap_reads_back_with_its_gap(tmp_path: Path) -> None:
    # a live recording whose sensor dropped out (NaN rows, as the live recorder keeps the grid):
    # before, its CSV export had empty cells and was refused when read back, though the
    # recording itself was reported over its longest stretch
    from tremorlab.recordings import Channel, Recording, marks_gaps
    from tremorlab.reports import build_report

    t = np.arange(3000) / 100.0
    x = 0.2 * np.sin(2 * np.pi * 5.0 * t)
    x[1000:1300] = np.nan
    rec = Recording(x[:, None], 100.0, (Channel("gyro_x", "rad/s", "gyro"),))
    path = write_recording(rec, tmp_path / "gap.csv")
    text = path.read_text()
    assert "# gaps: nan\n" in text and "\n10,nan\n" in text
    assert marks_gaps(path)
    back = read_recording(path)
    assert np.isnan(back.samples[1000:1300]).all() and np.isfinite(back.samples[:1000]).all()
    notes = " ".join(build_report(back, gaps=marks_gaps(path))["notes"])
    assert "misses 300 samples" in notes, notes
    # a CSV of someone else's with NaN cells and no such line: NaN is still an error
    (tmp_path / "other.csv").write_text("# fs_hz: 100\ngyro_x[rad/s]\n" + "0\nnan\n" * 200)
    assert not marks_gaps(tmp_path / "other.csv")
    with pytest.raises(RecordingError, match="has an empty row at data row 2"):
        read_recording(tmp_path / "other.csv")
    # the same without a time column but with the line: its nan rows are the gap (before:
    # "has an empty row")
    (tmp_path / "mine.csv").write_text(
        "# gaps: nan\n# fs_hz: 100\ngyro_x[rad/s]\n" + "0.1\n" * 300 + "nan\n" * 99 + "0.1\n" * 300
    )
    gappy = read_recording(tmp_path / "mine.csv")
    assert np.isnan(gappy.samples[300:399]).all() and gappy.n_samples == 699


def test_a_time_column_that_does_not_begin_at_0_is_noted_and_said_in_a_span(
    tmp_path: Path,
) -> None:
    # before: the first time stamp was kept nowhere, and a span typed in the file's own clock
    # (105-110 s of a file from 100 s) was refused without saying why
    from tremorlab.recordings import write_recording

    rows = "".join(f"{100 + i / 100:.2f},{np.sin(i / 5):.4f}\n" for i in range(1000))
    rec = read_recording(_write(tmp_path, "time_s,acc_x[g]\n" + rows))
    assert rec.metadata["time_offset_s"] == 100.0 and rec.duration_s == pytest.approx(10.0)
    with pytest.raises(RecordingError) as err:
        rec.slice_time(105.0, 110.0)
    assert str(err.value) == (
        "the time span 105-110 s holds no samples of this 10.000 s recording (times count from "
        "its first sample; the file's own time column begins at 100 s, so its 105-110 s is "
        "5-10 s here)"
    )
    assert rec.slice_time(5.0, 10.0).n_samples == 500
    # TremorLab's CSV export writes times from 0 and the offset as a comment line: read back
    again = read_recording(write_recording(rec, tmp_path / "again.csv"))
    assert again.metadata["time_offset_s"] == 100.0


@pytest.mark.parametrize("header", ["sample[1],time[ms],gyro_x[deg/s]", "acc_x[g],time_s"])
def test_a_time_column_past_the_first_is_refused_as_such(tmp_path: Path, header: str) -> None:
    # before: time[ms] in column 2 was read as a channel (a ramp analysed as "other"), and the
    # message said the file had no time column
    rows = "".join(f"{i},{i * 10},{i % 3}\n" for i in range(200))
    if header.count(",") == 1:
        rows = "".join(f"{i % 3},{i / 100}\n" for i in range(200))
    with pytest.raises(RecordingError, match=r"^column 2 '[^']+' is a time column: a time column"):
        read_recording(_write(tmp_path, f"{header}\n{rows}"), fs_hz=100)


def test_an_unclosed_quote_and_an_underscore_number_are_said_in_the_files_lines(
    tmp_path: Path,
) -> None:
    # before: pandas' own words ("Error tokenizing data. C error: EOF inside string starting
    # at row 100", its row, not the file's line; "cannot safely convert passed user dtype")
    rows = ["time_s,acc_x[g]", *(f"{i / 100:.2f},1" for i in range(100)), '1.00,"1', "1.01,1"]
    with pytest.raises(RecordingError) as err:
        read_recording(_write(tmp_path, "# a: b\n" + "\n".join(rows) + "\n"))
    assert str(err.value).endswith(
        'line 103 opens a double quote (") that is never closed: the rest of the file would be '
        "one text field; remove it or close it"
    ), str(err.value)
    with pytest.raises(RecordingError, match=r"line 3 holds '1_000', where a number was expected"):
        read_recording(_write(tmp_path, "time_s,acc_x[g]\n0,1\n0.01,1_000\n0.02,1\n"))
