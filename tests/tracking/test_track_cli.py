"""``tremorlab track``: the CSV it writes, the default channel, and bad input as exit 2."""

import csv
from pathlib import Path

import numpy as np
import pytest

from tremorlab.cli import main
from tremorlab.cli.track import TRACKER_NAMES
from tremorlab.recordings import Channel, Recording, write_recording
from tremorlab.tracking import TRACKERS
from tremorlab.tracking.scenarios import tremor_signal


def _recording(tmp_path: Path, *, kinds: str = "gyro") -> Path:
    fs, n = 100.0, 1500
    tremor = tremor_signal(np.full(n, 5.5), fs)  # rad/s
    rng = np.random.default_rng(0)
    if kinds == "gyro":
        # written in deg/s: the tracker must see rad/s
        direction = np.array([0.8, 0.6, 0.0])
        data = np.degrees(tremor[:, None] * direction) + 0.05 * rng.standard_normal((n, 3))
        chans = [Channel.parse(f"gyro_{a}", "deg/s") for a in "xyz"]
        rec = Recording.from_display_units(data, fs, chans)
    else:
        rec = Recording(rng.standard_normal((n, 1)) * 1e-3, fs, (Channel.parse("emg", "V"),))
    return write_recording(rec, tmp_path / "rec.csv")


def _fail(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tremorlab: "), err
    assert "Traceback" not in err
    return lines[0]


def test_csv_rows_in_si(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = _recording(tmp_path)
    out = tmp_path / "track.csv"
    assert main(["track", str(src), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "gyro_principal" in err and "\r" not in err  # no progress bar when not a terminal
    # the units the columns are in (the file holds none; the report's amplitude is in degrees)
    assert "s_t, s_v and amplitude in rad/s, tremor_power in (rad/s)²" in err
    with out.open() as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["time_s", "s_t", "s_v", "frequency_hz", "tremor_power", "amplitude"]
    data = np.array(rows[1:], dtype=float)
    assert data.shape == (1500, 6)
    assert np.isfinite(data).all()
    np.testing.assert_allclose(data[:, 0], np.arange(1500) / 100.0, atol=1e-9)
    tail = data[500:]
    assert np.median(tail[:, 3]) == pytest.approx(5.5, abs=0.05)
    # the tremor has amplitude 1 rad/s along the principal axis (57.3 deg/s in the file)
    assert np.median(tail[:, 5]) == pytest.approx(1.0, rel=0.05)
    assert np.median(tail[:, 4]) == pytest.approx(0.25, rel=0.1)


def test_stdout_and_a_named_channel_and_a_baseline(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = _recording(tmp_path)
    assert main(["track", str(src), "--channel", "gyro_x", "--tracker", "kf-bmflc"]) == 0
    said = capsys.readouterr()
    lines = said.out.splitlines()
    assert lines[0].startswith("time_s,") and len(lines) == 1501
    assert "tracked gyro_x (kf-bmflc): s_t, s_v and amplitude in rad/s" in said.err


def test_bad_input_exits_2_with_one_sentence(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert "does not exist" in _fail(capsys, ["track", str(tmp_path / "nope.csv")])
    src = _recording(tmp_path)
    assert "no channel named 'wrist'" in _fail(capsys, ["track", str(src), "--channel", "wrist"])
    (tmp_path / "emg").mkdir()
    emg = _recording(tmp_path / "emg", kinds="emg")
    assert "no gyroscope or accelerometer" in _fail(capsys, ["track", str(emg)])
    (tmp_path / "junk.csv").write_text("this is not, a recording\n1,2\n")
    _fail(capsys, ["track", str(tmp_path / "junk.csv")])
    assert "cannot write" in _fail(
        capsys, ["track", str(src), "--out", str(tmp_path / "rec.csv" / "x.csv")]
    )


def test_cli_offers_every_tracker_of_the_registry() -> None:
    assert TRACKER_NAMES == TRACKERS


@pytest.mark.parametrize(
    ("rows", "found"),
    [
        # a short recording of a 2-axis gyroscope: fewer samples than the band-pass's padding
        ("".join(f"{i / 100:.2f},{np.sin(i):.4f},{np.cos(i):.4f}\n" for i in range(20)), ": "),
        # one axis all NaN: no sample has every axis
        (
            "".join(f"{i / 100:.2f},nan,{np.cos(i):.4f}\n" for i in range(500)),
            " (0 of 500 samples have every axis): ",
        ),
    ],
)
def test_too_few_complete_samples_for_the_principal_axis(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], rows: str, found: str
) -> None:
    src = tmp_path / "two_axes.csv"
    src.write_text("time_s,gyro_x[deg/s],gyro_y[deg/s]\n" + rows)
    line = _fail(capsys, ["track", str(src)])
    n = 20 if found == ": " else 0
    assert (
        f"cannot find the principal axis of gyro_x, gyro_y{found}a principal axis in 3-12 Hz "
        f"needs more than 27 samples, found {n}; track one of them with --channel"
    ) in line


def test_of_two_wrists_the_default_is_the_one_with_more_tremor() -> None:
    """Two 3-axis gyroscopes: the principal axis of the wrist with more band power (before,
    one axis over all six channels, which mixed the two hands)."""
    from tremorlab.cli.track import tracked_signal

    fs, n = 100.0, 3000
    t = np.arange(n) / fs
    rng = np.random.default_rng(2)
    weak, strong = 0.05 * np.sin(2 * np.pi * 4 * t), 0.4 * np.sin(2 * np.pi * 6 * t)
    chans = [Channel.parse(f"gyro_{side}_{a}", "rad/s") for side in ("l", "r") for a in "xyz"]
    data = np.column_stack([weak, 0 * t, 0 * t, 0 * t, strong, 0.5 * strong])
    rec = Recording(data + 1e-3 * rng.standard_normal((n, 6)), fs, tuple(chans))
    name, signal = tracked_signal(rec, None)
    assert name == "gyro_r_principal"
    # the right wrist's axis: its whole amplitude, nothing of the left's 4 Hz
    assert np.std(signal) == pytest.approx(np.hypot(0.4, 0.2) / np.sqrt(2), rel=0.02)
    assert tracked_signal(rec.select([c.name for c in chans[:3]]), None)[0] == "gyro_principal"
