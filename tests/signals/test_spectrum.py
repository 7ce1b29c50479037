"""Closed forms of the Welch PSD and the peak estimator."""

import numpy as np
import pytest
from scipy import signal

from tremorlab.errors import AnalysisError
from tremorlab.signals import band_power, find_peak, welch_psd
from tremorlab.signals.peaks import median
from tremorlab.signals.spectrum import periodogram_psd
from tremorlab.signals.synthetic import sine


@pytest.mark.parametrize("f_hz", [4.0, 5.37, 6.6, 6.7, 9.91, 13.2])
@pytest.mark.parametrize("amplitude", [0.3, 2.0])
def test_sine_peak_power_is_a2_over_2_and_frequency_within_0_02_hz(
    f_hz: float, amplitude: float
) -> None:
    fs = 50.0
    x = sine(fs, 60.0, f_hz, amplitude, phase_rad=0.3)
    spec = welch_psd(x, fs)
    peak = find_peak(spec.frequency_hz, spec.psd[:, 0], (2.0, 20.0))
    assert peak is not None
    assert abs(peak.frequency_hz - f_hz) < 0.02
    # Window-corrected: the lobe integral of a density PSD is the sine's mean power A²/2,
    # wherever the sine falls between bins (Hamming side lobes hold < 0.1%).
    assert peak.power == pytest.approx(amplitude**2 / 2, rel=0.005)
    # and the whole band holds the variance too
    assert band_power(spec.frequency_hz, spec.psd[:, 0], (2.0, 20.0)) == pytest.approx(
        amplitude**2 / 2, rel=0.005
    )


def test_white_noise_level_is_2_sigma2_over_fs() -> None:
    rng = np.random.default_rng(0)
    sigma, fs = 0.7, 50.0
    x = sigma * rng.standard_normal(int(fs * 3600))
    spec = welch_psd(x, fs)
    level = spec.psd[5:-5, 0].mean()
    assert level == pytest.approx(2 * sigma**2 / fs, rel=0.02)


def test_too_short_signal_is_refused() -> None:
    with pytest.raises(AnalysisError, match="shorter than one analysis window"):
        welch_psd(np.zeros(100), 50.0)


def test_falling_spectrum_has_no_peak() -> None:
    f = np.linspace(0, 25, 129)
    p = 1.0 / (1.0 + f**2)
    assert find_peak(f, p, (3.0, 12.0)) is None
    assert find_peak(f, p, (3.0, 12.0), local_max=False) is not None


@pytest.mark.parametrize("n", [8, 9, 256, 2000, 2001])
def test_one_window_periodogram_equals_welch_with_one_segment(n: int) -> None:
    rng = np.random.default_rng(n)
    x = 3.0 + rng.standard_normal(n)
    fast = periodogram_psd(x, 1000.0)
    ref = welch_psd(x, 1000.0, nperseg=n, overlap=0.0)
    np.testing.assert_allclose(fast.frequency_hz, ref.frequency_hz, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.psd, ref.psd, rtol=1e-10, atol=1e-15)
    assert (fast.nperseg, fast.noverlap, fast.psd.shape) == (n, 0, ref.psd.shape)


def test_one_window_periodogram_refuses_short_or_multichannel_input() -> None:
    with pytest.raises(AnalysisError, match="at least 8 points"):
        periodogram_psd(np.ones(7), 100.0)
    with pytest.raises(AnalysisError, match="one channel"):
        periodogram_psd(np.ones((100, 2)), 100.0)


@pytest.mark.parametrize("n", [1, 2, 3, 36, 37, 1000])
def test_median_is_numpys(n: int) -> None:
    values = np.random.default_rng(n).exponential(size=n)
    assert median(values) == float(np.median(values))
    values[n // 2] = np.nan
    assert np.isnan(median(values))


def test_median_of_nothing_is_nan_and_of_a_table_is_of_all_its_values() -> None:
    assert np.isnan(median(np.array([])))
    table = np.random.default_rng(3).normal(size=(6, 5))
    assert median(table) == float(np.median(table))


@pytest.mark.parametrize(
    ("f_hz", "band_hz"),
    [
        (3.0, (3.0, 12.0)),  # PD rest tremor at the band's lower edge: its top bin is 2.93 Hz
        (6.6, (3.0, 6.6)),  # the paper's 6.6 Hz at a band's upper edge: its top bin is 6.64 Hz
    ],
)
def test_a_sine_on_the_band_edge_is_found_at_its_frequency(
    f_hz: float, band_hz: tuple[float, float]
) -> None:
    # The sine lies in the (closed) band, but the bin nearest it lies just outside: the peak is
    # the sine (A²/2 in its lobe), not a side lobe or nothing.
    fs = 50.0
    x = sine(fs, 60.0, f_hz, 2.0, phase_rad=0.3)
    spec = welch_psd(x, fs)
    peak = find_peak(spec.frequency_hz, spec.psd[:, 0], band_hz)
    assert peak is not None
    assert peak.frequency_hz == pytest.approx(f_hz, abs=0.02)
    assert peak.power == pytest.approx(2.0**2 / 2, rel=0.005)


def test_a_peak_just_outside_the_band_is_not_moved_into_it() -> None:
    fs = 50.0
    x = sine(fs, 60.0, 2.9, 2.0, phase_rad=0.3)
    spec = welch_psd(x, fs)
    peak = find_peak(spec.frequency_hz, spec.psd[:, 0], (3.0, 12.0))
    # whatever remains in the band is not the 2.9 Hz sine's lobe
    assert peak is None or peak.power < 1e-3


@pytest.mark.parametrize("n", [256, 255])
def test_band_power_over_every_bin_is_the_windowed_variance(n: int) -> None:
    # Parseval: the one-sided periodogram summed over all its bins, 0 Hz and Nyquist included,
    # times df is Σ (w (x - x̄))² / Σ w² exactly. A band's edges are inside it: over (0, fs/2)
    # band_power must give that sum (a signal with power at 0 Hz under the window and at
    # Nyquist, where an open band would drop a bin each)
    fs = 64.0
    rng = np.random.default_rng(3)
    i = np.arange(n)
    x = rng.standard_normal(n) + 0.8 * (-1.0) ** i + 0.5 * i / n
    spec = periodogram_psd(x, fs)
    w = signal.get_window("hamming", n)  # periodic, as welch and periodogram_psd use it
    expected = float(np.sum((w * (x - x.mean())) ** 2) / np.sum(w**2))
    top = float(spec.frequency_hz[-1])
    assert band_power(spec.frequency_hz, spec.psd[:, 0], (0.0, top)) == pytest.approx(
        expected, rel=1e-12
    )
