"""The report on a recording shaped like Gebai et al.'s data set (60 s, 5 kHz, acc + ECR/FCR)."""

from typing import Any

import pytest

from tremorlab.recordings import Recording
from tremorlab.reports import build_report


@pytest.fixture(scope="module")
def report(paper_shaped: tuple[Recording, dict[str, Any]]) -> dict[str, Any]:
    return build_report(paper_shaped[0])


def test_dominant_peak_and_band(
    report: dict[str, Any], paper_shaped: tuple[Recording, dict[str, Any]]
) -> None:
    truth = paper_shaped[1]
    d = report["dominant"]
    assert d["channel"] == "acc_principal"
    assert d["peak_frequency_hz"] == pytest.approx(6.6, abs=0.1)
    f1, f2 = d["half_power_band_hz"]
    g1, g2 = truth["acc_half_power_band_hz"]
    assert (g1, g2) == pytest.approx((6.2, 7.0), abs=0.01)  # as generated
    assert f1 == pytest.approx(g1, abs=0.2)
    assert f2 == pytest.approx(g2, abs=0.2)
    assert any(abs(h - 13.2) < 0.25 for h in d["harmonics_hz"])
    assert d["tremor_detected"]


def test_every_channel_sees_both_peaks(report: dict[str, Any]) -> None:
    for m in report["channels"]:
        assert m["peak_frequency_hz"] == pytest.approx(6.6, abs=0.15), m["name"]
        assert any(abs(h - 13.2) < 0.3 for h in m["harmonics_hz"]), m["name"]


def test_emg_damping_is_reported_raw_and_corrected(report: dict[str, Any]) -> None:
    ecr = next(m for m in report["channels"] if m["name"] == "emg_ecr")
    # processed as the paper (50 Hz, 256-point Hamming), the ECR reads the paper's 2.8%, as
    # it read it off its own PSD; corrected for the window, the mode's own 1.25% as generated.
    # (Before, the generator was damped 2.8% and read 4.0%: the paper's figure taken as the
    # mode's, window and all)
    assert ecr["damping_ratio"] == pytest.approx(0.028, abs=0.004)
    assert ecr["damping_ratio_corrected"] == pytest.approx(0.0125, rel=0.3)
    assert ecr["damping_bias_pct"] > 50


def test_coherence_high_at_the_peak(report: dict[str, Any]) -> None:
    pairs = {(c["emg"], c["acc"]): c for c in report["coherence"]}
    for emg in ("emg_ecr", "emg_fcr"):
        c = pairs[(emg, "acc_principal")]
        assert c["frequency_hz"] == pytest.approx(6.6, abs=0.2)
        assert c["value"] > 0.8


def test_principal_axis_is_the_generated_direction(
    report: dict[str, Any], paper_shaped: tuple[Recording, dict[str, Any]]
) -> None:
    import numpy as np

    gain = np.array(paper_shaped[1]["acc_axes_gain"])
    axis = next(a for a in report["principal_axes"] if a["name"] == "acc_principal")
    assert abs(float(np.dot(axis["direction"], gain / np.linalg.norm(gain)))) > 0.999


def test_schema_keys_and_states_resolution(report: dict[str, Any]) -> None:
    assert report["recording"]["duration_s"] == pytest.approx(60.0)
    assert report["recording"]["fs_hz"] == 5000.0
    a = report["analysis"]
    assert (a["fs_hz"], a["highpass_hz"], a["window"], a["nperseg"], a["overlap"]) == (
        50.0,
        1.5,
        "hamming",
        256,
        0.8,
    )
    assert a["frequency_resolution_hz"] == pytest.approx(50 / 256)
    assert a["window_half_power_bandwidth_hz"] == pytest.approx(0.254, abs=0.01)
    for key in (
        "name",
        "unit",
        "peak_frequency_hz",
        "half_power_band_hz",
        "damping_ratio",
        "harmonics_hz",
        "band_power",
        "rms",
        "amplitude",
        "amplitude_unit",
    ):
        assert key in report["channels"][0]
    for key in ("channel", "peak_frequency_hz", "half_power_band_hz", "damping_ratio"):
        assert key in report["dominant"]
    for key in ("emg", "acc", "frequency_hz", "value"):
        assert key in report["coherence"][0]
    assert 0.9 <= report["tremor_time_fraction"] <= 1.0
    assert any("biased upwards" in n for n in report["notes"])


def test_amplitudes_in_clinical_units(report: dict[str, Any]) -> None:
    import math

    acc = next(m for m in report["principal_axes"] if m["name"] == "acc_principal")
    assert acc["amplitude_unit"] == "cm"
    # displacement at the peak, sqrt(2 P_peak) / (2π f)², in cm (closed forms of a sine with a
    # harmonic and over noise: test_closed_forms.py); the band's power holds the 13.2 Hz
    # harmonic and the resonance's tails too, so its conversion at 6.6 Hz reads larger
    w = 2 * math.pi * acc["peak_frequency_hz"]
    assert 0.5 < acc["amplitude"] / (100 * math.sqrt(2 * acc["band_power"]) / w**2) < 0.95
    assert acc["rms"] == pytest.approx(math.sqrt(acc["band_power"]))
