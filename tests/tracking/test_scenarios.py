"""The scenarios' truths and the scoring functions, against closed forms."""

import math

import numpy as np
import pytest

from tremorlab.errors import AnalysisError
from tremorlab.tracking.evaluation import (
    accuracy_percent,
    causal_peak_frequency,
    convergence_time_s,
    rms,
    window_agreement,
    window_peak_hz,
)
from tremorlab.tracking.scenarios import SCENARIOS, make_scenario, tremor_signal


@pytest.mark.parametrize("name", SCENARIOS)
def test_scenario_truth_is_consistent(name: str) -> None:
    sc = make_scenario(name, duration_s=30.0, seed=1)
    assert sc.measured.shape == sc.s_t.shape == sc.frequency_hz.shape == (3000,)
    noise = sc.measured - sc.s_t - sc.s_v
    on = sc.tremor_power > 0
    snr_db = {"snr20": 20.0, "snr10": 10.0}.get(name, 30.0)
    assert rms(noise) == pytest.approx(rms(sc.s_t[on]) * 10 ** (-snr_db / 20), rel=0.05)
    assert np.isnan(sc.frequency_hz[~on]).all()


def test_power_is_half_the_tremor_variance() -> None:
    # for Σ A_h sin(hφ + θ_h), the variance is Σ A_h²/2 = 2 P
    sc = make_scenario("harmonics", duration_s=60.0)
    assert float(np.var(sc.s_t)) == pytest.approx(2 * sc.tremor_power[0], rel=1e-3)


def test_chirp_has_the_phase_it_claims() -> None:
    fs = 1000.0
    t = np.arange(round(30 * fs)) / fs
    f = 4.0 + 4.0 * t / 30.0
    x = tremor_signal(f, fs)
    exact = np.sin(2 * np.pi * (4.0 * t + 2.0 * t**2 / 30.0))  # φ = 2π ∫ f dt
    assert float(np.max(np.abs(x - exact))) < 1e-6


def test_accuracy_closed_forms() -> None:
    s = np.sin(np.linspace(0, 20, 500))
    assert accuracy_percent(s, s) == 100.0
    assert accuracy_percent(s, np.zeros_like(s)) == 0.0
    assert accuracy_percent(s, 0.5 * s) == pytest.approx(50.0)
    assert accuracy_percent(s, -s) == pytest.approx(-100.0)
    with pytest.raises(AnalysisError, match="same shape"):
        accuracy_percent(s, s[:-1])


def test_convergence_time() -> None:
    fs = 100.0
    true = np.full(1000, 5.0)
    est = np.where(np.arange(1000) < 250, 8.0, 5.1)
    assert convergence_time_s(true, est, fs) == pytest.approx(2.5, abs=0.51)
    assert math.isinf(convergence_time_s(true, np.full(1000, 7.0), fs))


def test_unknown_scenario_is_refused() -> None:
    with pytest.raises(AnalysisError, match="unknown tracking scenario"):
        make_scenario("earthquake")  # type: ignore[arg-type]


def test_window_peak_and_agreement_on_known_sines() -> None:
    fs = 100.0
    t = np.arange(0, 20.0, 1 / fs)
    f_true = np.where(t < 10.0, 5.0, 7.3)
    x = np.sin(2 * np.pi * np.cumsum(f_true) / fs)
    assert window_peak_hz(x, fs, 2.0) == pytest.approx(5.0, abs=0.02)
    assert window_peak_hz(x, fs, 12.0) == pytest.approx(7.3, abs=0.02)
    assert math.isnan(window_peak_hz(x, fs, 18.0))  # runs past the end
    gap = x.copy()
    gap[250] = np.nan
    assert math.isnan(window_peak_hz(gap, fs, 2.0))  # a missing sample in the window
    # the truth as the estimate agrees everywhere; 0.6 Hz off agrees nowhere; NaN is skipped
    estimate = f_true.copy()
    estimate[300:320] = np.nan
    a = window_agreement(estimate, x, fs, [2.0, 12.0])
    assert a.agree == 2 and a.median_error_hz < 0.02
    assert window_agreement(f_true + 0.6, x, fs, [2.0, 12.0]).agree == 0
    # an estimate 3 s late: right before the jump, wrong in the window after it
    late = np.concatenate([np.full(300, 5.0), f_true[:-300]])
    assert window_agreement(late, x, fs, [2.0, 10.0]).agree == 1
    # a window past the end: no reference, no estimate, no agreement, the median undefined
    past = window_agreement(f_true, x, fs, [2.0, 18.0, -10.0])
    assert past.agree == 1 and np.isnan(past.reference_hz[1:]).all()
    assert np.isnan(past.estimate_hz[1:]).all() and math.isnan(past.median_error_hz)
    with pytest.raises(AnalysisError, match="one frequency per sample"):
        window_agreement(f_true[:-1], x, fs, [2.0])


def test_causal_peak_frequency_is_causal_and_held() -> None:
    fs = 100.0
    t = np.arange(0, 20.0, 1 / fs)
    f_true = np.where(t < 10.0, 5.0, 7.3)
    x = np.sin(2 * np.pi * np.cumsum(f_true) / fs)
    f = causal_peak_frequency(x, fs, window_s=2.0, interval_s=0.5)
    assert np.isnan(f[:199]).all() and np.isfinite(f[199:]).all()
    assert np.allclose(f[199:1000], 5.0, atol=0.05)  # windows wholly before the jump
    assert np.allclose(f[1199:], 7.3, atol=0.05)  # from the first window wholly after the jump
    # held between recomputations, also while the window slides over the jump (recomputed on
    # every sample, this block would hold 50 different values)
    assert np.unique(f[1049:1099]).size == 1 and f[1049] != f[1099]
    # it cannot see the future: the signal after sample k does not change f[:k]
    y = x.copy()
    y[1000:] = 0.0
    assert np.array_equal(causal_peak_frequency(y, fs)[:1000], f[:1000], equal_nan=True)
