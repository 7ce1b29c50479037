"""Reports of pure sines: numbers against their closed forms."""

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
