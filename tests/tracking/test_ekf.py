"""The EKF of Bó & Poignet: the figures the issue asks for, robustness, and its own algebra."""

import math
from typing import Any

import numpy as np
import pytest
from scipy import signal

from tremorlab.errors import AnalysisError
from tremorlab.tracking import EKFTracker, Estimate, NoiseLevels
from tremorlab.tracking import ekf as ekf_module
from tremorlab.tracking.evaluation import accuracy_percent, rms, score
from tremorlab.tracking.locking import _detrended, window_levels
from tremorlab.tracking.model import HarmonicModel
from tremorlab.tracking.scenarios import jerk_signal, make_scenario, tremor_signal


def test_stationary_frequency_and_accuracy() -> None:
    sc = make_scenario("stationary", duration_s=20.0, seed=3)
    est = EKFTracker(sc.fs_hz).run(sc.measured)
    after = slice(round(3.0 * sc.fs_hz), None)  # after convergence (it converges in < 1 s)
    error_hz = np.abs(est.frequency_hz[after] - 5.0)
    assert float(np.max(error_hz)) < 0.05
    assert accuracy_percent(sc.s_t[after], est.s_t[after]) >= 90.0


def test_power_converges_to_the_coefficients_power() -> None:
    # P = Σ (a_h² + b_h²) / 4 = Σ A_h² / 4: (1 + 0.5²) / 4 for the two-harmonic tremor
    for name, true_power in (("stationary", 0.25), ("harmonics", 1.25 / 4)):
        sc = make_scenario(name, duration_s=20.0, seed=4)
        est = EKFTracker(sc.fs_hz).run(sc.measured)
        tail = est.tremor_power[round(5 * sc.fs_hz) :]
        assert np.all(np.abs(tail - true_power) <= 0.10 * true_power), name
        assert np.allclose(est.amplitude, 2 * np.sqrt(est.tremor_power))


def test_large_slow_voluntary_motion_is_separated() -> None:
    sc = make_scenario("voluntary", duration_s=30.0, seed=5)
    assert rms(sc.s_v) > 4 * rms(sc.s_t)  # several times the tremor
    est = EKFTracker(sc.fs_hz).run(sc.measured)
    s = score(sc, est)
    assert s.accuracy_percent >= 85.0
    # the voluntary estimate follows the voluntary motion to a few percent of its RMS
    assert s.voluntary_rmse < 0.05 * rms(sc.s_v)
    i = round(2 * sc.fs_hz)
    assert np.corrcoef(sc.s_v[i:], est.s_v[i:])[0, 1] > 0.998


def test_frequency_change_is_followed() -> None:
    for name in ("drift", "chirp"):
        sc = make_scenario(name, duration_s=30.0, seed=6)
        s = score(sc, EKFTracker(sc.fs_hz).run(sc.measured))
        assert s.frequency_rmse_hz < 0.1, name
        assert s.accuracy_percent > 95.0, name


def test_relocks_after_tremor_stops_and_restarts_elsewhere() -> None:
    fs = 100.0
    t = np.arange(round(25 * fs)) / fs
    f = np.where(t < 15, 5.0, 7.5)
    s_t = tremor_signal(f, fs) * ((t < 10) | (t >= 15))
    rng = np.random.default_rng(7)
    tracker = EKFTracker(fs)
    est = tracker.run(s_t + 0.02 * rng.standard_normal(t.size))
    assert abs(np.median(est.frequency_hz[(t > 5) & (t < 10)]) - 5.0) < 0.05
    back = t >= 18  # three seconds after the restart
    assert np.max(np.abs(est.frequency_hz[back] - 7.5)) < 0.2
    assert accuracy_percent(s_t[back], est.s_t[back]) > 90.0
    # through the silence the frequency's variance grew; the walk finds 7.5 Hz by itself, and
    # no noise peak of the silence moved the tracker (the lock checks need a dominant peak)
    assert tracker.relocks == 0


def _jump(f1_hz: float, f2_hz: float, **options: Any) -> tuple[EKFTracker, np.ndarray]:
    """A tremor jumping from f1 to f2 at 15 s (no pause), 25 s at 100 Hz, 2% noise; returns the
    tracker and its frequency estimate three seconds after the jump onwards."""
    fs = 100.0
    t = np.arange(round(25 * fs)) / fs
    s_t = tremor_signal(np.where(t < 15, f1_hz, f2_hz), fs)
    tracker = EKFTracker(fs, **options)
    est = tracker.run(s_t + 0.02 * np.random.default_rng(7).standard_normal(t.size))
    return tracker, est.frequency_hz[t >= 18]


def test_a_far_jump_down_is_relocked() -> None:
    # 10 -> 3 Hz: too far for the frequency's walk, below the fundamental: the re-lock does it
    tracker, after = _jump(10.0, 3.0)
    assert tracker.relocks == 1 and tracker.promotions == 0
    assert np.max(np.abs(after - 3.0)) < 0.05
    # without the check the filter is still 0.5 Hz off three seconds later
    _, unchecked = _jump(10.0, 3.0, relock=False)
    assert np.max(np.abs(unchecked - 3.0)) > 0.4


def test_a_jump_up_to_a_harmonic_is_promoted() -> None:
    # 5 -> 16 Hz: the fundamental settles at 8 Hz with 16 Hz as its second harmonic, then the
    # sub-harmonic check makes the harmonic the fundamental
    tracker, after = _jump(5.0, 16.0)
    assert tracker.promotions >= 1
    assert np.max(np.abs(after - 16.0)) < 0.05
    _, unchecked = _jump(5.0, 16.0, relock=False)
    assert np.max(np.abs(unchecked - 16.0)) > 7.0  # stuck at 8 Hz


def test_dominance_of_the_window_peak() -> None:
    # a 6 Hz sine over 2 s at 100 Hz: the Hamming window's sidelobes are 43 dB down, so 3 Hz
    # (where nothing is) lies far below the peak and the peak's own frequency is 0 dB
    fs = 100.0
    t = np.arange(200) / fs
    sine = np.sin(2 * np.pi * 6.0 * t)
    levels = window_levels(sine, fs, (2.0, 20.0))
    assert levels is not None and levels.peak is not None
    assert abs(levels.peak.frequency_hz - 6.0) < 0.01
    assert levels.dominance_db(6.0) == 0.0
    assert levels.dominance_db(3.0) > 40.0
    # two sines of equal amplitude: neither dominates the other
    both = window_levels(sine + np.sin(2 * np.pi * 9.0 * t + 1.0), fs, (2.0, 20.0))
    assert both is not None and both.peak is not None
    other = 6.0 if abs(both.peak.frequency_hz - 9.0) < 0.1 else 9.0
    assert abs(both.dominance_db(other)) < 0.5


def test_near_equal_peaks_do_not_move_the_lock() -> None:
    # tremors at 4 and 7 Hz whose amplitudes trade places every 5 s (between 0.6 and 1): the
    # window's peak moves between them, but neither ever stands 20 dB above the other
    fs = 100.0
    t = np.arange(round(60 * fs)) / fs
    swing = 0.5 + 0.5 * np.sin(2 * np.pi * 0.1 * t)
    s = (1 - 0.4 * swing) * tremor_signal(np.full(t.size, 4.0), fs) + (
        1 - 0.4 * (1 - swing)
    ) * tremor_signal(np.full(t.size, 7.0), fs)
    s = s + 0.05 * np.random.default_rng(8).standard_normal(t.size)
    tracker = EKFTracker(fs)
    tracker.run(s)
    assert tracker.relocks == 0 and tracker.promotions == 0
    # with a 10 dB margin the same signal moves it (to and fro: 3.5 Hz with 7 Hz as harmonic)
    loose = EKFTracker(fs, lock_dominance_db=10.0)
    loose.run(s)
    assert loose.relocks + loose.promotions > 0


def test_missing_samples_are_predicted_and_no_nan_leaves() -> None:
    sc = make_scenario("stationary", duration_s=20.0, seed=8)
    x = sc.measured.copy()
    rng = np.random.default_rng(8)
    x[rng.random(x.size) < 0.1] = np.nan  # 10 % scattered losses
    x[1200:1250] = np.nan  # a 0.5 s gap
    x[1500] = np.inf
    x[1501] = -np.inf
    est = EKFTracker(sc.fs_hz).run(x)
    for arr in (est.s_t, est.s_v, est.frequency_hz, est.tremor_power, est.amplitude):
        assert np.isfinite(arr).all()
    # through the gap the harmonic model keeps predicting the tremor
    gap = slice(1200, 1250)
    assert accuracy_percent(sc.s_t[gap], est.s_t[gap]) > 80.0
    assert score(sc, est).accuracy_percent > 90.0


def test_absurd_input_never_makes_nan_or_inf() -> None:
    tracker = EKFTracker(100.0)
    values = [0.0] * 150 + [1e300, -1e300, 1e308, np.nan, 5.0, np.inf] * 20 + [0.0] * 300
    for v in values:
        e = tracker.step(v)
        assert all(math.isfinite(q) for q in (e.s_t, e.s_v, e.frequency_hz, e.tremor_power))
        assert math.isfinite(e.amplitude) and all(math.isfinite(c) for c in e.coefficients)


def test_frequency_stays_in_the_band() -> None:
    fs = 100.0
    rng = np.random.default_rng(9)
    t = np.arange(round(20 * fs)) / fs
    for x in (rng.standard_normal(t.size), np.sin(2 * np.pi * 30.0 * t), np.sin(2 * np.pi * t)):
        est = EKFTracker(fs, band_hz=(2.0, 20.0)).run(x)
        assert est.frequency_hz.min() >= 2.0 - 1e-12
        assert est.frequency_hz.max() <= 20.0 + 1e-12


@pytest.mark.slow
def test_covariance_stays_symmetric_positive_definite_for_an_hour() -> None:
    fs, minutes = 100.0, 60
    rng = np.random.default_rng(10)
    tracker = EKFTracker(fs, engine="fast")  # the same equations (see the next test), quicker
    n_min = round(60 * fs)
    freq = 5.0 + 0.5 * np.sin(2 * np.pi * np.arange(n_min) / n_min)
    block = tremor_signal(freq, fs)
    smallest = []
    for minute in range(minutes):
        on = minute % 10 != 9  # one minute in ten without tremor
        x = block * on + 0.05 * rng.standard_normal(n_min)
        if minute == 30:
            x[::7] = np.nan
        for v in x:
            tracker.step(float(v))
        p = tracker.P
        assert np.array_equal(p, p.T)
        smallest.append(float(np.linalg.eigvalsh(p)[0]))
    assert min(smallest) > 0.0
    assert np.isfinite(tracker.x).all()


def test_a_high_gain_step_keeps_the_covariance_positive_definite() -> None:
    # the signal grows 1e10-fold after the initialisation: the first updates have H P Hᵀ / R
    # near 1e20, where P − K S Kᵀ (algebraically the Joseph form) loses definiteness (smallest
    # over largest eigenvalue down to −1 in a review's check); the Joseph form as products keeps
    # it at rounding level
    fs = 100.0
    t = np.arange(round(8 * fs)) / fs
    x = np.sin(2 * np.pi * 6.0 * t) + 0.3 * np.sin(2 * np.pi * 0.5 * t)
    x[400:] *= 1e10
    tracker = EKFTracker(fs)
    worst = np.inf
    for v in x:
        tracker.step(float(v))
        eig = np.linalg.eigvalsh(tracker.P)
        worst = min(worst, eig[0] / eig[-1])
    assert worst > -1e-12
    assert np.isfinite(tracker.x).all()


def test_fast_engine_equals_filterpy() -> None:
    sc = make_scenario("voluntary", duration_s=12.0, seed=11)
    x = sc.measured.copy()
    x[::13] = np.nan
    slow = EKFTracker(sc.fs_hz, engine="filterpy")
    fast = EKFTracker(sc.fs_hz, engine="fast")
    a, b = slow.run(x), fast.run(x)
    np.testing.assert_allclose(a.s_t, b.s_t, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(a.s_v, b.s_v, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(a.frequency_hz, b.frequency_hz, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(slow.P, fast.P, rtol=1e-6, atol=1e-12)


def _with_movement(seed: int, amplitude: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """30 s of a 6 Hz tremor (amplitude 1, noise 0.1) with, at 10-10.4 s, one cycle of a 2.5 Hz
    movement ``amplitude`` times as large (a jerk of the arm); returns (signal, time)."""
    t = np.arange(0.0, 30.0, 0.01)
    rng = np.random.default_rng(seed)
    x = np.sin(2 * np.pi * 6.0 * t + rng.uniform(0, 2 * np.pi)) + 0.1 * rng.standard_normal(t.size)
    x += jerk_signal(t.size, 100.0, starts_s=(10.0,), amplitude=amplitude)
    return x, t


@pytest.mark.parametrize(("seed", "amplitude"), [(0, 20.0), (1, 20.0), (2, 5.0), (3, 100.0)])
def test_a_brief_large_movement_is_given_back_to_the_voluntary_model(
    seed: int, amplitude: float
) -> None:
    x, t = _with_movement(seed, amplitude)
    after = (t >= 11.0) & (t < 13.0)  # from 0.6 s after the movement
    tracker = EKFTracker(100.0)
    est = tracker.run(x)
    assert tracker.movements == 1
    assert np.abs(est.frequency_hz[after] - 6.0).max() < 0.1
    assert np.median(est.amplitude[after]) == pytest.approx(1.0, rel=0.05)
    # from the jerk's start the reported estimate is the tremor model's until the innovation has
    # shown itself slow (0.2-0.45 s here), then the movement hypothesis's (the jerk ends at
    # 10.4 s; the episode, a little later)
    late = (t >= 10.5) & (t < 11.0)
    assert np.median(est.amplitude[late]) == pytest.approx(1.0, rel=0.1)


@pytest.mark.parametrize(("amplitude", "frequency_off_hz"), [(5.0, 1.0), (20.0, 3.0)])
def test_without_movement_rejection_the_tremor_model_takes_the_movement(
    amplitude: float, frequency_off_hz: float
) -> None:
    # the frequency is pulled far off (to the band's 2 Hz floor at 20 times the tremor) and
    # stays there until a re-lock seconds later
    x, _ = _with_movement(2, amplitude)
    est = EKFTracker(100.0, reject_movements=False).run(x)
    at = round(11.0 * 100)
    assert abs(est.frequency_hz[at] - 6.0) > frequency_off_hz


def test_a_tremor_onset_is_not_taken_for_a_movement() -> None:
    # bursts (6 Hz switched on at full amplitude every 7 s) and other scenarios: episodes open
    # at their large innovations, but these stay in the tremor band, so no hypothesis is adopted
    for name in ("bursts", "jump", "voluntary", "snr10"):
        sc = make_scenario(name, seed=2026)
        tracker = EKFTracker(sc.fs_hz)
        tracker.run(sc.measured)
        assert tracker.movements == 0, name


def test_a_held_level_step_is_absorbed_once() -> None:
    # a step that stays (an accelerometer turned in gravity): re-run once, the voluntary model
    # holds the new level and the tremor model is left with the tremor
    t = np.arange(0.0, 20.0, 0.01)
    x = np.sin(2 * np.pi * 6.0 * t + 1.0) + 0.1 * np.random.default_rng(3).standard_normal(t.size)
    x[t >= 10.0] += 20.0
    tracker = EKFTracker(100.0)
    est = tracker.run(x)
    assert tracker.movements == 1
    later = (t >= 11.0) & (t < 12.0)
    np.testing.assert_allclose(est.s_v[later], 20.0, atol=1.5)
    np.testing.assert_allclose(est.amplitude[later], 1.0, rtol=0.2)
    assert np.isfinite(est.s_t).all()


class _CountingEKF(EKFTracker):
    """Counts the samples through the filter (the live one's and the re-runs')."""

    calls = 0

    def _advance(self, z: float, movement: bool) -> Estimate:
        self.calls += 1
        return super()._advance(z, movement)


def test_at_1_khz_a_movements_re_run_is_spread_over_steps(monkeypatch: pytest.MonkeyPatch) -> None:
    # at 1 kHz an episode opens with up to 200 samples to re-run (here 120): at most
    # _RERUN_PER_STEP (32) per step beside the live sample, instead of all in one step (20 ms
    # here, against 3 ms); the hypothesis is the same computation in chunks, and it catches
    # up before the movement is recognised, so every estimate equals the one-step re-run's
    fs = 1000.0
    t = np.arange(0.0, 16.0, 1.0 / fs)
    rng = np.random.default_rng(1)
    x = np.sin(2 * np.pi * 6.0 * t + 0.3) + 0.1 * rng.standard_normal(t.size)
    x += jerk_signal(t.size, fs, starts_s=(10.0,), amplitude=20.0)
    runs = {}
    for per_step in (32, 10**9):
        monkeypatch.setattr(ekf_module, "_RERUN_PER_STEP", per_step)
        tracker = _CountingEKF(fs)
        most, s_t = 0, []
        for v in x:
            before = tracker.calls
            s_t.append(tracker.step(float(v)).s_t)
            most = max(most, tracker.calls - before)
        assert tracker.movements == 1
        runs[per_step] = (most, np.array(s_t))
    assert runs[32][0] == 1 + 32
    assert runs[10**9][0] > 100  # the one-step re-run
    np.testing.assert_array_equal(runs[32][1], runs[10**9][1])


def test_fast_engine_equals_filterpy_through_a_movement() -> None:
    # filterpy's engine runs a movement's re-run through the same Schmidt update
    x, _ = _with_movement(4)
    x[500:510] = np.nan
    x[1020:1023] = np.nan  # missing samples during the episode too
    slow, fast = EKFTracker(100.0, engine="filterpy"), EKFTracker(100.0, engine="fast")
    a, b = slow.run(x), fast.run(x)
    assert slow.movements == fast.movements == 1
    np.testing.assert_allclose(a.s_t, b.s_t, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(a.frequency_hz, b.frequency_hz, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize(("amplitude", "movements"), [(100.0, 1), (1e4, 0)])
def test_movement_episodes_keep_the_covariance_positive_definite(
    amplitude: float, movements: int
) -> None:
    # 100 times the tremor: re-run as a movement; 1e4 times: the voluntary model's inflation
    # (capped at nis_max) cannot follow it within movement_max_s, so the live filter goes on
    x, _ = _with_movement(5, amplitude)
    tracker = EKFTracker(100.0)
    worst = 1.0
    for v in x:
        tracker.step(v)
        # the live filter's covariance, and the movement hypothesis's while it runs
        for p in [tracker.P] + ([tracker._shadow["P"]] if tracker._shadow is not None else []):
            eig = np.linalg.eigvalsh(p)
            worst = min(worst, eig[0] / eig[-1])
            assert np.array_equal(p, p.T)
    assert tracker.movements == movements
    assert worst > -1e-12
    assert np.isfinite(tracker.x).all()


def test_jacobian_is_the_derivative_of_the_transition() -> None:
    model = HarmonicModel(100.0, 3, 2, 1.5)
    rng = np.random.default_rng(12)
    x = rng.standard_normal(model.n)
    x[model.i_w] = 2 * np.pi * 6.0
    x[model.i_phi] = 1.0
    jac = model.jacobian(x)
    eps = 1e-6
    for j in range(model.n):
        d = np.zeros(model.n)
        d[j] = eps
        numeric = (model.transition(x + d) - model.transition(x - d)) / (2 * eps)
        np.testing.assert_allclose(jac[:, j], numeric, atol=1e-6)


def test_voluntary_model_is_the_butterworth_filter() -> None:
    # the registers reproduce lfilter(b, a, ν), and the stationary std is that filter's
    fs, fc = 100.0, 1.5
    model = HarmonicModel(fs, 1, 2, fc)
    b, a = signal.butter(2, fc, fs=fs)
    nu = np.random.default_rng(13).standard_normal(200_000)
    expected = signal.lfilter(b, a, nu)
    x = np.zeros(model.n)
    out = np.empty(300)
    for k in range(300):
        x = model.base_jacobian @ x
        x[model.i_sv] += model.beta[0] * nu[k]
        x[model.i_nu] += nu[k]
        out[k] = x[model.i_sv]
    np.testing.assert_allclose(out, expected[:300], atol=1e-12)
    assert model.voluntary_gain == pytest.approx(float(expected[1000:].std()), rel=0.02)


def test_the_movement_watch_low_pass_is_the_voluntary_filter() -> None:
    tracker = EKFTracker(100.0)
    u = np.random.default_rng(15).standard_normal(500)
    out = [tracker._low_pass_innovation(float(v), float(v * v)) for v in u]
    b, a = signal.butter(2, 1.5, fs=100.0)
    np.testing.assert_allclose(out, signal.lfilter(b, a, u), atol=1e-12)


def test_a_timed_out_episode_does_not_reopen_on_the_same_movement() -> None:
    # a 1e4-fold jerk outlasts movement_max_s: the live filter goes on, and no second episode
    # opens (from a state that has already taken the jerk in) before the NIS has settled
    x, _ = _with_movement(6, amplitude=1e4)
    tracker = EKFTracker(100.0)
    opened = 0
    for v in x:
        was_open = tracker._episode is not None
        tracker.step(v)
        opened += int(not was_open and tracker._episode is not None)
    assert tracker.movements == 0
    assert opened == 1


def test_reset_in_an_episode_repeats_exactly() -> None:
    x, _ = _with_movement(7)
    tracker = EKFTracker(100.0)
    first = tracker.run(x)
    tracker.reset()
    for v in x[:1010]:  # stop inside the episode
        tracker.step(v)
    assert tracker._episode is not None
    tracker.reset()
    assert np.array_equal(tracker.run(x).s_t, first.s_t)


def test_reset_repeats_exactly() -> None:
    sc = make_scenario("chirp", duration_s=8.0, seed=14)
    tracker = EKFTracker(sc.fs_hz)
    first = tracker.run(sc.measured)
    tracker.reset()
    second = tracker.run(sc.measured)
    assert np.array_equal(first.s_t, second.s_t)


def test_bad_options_are_refused() -> None:
    with pytest.raises(AnalysisError, match="band"):
        EKFTracker(20.0, band_hz=(10.0, 20.0))
    with pytest.raises(AnalysisError, match="engine"):
        EKFTracker(100.0, engine="numba")  # type: ignore[arg-type]
    for bad in (0.5, math.inf, math.nan):
        with pytest.raises(AnalysisError, match="nis_max .* must be a finite number >= 1"):
            EKFTracker(100.0, nis_max=bad)
    with pytest.raises(AnalysisError, match="noise level 'measurement'"):
        NoiseLevels(measurement=-1.0)
    with pytest.raises(AnalysisError, match="cut-off"):
        EKFTracker(100.0, voluntary_cutoff_hz=3.0)
    with pytest.raises(AnalysisError, match="sampling rate"):
        EKFTracker(0.0)
    with pytest.raises(AnalysisError, match="dominance"):
        EKFTracker(100.0, lock_dominance_db=math.nan)
    with pytest.raises(AnalysisError, match="movement_nis"):
        EKFTracker(100.0, movement_nis=1.5)  # episodes end below NIS 2
    with pytest.raises(AnalysisError, match="movement_time_s"):
        EKFTracker(100.0, movement_time_s=-1.0)
    with pytest.raises(AnalysisError, match="movement_ratio"):
        EKFTracker(100.0, movement_ratio=math.inf)
    with pytest.raises(AnalysisError, match="movement_max_s"):
        EKFTracker(100.0, movement_max_s=0.0)


@pytest.mark.parametrize("n", [8, 200, 201])
def test_the_lock_checks_detrending_is_the_least_squares_quadratics_residual(n: int) -> None:
    # a projection onto an orthonormal basis of the quadratics, made once per window length:
    # the residual of numpy's least-squares fit, and nothing of a quadratic left
    x = np.random.default_rng(n).standard_normal(n)
    t = np.linspace(-1.0, 1.0, n)
    fit = np.polynomial.polynomial.polyfit(t, x, 2)
    expected = x - np.polynomial.polynomial.polyval(t, fit)
    assert np.allclose(_detrended(x), expected, rtol=0, atol=1e-12)
    assert np.abs(_detrended(3.0 - 2.0 * t + 5.0 * t**2)).max() < 1e-12
