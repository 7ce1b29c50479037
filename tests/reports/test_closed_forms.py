"""Reports of pure sines: numbers against their closed forms."""

import math

import numpy as np
import pytest

from tremorlab.recordings import Channel, Recording
from tremorlab.reports import build_report

FS = 100.0
T = np.arange(int(FS * 60)) / FS


def _channel_report(values: np.ndarray, name: str, unit: str) -> dict[str, object]:
    rec = Recording.from_display_units(values[:, None], FS, [Channel.parse(name, unit)])
    report = build_report(rec, include_spectra=False)
    return report["channels"][0]  # type: ignore[no-any-return]


def test_a_tremor_on_the_band_edge_is_reported_at_its_frequency() -> None:
    # 3 Hz, the lower edge of the default 3-12 Hz band (PD rest tremor is 3-7 Hz): the bin
    # nearest it is 2.93 Hz, outside the band; it had been reported at a side lobe, 3.9 Hz.
    m = _channel_report(20.0 * np.sin(2 * np.pi * 3.0 * T), "gyro_x", "deg/s")
    assert m["peak_frequency_hz"] == pytest.approx(3.0, abs=0.02)
    assert m["tremor_detected"]
    # and at its amplitude, |ω| / (2π f): the band alone holds 38 % of the sine's power (the
    # amplitude had read 0.33° for 1.06°); the peak's main lobe holds it all
    assert m["amplitude"] == pytest.approx(20.0 / (2 * math.pi * 3.0), rel=0.02)


@pytest.mark.parametrize("f_hz", [3.1, 11.9, 12.0])
def test_a_tremor_near_either_band_edge_keeps_its_amplitude(f_hz: float) -> None:
    m = _channel_report(0.3 * np.sin(2 * np.pi * f_hz * T), "gyro_x", "rad/s")
    assert m["peak_frequency_hz"] == pytest.approx(f_hz, abs=0.02)
    assert m["amplitude"] == pytest.approx(math.degrees(0.3 / (2 * math.pi * f_hz)), rel=0.02)


@pytest.mark.parametrize(
    ("name", "unit", "amplitude", "expected", "expected_unit"),
    [
        # displacement |a| / (2π f)², in cm, of 0.1 g at 5 Hz (g = 9.80665 m/s²)
        ("acc_x", "g", 0.1, 100 * 0.1 * 9.80665 / (2 * math.pi * 5.0) ** 2, "cm"),
        ("acc_x", "m/s²", 0.5, 100 * 0.5 / (2 * math.pi * 5.0) ** 2, "cm"),
        # angle |ω| / (2π f), in degrees, of 20 deg/s at 5 Hz
        ("gyro_x", "deg/s", 20.0, 20.0 / (2 * math.pi * 5.0), "deg"),
        ("gyro_x", "rad/s", 0.3, math.degrees(0.3 / (2 * math.pi * 5.0)), "deg"),
        ("angle", "deg", 2.0, 2.0, "deg"),
    ],
)
def test_amplitude_in_clinical_units(
    name: str, unit: str, amplitude: float, expected: float, expected_unit: str
) -> None:
    m = _channel_report(amplitude * np.sin(2 * np.pi * 5.0 * T), name, unit)
    assert m["amplitude_unit"] == expected_unit
    assert m["amplitude"] == pytest.approx(expected, rel=0.01)


def test_the_amplitude_is_the_peaks_not_the_bands_harmonic_or_noise() -> None:
    # |a| / (2π f)² at the peak (SCIENCE.md section 3). Before, the whole 3-12 Hz band's power
    # was scaled by the fundamental's 2π f: a 10 Hz harmonic (inside the band) read as
    # displacement at 5 Hz, 0.0567 cm for 0.0507; sensor noise over a weak tremor, +53 %
    w = 2 * math.pi * 5.0
    with_harmonic = 0.5 * np.sin(w * T) + 0.25 * np.sin(2 * w * T + 1.0)
    m = _channel_report(with_harmonic, "acc_x", "m/s²")
    assert m["peak_frequency_hz"] == pytest.approx(5.0, abs=0.02)
    assert m["amplitude"] == pytest.approx(100 * 0.5 / w**2, rel=0.02)
    assert m["rms"] == pytest.approx(math.sqrt((0.5**2 + 0.25**2) / 2), rel=0.02)  # the band's
    gyro = _channel_report(0.8 * np.sin(w * T) + 0.4 * np.sin(2 * w * T + 1.0), "gyro_x", "rad/s")
    assert gyro["amplitude"] == pytest.approx(math.degrees(0.8 / w), rel=0.02)
    noisy = 0.05 * np.sin(w * T) + 0.1 * np.random.default_rng(0).standard_normal(T.size)
    m = _channel_report(noisy, "acc_x", "m/s²")
    assert m["tremor_detected"]
    assert m["amplitude"] == pytest.approx(100 * 0.05 / w**2, rel=0.08)


@pytest.mark.parametrize(
    ("name", "unit"),
    [
        ("acc_x", "1"),
        ("acc_x", "a.u."),
        ("acc_x", "N"),
        ("gyro_rate_x", "1"),
        ("theta", "1"),
        ("angle", "mm"),
    ],
)
def test_a_unit_that_is_not_the_kinds_keeps_the_amplitude_in_that_unit(
    name: str, unit: str
) -> None:
    # The kind comes from the name when the unit does not say (acc_x[1]); a dimensionless or
    # force signal is no acceleration in m/s², and an angle in mm no angle in rad: their
    # amplitude had been converted as such (100 a.u. at 5 Hz read as 10.1 cm; theta[1] as
    # 5729°). It is the sine's amplitude in the channel's own unit.
    ch = Channel.parse(name, unit)
    m = _channel_report(100.0 * np.sin(2 * np.pi * 5.0 * T), name, unit)
    assert m["kind"] in ("acc", "gyro", "angle")
    assert m["amplitude_unit"] == ch.unit
    assert m["amplitude"] == pytest.approx(100.0, rel=0.01)


def test_the_analysed_spans_start_time_is_its_first_samples() -> None:
    # docs/api.md: recording.start_time describes the analysed recording (after any time span);
    # a report from 12.5 s had said the recording's own start, 12.5 s early (and so did one of
    # the longest stretch after a gap, here from sample 2010: 20.1 s after the span's start)
    from datetime import UTC, datetime

    start = datetime(2025, 5, 1, 9, 0, tzinfo=UTC)
    x = np.sin(2 * np.pi * 6.0 * T)[:, None]
    rec = Recording.from_display_units(x, FS, [Channel.parse("acc_x", "g")], start_time=start)
    from tremorlab.reports import ReportParams

    report = build_report(rec, ReportParams(start_s=12.5), include_spectra=False)
    assert report["recording"]["start_time"] == "2025-05-01T09:00:12.500000Z"
    x = x.copy()
    x[3250:3260] = np.nan  # samples 2000-2009 of the span from 12.5 s
    rec = Recording.from_display_units(x, FS, [Channel.parse("acc_x", "g")], start_time=start)
    report = build_report(rec, ReportParams(start_s=12.5), include_spectra=False, gaps=True)
    assert report["recording"]["start_time"] == "2025-05-01T09:00:32.600000Z"


def _two_wrists(left: list[np.ndarray], right: list[np.ndarray], fs: float) -> Recording:
    rng = np.random.default_rng(1)
    chans = [Channel.parse(f"acc_{side}_{a}", "g") for side in ("left", "right") for a in "xyz"]
    data = np.column_stack(left + right) + 1e-4 * rng.standard_normal((len(left[0]), 6))
    return Recording.from_display_units(data, fs, chans)


def test_each_wrist_is_a_sensor_of_its_own() -> None:
    """Two 3-axis accelerometers: one principal axis each (before, one over all six channels:
    the right hand's 8 Hz tremor was missing from the axes, and the same tremor on both hands
    read sqrt(2) times each hand's amplitude)."""
    fs = 100.0
    t = np.arange(int(fs * 60)) / fs
    five, eight, zero = np.sin(2 * np.pi * 5 * t), np.sin(2 * np.pi * 8 * t + 1), 0 * t
    report = build_report(
        _two_wrists([0.05 * five, 0.03 * five, zero], [0.02 * eight, zero, 0.015 * eight], fs),
        include_spectra=False,
    )
    axes = {a["name"]: a for a in report["principal_axes"]}
    assert sorted(axes) == ["acc_left_principal", "acc_right_principal"]
    assert axes["acc_left_principal"]["channels"] == ["acc_left_x", "acc_left_y", "acc_left_z"]
    assert axes["acc_left_principal"]["peak_frequency_hz"] == pytest.approx(5.0, abs=0.1)
    assert axes["acc_right_principal"]["peak_frequency_hz"] == pytest.approx(8.0, abs=0.1)

    def cm(g: float, f: float) -> float:  # the displacement of a sine of g at f, in cm
        return 100 * g * 9.80665 / (2 * math.pi * f) ** 2

    assert axes["acc_left_principal"]["amplitude"] == pytest.approx(
        cm(math.hypot(0.05, 0.03), 5.0), rel=0.03
    )
    assert axes["acc_right_principal"]["amplitude"] == pytest.approx(
        cm(math.hypot(0.02, 0.015), 8.0), rel=0.03
    )
    # the dominant spectrum is the wrist with more tremor band power
    assert report["dominant"]["channel"] == "acc_left_principal"
    same = build_report(
        _two_wrists([0.05 * five, zero, zero], [0.05 * five, zero, zero], fs),
        include_spectra=False,
    )
    assert same["dominant"]["amplitude"] == pytest.approx(cm(0.05, 5.0), rel=0.03)


def test_one_sensor_keeps_its_name_and_unlettered_channels_stay_one_sensor() -> None:
    fs = 100.0
    t = np.arange(int(fs * 30)) / fs
    tremor = 0.05 * np.sin(2 * np.pi * 6 * t)
    for names in (("acc_x", "acc_y", "acc_z"), ("acc_1", "acc_2", "acc_3")):
        rec = Recording.from_display_units(
            np.column_stack([tremor, 0.5 * tremor, 0 * t]),
            fs,
            [Channel.parse(n, "g") for n in names],
        )
        assert [a["name"] for a in build_report(rec)["principal_axes"]] == ["acc_principal"]


def test_a_span_that_ends_after_the_recording_is_said() -> None:
    # a trial may end after its recording (60 s here, the trial 50-100 s): before, its report
    # covered 10 s of the 50 asked for and no note said so
    from tremorlab.reports import ReportParams

    rec = Recording.from_display_units(
        (0.3 * np.sin(2 * np.pi * 5.0 * T))[:, None], FS, [Channel.parse("gyro_x", "rad/s")]
    )
    report = build_report(rec, ReportParams(start_s=50.0, end_s=100.0), include_spectra=False)
    assert report["notes"][0] == (
        "The time span asked for, 50-100 s, ends after the recording does (60.00 s): this "
        "report covers 50-60 s."
    )
    whole = build_report(rec, ReportParams(end_s=60.0), include_spectra=False)
    assert not any("ends after" in n for n in whole["notes"])


def test_a_reports_start_time_is_utc_whatever_the_file_said() -> None:
    # docs/api.md promises UTC: an EDF's start (no zone) had none, read as local time by a
    # browser; a CSV's kept the file's offset
    from datetime import datetime, timedelta, timezone

    x = np.sin(2 * np.pi * 6.0 * T)[:, None]
    for start in (
        datetime(2025, 3, 4, 10, 0),
        datetime(2025, 3, 4, 12, 0, tzinfo=timezone(timedelta(hours=2))),
    ):
        rec = Recording.from_display_units(x, FS, [Channel.parse("acc_x", "g")], start_time=start)
        report = build_report(rec, include_spectra=False)
        assert report["recording"]["start_time"] == "2025-03-04T10:00:00Z"


def test_parameters_the_recording_cannot_honour_are_said() -> None:
    # a 500 Hz recording: the default EMG band (20-450 Hz) is cut at 225 Hz, and a 2000 Hz
    # target rate is not reached; before, only the analysis band's cut was said
    from tremorlab.reports import ReportParams

    t = np.arange(30000) / 500.0
    emg = 1e-4 * np.random.default_rng(0).standard_normal(t.size)
    rec = Recording(
        np.column_stack([0.3 * np.sin(2 * np.pi * 5.0 * t), emg]),
        500.0,
        (Channel("gyro_x", "rad/s", "gyro"), Channel("emg_ecr", "V", "emg")),
    )
    notes = build_report(rec, ReportParams(target_fs_hz=2000.0), include_spectra=False)["notes"]
    assert "The EMG band 20-450 Hz was cut at 225 Hz (0.45 of the 500 Hz rate)." in notes
    assert "The target rate 2000 Hz is above the recording's: it was analysed at 500 Hz." in notes
    plain = build_report(rec, ReportParams(emg_band_hz=(20.0, 200.0)), include_spectra=False)
    assert not any("cut at" in n or "target rate" in n for n in plain["notes"])
    # a rate just under twice the target is brought below it (99.7 -> 49.85 Hz): not a target
    # above the recording's
    slow = Recording(
        (0.3 * np.sin(2 * np.pi * 5.0 * np.arange(6000) / 99.7))[:, None],
        99.7,
        (Channel("gyro_x", "rad/s", "gyro"),),
    )
    assert not any("target rate" in n for n in build_report(slow, include_spectra=False)["notes"])
