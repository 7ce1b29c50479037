"""``tremorlab report`` on the command line: outputs, and bad input as exit 2 + one sentence."""

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import PARADIGMA_PREPARED
from tremorlab.cli import main
from tremorlab.recordings import write_recording
from tremorlab.recordings.synthetic import paper_shaped_recording


def _fail(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert lines[0].startswith("tremorlab: ")
    return lines[0]


def test_json_on_stdout(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["report", str(PARADIGMA_PREPARED), "--compact"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["dominant"]["channel"] == "gyro_principal"
    assert "spectra" not in report


def test_html_and_pdf_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec, _ = paper_shaped_recording(seed=1, duration_s=30.0, fs_hz=1000.0)
    edf = write_recording(rec, tmp_path / "p.edf")
    assert main(["report", str(edf), "--format", "html", "--out", str(tmp_path / "r.html")]) == 0
    assert (tmp_path / "r.html").read_text().startswith("<!DOCTYPE html>")
    assert main(["report", str(edf), "--format", "pdf", "--out", str(tmp_path / "r.pdf")]) == 0
    assert (tmp_path / "r.pdf").read_bytes().startswith(b"%PDF")
    # each file written is said, as the PDF's was (before: nothing for HTML and JSON)
    said = capsys.readouterr().err
    assert f"wrote {tmp_path / 'r.html'}" in said and f"wrote {tmp_path / 'r.pdf'}" in said


def test_entry_point_runs_as_a_program(tmp_path: Path) -> None:
    bad = tmp_path / "empty.csv"
    bad.write_text("")
    proc = subprocess.run(
        [sys.executable, "-m", "tremorlab.cli", "report", str(bad)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == "tremorlab: empty.csv is empty"


def _csv(tmp_path: Path, name: str, text: str) -> str:
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def _tone_rows(fs: float, seconds: float, f: float = 6.0) -> str:
    t = np.arange(int(fs * seconds)) / fs
    return "".join(f"{ti:.5f},{np.sin(2 * np.pi * f * ti):.5f}\n" for ti in t)


def _tone_csv_with(tmp_path: Path, name: str, cells: dict[int, str]) -> str:
    """20 s of a 6 Hz tone at 100 Hz in acc_x[g], with the samples at ``cells`` replaced."""
    rows = _tone_rows(100, 20).splitlines()
    for i, cell in cells.items():
        rows[i] = f"{rows[i].split(',')[0]},{cell}"
    return _csv(tmp_path, name, "time_s,acc_x[g]\n" + "\n".join(rows) + "\n")


def test_bad_inputs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    head = "time_s,acc_x[g]\n"
    cases = {
        "empty": (_csv(tmp_path, "a.csv", ""), "a.csv is empty"),
        "truncated": (_csv(tmp_path, "b.csv", head + "0,1\n0.01,2\n0.0"), "looks truncated"),
        "unknown column": (
            _csv(tmp_path, "c.csv", "time_s,foo\n0,1\n"),
            "column 2 'foo' is not of the form",
        ),
        "non-monotonic": (
            _csv(tmp_path, "d.csv", head + "0,1\n0.02,1\n0.01,1\n"),
            "time goes backwards",
        ),
        "duplicated": (
            _csv(tmp_path, "e.csv", head + "0,1\n0,1\n"),
            "duplicated time 0 s at lines 2 and 3",
        ),
        "nan": (
            _csv(
                tmp_path,
                "f.csv",
                head
                + _tone_rows(100, 20)
                .replace("\n0.50000,", "\n0.50000,nan#", 1)
                .replace("nan#", "")
                .replace("0.50000,", "0.50000,nan,", 0),
            ),
            None,
        ),
        "rate too low": (
            _csv(tmp_path, "g.csv", head + _tone_rows(20, 60, 3.0)),
            "too low for the tremor band",
        ),
        "too short": (
            _csv(tmp_path, "h.csv", head + _tone_rows(100, 3)),
            "shorter than one analysis window",
        ),
        "missing": (str(tmp_path / "nope.csv"), "does not exist"),
        "unknown format": (_csv(tmp_path, "i.dat", "hello"), "cannot tell the format of i.dat"),
    }
    for name, (path, message) in cases.items():
        if message is None:
            continue
        line = _fail(capsys, ["report", path])
        assert message in line, (name, line)


def test_nan_samples_are_counted_and_located(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _tone_csv_with(tmp_path, "n.csv", dict.fromkeys((150, 151, 900), "nan"))
    line = _fail(capsys, ["report", path])
    assert "3 NaN or infinite samples (acc_x: 3 (first at sample 150, 1.500 s))" in line


def test_a_corrupt_sample_is_refused_not_reported_as_no_tremor(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _tone_csv_with(tmp_path, "h.csv", {1000: "1e200"})
    line = _fail(capsys, ["report", path])
    assert "1 sample beyond any sensor's range (acc_x: 1 (first at sample 1000, 10.000 s))" in line


def test_a_live_sessions_stored_sensor_fault_is_a_gap_in_its_report(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # TremorLab's own format, where NaN marks a gap: a session stored before the live path took
    # such values as missing holds the fault as it came. Refused outright, it could no longer
    # be reported at all; it is a gap, and the report covers the longest stretch without one
    rec, _ = paper_shaped_recording(seed=1, duration_s=30.0, fs_hz=100.0)
    samples = rec.samples.copy()
    samples[2000, 0] = 3.4e38
    path = write_recording(replace(rec, samples=samples), tmp_path / "s.tlrec")
    assert main(["report", str(path), "--compact"]) == 0
    notes = json.loads(capsys.readouterr().out)["notes"]
    assert (
        "The recording holds 1 sample beyond any sensor's range (a sensor fault): taken as missing."
        in notes
    )
    assert any(n.startswith("The recording misses 1 samples") for n in notes), notes


def test_size_limit_from_settings(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from tremorlab.config import get_settings

    path = _csv(tmp_path, "big.csv", "time_s,acc_x[g]\n" + _tone_rows(100, 60))
    monkeypatch.setenv("TREMORLAB_MAX_RECORDING_BYTES", "1000")
    get_settings.cache_clear()
    try:
        line = _fail(capsys, ["report", path])
    finally:
        get_settings.cache_clear()
    assert "big.csv is 101.6 KiB, over the 1000 bytes limit (TREMORLAB_MAX_RECORDING_BYTES)" in line


def test_bad_parameters(capsys: pytest.CaptureFixture[str]) -> None:
    line = _fail(capsys, ["report", str(PARADIGMA_PREPARED), "--highpass", "5"])
    assert "must be below the tremor band" in line
    line = _fail(capsys, ["report", str(PARADIGMA_PREPARED), "--channels", "emg_x"])
    assert "no channel named 'emg_x'" in line


@pytest.mark.parametrize(
    ("option", "value", "name"),
    [
        ("--start", "nan", "start_s"),
        ("--start", "inf", "start_s"),
        ("--end", "inf", "end_s"),
        ("--target-fs", "nan", "target_fs_hz"),
        ("--highpass", "nan", "highpass_hz"),
    ],
)
def test_non_finite_parameters_are_refused(
    capsys: pytest.CaptureFixture[str], option: str, value: str, name: str
) -> None:
    # argparse's float() takes "nan" and "inf": NaN passes every range check, inf has no sample
    line = _fail(capsys, ["report", str(PARADIGMA_PREPARED), option, value])
    assert f"the report parameter {name} must be finite, not {value}" in line


def test_a_time_span_is_named_as_such(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # before: "the time span 100.0-None s holds no samples", and a 2 s span of a 20 s recording
    # refused as "the recording is 2.00 s long"
    path = _csv(tmp_path, "s.csv", "time_s,acc_x[g]\n" + _tone_rows(100, 20))
    line = _fail(capsys, ["report", path, "--start", "100"])
    assert "the time span from 100 s to the end holds no samples of this 20.000 s recording" in line
    line = _fail(capsys, ["report", path, "--start", "18"])
    assert (
        "the time span from 18 s to the end of the 20.00 s recording holds 2.00 s, shorter than "
        "one analysis window (5.12 s = 256 points at 50 Hz)"
    ) in line
    assert "the time span 1-3 s of the 20.00 s" in _fail(
        capsys, ["report", path, "--start", "1", "--end", "3"]
    )


def test_a_negative_time_span_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    # before: --start -5 was clipped to 0 by the slicing while the gap notes of a native file's
    # report added -5 s to their times
    line = _fail(capsys, ["report", str(PARADIGMA_PREPARED), "--start", "-5"])
    assert "start_s counts seconds from the recording's start: it cannot be negative (-5)" in line
    line = _fail(capsys, ["report", str(PARADIGMA_PREPARED), "--end", "-1"])
    assert "end_s counts seconds" in line


@pytest.mark.parametrize("command", ["report", "track"])
def test_the_help_names_every_format_the_readers_take(
    command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """``tremorlab report FILE.tlrec`` works (tremorlab record writes it): its help says so."""
    with pytest.raises(SystemExit) as done:
        main([command, "--help"])
    assert done.value.code == 0
    usage = " ".join(capsys.readouterr().out.split())
    for suffix in (".csv", ".edf", ".bdf", ".tlrec", "_meta.json", ".zip"):
        assert suffix in usage, (command, suffix)
