"""WFLC, BMFLC and KF-BMFLC: closed-form behaviour on sinusoids, and the shared contract."""

import math

import numpy as np
import pytest
from scipy import signal

from tremorlab.errors import AnalysisError
from tremorlab.tracking import TRACKERS, BMFLCTracker, KFBMFLCTracker, WFLCTracker, make_tracker
from tremorlab.tracking.evaluation import accuracy_percent
from tremorlab.tracking.frontend import BandPass

FS = 100.0


def _sine(f_hz: float, duration_s: float, amplitude: float = 1.0) -> np.ndarray:
    t = np.arange(round(duration_s * FS)) / FS
    return amplitude * np.sin(2 * np.pi * f_hz * t + 0.3)


def test_band_pass_front_end_is_scipys_filter() -> None:
    x = np.random.default_rng(0).standard_normal(500)
    bp = BandPass(FS, (3.0, 12.0), order=2)
    ours = np.array([bp.step(float(v)) for v in x])
    sos = signal.butter(2, (3.0, 12.0), btype="bandpass", fs=FS, output="sos")
    np.testing.assert_allclose(ours, signal.sosfilt(sos, x), atol=1e-12)


def test_wflc_converges_on_the_frequency_of_a_sine() -> None:
    # the WFLC is a frequency estimator: on a clean sine it settles on the sine's frequency
    x = _sine(7.0, 60.0, amplitude=0.01)  # the RMS normalisation makes the scale irrelevant
    est = WFLCTracker(FS, mu0=1e-3, mu1=1e-2).run(x)
    assert abs(float(np.median(est.frequency_hz[-1000:])) - 7.0) < 0.05


def test_bmflc_on_grid_sine() -> None:
    # 5 Hz lies on the 3-12 Hz, 0.2 Hz grid: LMS converges to the sine's own two weights, so
    # the estimate becomes exact and the weight-power centroid is 5 Hz
    x = _sine(5.0, 30.0)
    est = BMFLCTracker(FS, front_end_order=None, mu=0.003, df_hz=0.2).run(x)
    tail = slice(-1000, None)
    assert abs(float(np.median(est.frequency_hz[tail])) - 5.0) < 0.01
    assert accuracy_percent(x[tail], est.s_t[tail]) > 95.0


def test_kf_bmflc_tracks_a_sine_better_than_lms() -> None:
    x = _sine(5.3, 30.0) + 0.05 * np.random.default_rng(1).standard_normal(3000)
    clean = _sine(5.3, 30.0)
    tail = slice(-1500, None)
    kf = KFBMFLCTracker(FS, front_end_order=None).run(x)
    lms = BMFLCTracker(FS, front_end_order=None).run(x)
    acc_kf = accuracy_percent(clean[tail], kf.s_t[tail])
    assert acc_kf > 80.0
    assert acc_kf > accuracy_percent(clean[tail], lms.s_t[tail])
    assert abs(float(np.median(kf.frequency_hz[tail])) - 5.3) < 0.15


@pytest.mark.parametrize("name", TRACKERS)
def test_every_tracker_keeps_the_contract(name: str) -> None:
    x = _sine(6.0, 10.0)
    x[100:130] = np.nan
    x[500] = np.inf
    tracker = make_tracker(name, FS)
    est = tracker.run(x)
    assert len(est) == x.size
    assert est.coefficients.shape[0] == x.size
    for arr in (est.s_t, est.s_v, est.frequency_hz, est.tremor_power, est.amplitude):
        assert np.isfinite(arr).all()
    np.testing.assert_allclose(est.amplitude, 2.0 * np.sqrt(est.tremor_power))
    tracker.reset()
    again = tracker.run(x)
    assert np.array_equal(est.s_t, again.s_t)


@pytest.mark.parametrize("name", ["ekf", "bmflc", "kf-bmflc"])
@pytest.mark.parametrize("f_hz", [5.0, 5.05, 6.33])
def test_the_tremor_power_is_half_the_tremor_estimates_variance(name: str, f_hz: float) -> None:
    # SCIENCE.md: P is half the tremor variance (A²/4 for a sine of amplitude A), here of the
    # tracker's own ŝ_t, on the grid (5 Hz) or between its points. The BMFLC had summed its
    # grid's weights, which are not orthogonal: P = 7.2 at 5.05 Hz where ŝ_t's variance gave
    # 0.063 (and three times over within a steady sine); a test had checked that sum against
    # itself
    est = make_tracker(name, FS).run(_sine(f_hz, 40.0, amplitude=2.0))
    tail = slice(-2000, None)
    half_variance = 0.5 * float(np.var(est.s_t[tail]))
    assert float(np.mean(est.tremor_power[tail])) == pytest.approx(half_variance, rel=0.05)
    if name != "bmflc":  # (its published step is near LMS's limit: ŝ_t itself is poor)
        assert half_variance == pytest.approx(1.0, rel=0.2)


def test_the_bmflc_tremor_power_of_a_sine_it_tracks_is_a_squared_over_4() -> None:
    # against the truth, where its ŝ_t is right: a sine on its grid, the step of the
    # accuracy test, no front end (P followed any ŝ_t, right or wrong, in the test above)
    est = BMFLCTracker(FS, mu=0.003, df_hz=0.2, front_end_order=None).run(_sine(5.0, 40.0, 2.0))
    assert float(np.mean(est.tremor_power[-2000:])) == pytest.approx(1.0, rel=0.05)


def test_wflc_tremor_power_is_its_harmonics(name: str = "wflc") -> None:
    # the WFLC's coefficients are the harmonics of its one frequency (orthogonal): P is
    # Σ (a_h² + b_h²) / 4 of them; locked on a clean sine (a larger step than the published
    # defaults, which do not lock at 100 Hz: docs/tracking.md), A²/4
    est = WFLCTracker(FS, mu0=1e-3, mu1=1e-2).run(_sine(7.0, 60.0, amplitude=2.0))
    np.testing.assert_allclose(est.tremor_power, 0.25 * (est.coefficients**2).sum(axis=1))
    assert float(np.mean(est.tremor_power[-1000:])) == pytest.approx(1.0, rel=0.10)


def test_diverging_lms_is_restarted_not_propagated() -> None:
    est = BMFLCTracker(FS, mu=0.2).run(_sine(6.0, 20.0))  # far beyond LMS stability
    assert np.isfinite(est.s_t).all() and np.all(np.abs(est.s_t) <= 1e4 + 1)
    assert all(math.isfinite(v) for v in est.tremor_power)


def test_registry_refuses_unknown_names_and_options() -> None:
    with pytest.raises(AnalysisError, match="unknown tracker 'kalman'"):
        make_tracker("kalman", FS)
    with pytest.raises(AnalysisError, match="does not accept"):
        make_tracker("wflc", FS, mu=0.1)
