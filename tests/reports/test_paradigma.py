"""The real ParaDigMa recording against ParaDigMa's own tremor windows."""

from typing import Any

import pytest

from tremorlab.recordings import Recording
from tremorlab.reports import ReportParams, build_report


def _agreeing_windows(recording: Recording, windows: list[dict[str, Any]], kind: str) -> int:
    tremor = [w for w in windows if w["tremor"]]
    assert len(tremor) == 15
    channels = tuple(c.name for c in recording.of_kind(kind))
    agree = 0
    for w in tremor:
        # ParaDigMa's windows are 4 s: one 4 s Hamming window at 50 Hz (200 points)
        params = ReportParams(
            start_s=w["start_s"], end_s=w["start_s"] + 4.0, channels=channels, nperseg=200
        )
        report = build_report(recording, params, include_spectra=False)
        ours = report["dominant"]["peak_frequency_hz"]
        agree += ours is not None and abs(ours - w["freq_peak_hz"]) <= 0.5
    return agree


def test_gyroscope_peak_agrees_with_paradigma_in_tremor_windows(
    paradigma: Recording, paradigma_windows: list[dict[str, Any]]
) -> None:
    assert _agreeing_windows(paradigma, paradigma_windows, "gyro") >= 12  # 14 on 2026-12-24


def test_gravity_does_not_hide_the_accelerometers_tremor(
    paradigma: Recording, paradigma_windows: list[dict[str, Any]]
) -> None:
    """The accelerometers alone (gravity on them): before the resampler kept the offset out of
    its filter, its ringing at the ends of each span took the principal axis towards gravity
    (5 of ParaDigMa's 15 tremor windows agreed; peaks at 10-12 Hz), and 310-340 s, where
    ParaDigMa flags tremor at 4.3-5.8 Hz, read 8.9 Hz with no tremor."""
    assert _agreeing_windows(paradigma, paradigma_windows, "acc") >= 10  # 10 on 2026-12-24
    acc = tuple(c.name for c in paradigma.of_kind("acc"))
    span = build_report(
        paradigma, ReportParams(start_s=310, end_s=340, channels=acc), include_spectra=False
    )
    assert 4.3 <= span["dominant"]["peak_frequency_hz"] <= 5.8
    assert span["tremor_time_fraction"] > 0.5


def test_whole_recording_report(paradigma: Recording) -> None:
    report = build_report(paradigma)
    assert report["dominant"]["channel"] == "gyro_principal"
    assert report["recording"]["fs_hz"] == pytest.approx(99.82, abs=0.01)
    assert report["analysis"]["fs_hz"] == pytest.approx(49.91, abs=0.01)  # 100 Hz -> ~50 Hz
    assert {m["amplitude_unit"] for m in report["channels"]} == {"cm", "deg"}
    assert 0.0 <= report["tremor_time_fraction"] <= 1.0
