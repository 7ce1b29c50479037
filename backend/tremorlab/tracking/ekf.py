"""The EKF of Bó & Poignet: tremor (harmonic model, carried phase) and voluntary motion at once.

See :mod:`tremorlab.tracking.model` for the state vector and equations and ``docs/tracking.md``
for the noise levels and why. The filter runs on a specialised update of the model's equations
(``engine="fast"``, the default) or on filterpy's
:class:`~filterpy.kalman.ExtendedKalmanFilter` (``engine="filterpy"``, the reference: a test
checks both agree to 1e-7). The profile in ``docs/tracking.md`` shows why the default is not
filterpy's: its generic update (a 1×1 matrix inverted by scipy with its checks, deep copies,
argument handling) costs more than the 100 µs step target allows on a slow machine.
"""

import math
from typing import Any, Literal

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from tremorlab.errors import AnalysisError
from tremorlab.tracking.base import Estimate, FloatArray, Tracker
from tremorlab.tracking.locking import (
    WindowLevels,
    explained_fraction,
    window_levels,
)
from tremorlab.tracking.model import TWO_PI, HarmonicModel, NoiseLevels, fit_harmonics

__all__ = ["EKFTracker"]

Engine = Literal["fast", "filterpy"]
_ABSURD = 1e100
#: a movement episode ends when the smoothed NIS is back below this
_EPISODE_END_NIS = 2.0
#: how often the state is kept for a movement's replay, s
_SNAPSHOT_INTERVAL_S = 0.1
#: at most this many samples of a movement's re-run per step: at 100 Hz an episode's opening
#: (at most two intervals between kept states, 21 samples) is re-run at once; at 1 kHz its 200
#: samples are spread over about eight steps (a few ms each, not 20 ms in one)
_RERUN_PER_STEP = 32


def _copied(value: Any) -> Any:
    """A kept state's own copy of ``value`` (arrays and lists copied, scalars as they are)."""
    return value.copy() if isinstance(value, (np.ndarray, list)) else value


class _FilterpyEKF(ExtendedKalmanFilter):  # type: ignore[misc]
    """filterpy's EKF with the nonlinear state transition of the harmonic model."""

    x: FloatArray

    def __init__(self, model: HarmonicModel) -> None:
        super().__init__(dim_x=model.n, dim_z=1)
        self.model = model

    def predict_x(self, u: Any = 0) -> None:
        self.x = self.model.transition(self.x)


class EKFTracker(Tracker):
    """Tremor and voluntary motion tracked by one extended Kalman filter.

    Parameters
    ----------
    fs_hz : float, Hz
    n_harmonics : int
        H, harmonics of the tremor model (default 2).
    voluntary_order : int
        F, order of the voluntary-motion low-pass filter (default 2).
    voluntary_cutoff_hz : float, Hz
        Cut-off of that filter (default 1.5 Hz; at most 2 Hz).
    band_hz : (low, high), Hz
        The frequency estimate stays inside (default 2-20 Hz; the top is capped at 0.45 fs).
    noise : NoiseLevels
        Every noise level, relative to the signal scale (see :class:`NoiseLevels`).
    scale : float or None, signal unit
        The signal scale ``A`` the noise levels are relative to. None: the RMS of the tremor band
        of the initialisation window, then of the last ``relock_window_s`` at every check.
    init_s : float, s
        Initialisation window (default 1 s): until it is full, the tracker returns ``s_t = 0``,
        ``s_v = sample`` and ``initial_frequency_hz``; then it starts from the window's Welch
        peak with coefficients fitted by least squares (harmonics plus a quadratic trend).
    initial_frequency_hz : float, Hz
        Used when the initialisation window has no peak in the band (default 6 Hz).
    relock : bool
        Every ``relock_interval_s`` (default 0.5 s) the last ``relock_window_s`` (2 s) are
        examined (:mod:`tremorlab.tracking.locking`): the noise levels are re-estimated, then,
        with ``relock``, two checks run in turn, both only when the window's peak stands at
        least ``lock_dominance_db`` (20 dB) above the window's spectrum at f̂
        (:meth:`~tremorlab.tracking.locking.WindowLevels.dominance_db`: the tracker is on
        nothing, not on one of several near-equal peaks). (1) Sub-harmonic lock: harmonic h
        carries more than twice the fundamental's power and the peak is at h f̂: harmonic h
        becomes the fundamental (an exact re-parametrisation of the state). (2) A peak at least
        ``relock_prominence_db`` (6 dB) above its flanks, more than ``relock_tolerance_hz``
        (0.5 Hz) from f̂, of which the tremor estimate carries less than ``relock_explained``
        (half) of the power: re-initialise the tremor states there from a least-squares fit of
        the last ``relock_fit_s`` (0.5 s). Amplitude changes need no check: the coefficients'
        adaptive walk (``adapt_coefficients``) follows them.
    offset_time_s : float, s
        The signal's slow mean (an exponential average over about this time) is removed before
        the filter and added back to ``s_v``: the voluntary model is zero-mean, and a sensor
        offset (gyroscope bias, gravity on an accelerometer) would otherwise sit in it.
    adapt_coefficients : bool
        Scale the coefficients' random-walk variance by the normalised innovation squared
        ``y²/S`` averaged over ``nis_time_s`` (capped at ``nis_max``, at least 1) when it
        exceeds 1: the coefficients follow a tremor that starts or stops faster than the
        steady walk allows.
    engine : {"fast", "filterpy"}
        The specialised update of the model's equations (default; about 2.5 times cheaper per
        step), or filterpy's ExtendedKalmanFilter (the reference; a test checks both agree).
    reject_movements : bool
        A brief movement far larger than the tremor (a jerk, a reach, scratching) is
        given back to the voluntary model. An episode opens when the smoothed NIS exceeds
        ``movement_nis`` (9). Beside the live filter a second hypothesis then runs: the filter
        re-run from a state kept before the episode (0.1-0.2 s before it opened), the episode's
        samples (from ``2 nis_time_s`` before it opened) given to the voluntary model alone, by
        a Schmidt update (the tremor states' gain is zero; the Joseph form keeps the covariance
        right for that gain) with the adaptive noise inflation on the voluntary model instead of
        the coefficients. The episode is a movement once at least ``movement_ratio`` (half) of
        the live innovation's recent power (over ``movement_time_s``, 0.1 s) has passed the
        voluntary model's own low-pass filter: motion below the tremor band that the voluntary
        model did not follow in time. From then on the estimates returned are the hypothesis's;
        before, the live filter's. The episode ends when the smoothed NIS of both is below 2;
        a movement's hypothesis then becomes the filter (``movements`` counts these). An
        episode longer than ``movement_max_s`` (1 s), or one whose innovation stayed in the
        tremor band (a tremor starting), leaves the live filter as it was. The re-run takes at
        most 32 samples per step: at 100 Hz an episode's opening is re-run at once; at 1 kHz
        its 200 samples are spread over about eight steps (until it has caught up, the live
        filter's estimates are returned).

    Notes
    -----
    The covariance is updated in Joseph form, ``P = (I − K H) P (I − K H)ᵀ + K R Kᵀ``, and
    symmetrised after every step, so it stays symmetric positive definite. A non-finite sample
    (or one beyond 1e100) is missing: predict only. A step that would leave a non-finite state is
    undone (as missing). ω is clipped to ``band_hz`` after each update; φ is wrapped to [0, 2π).
    The tremor power is ``P = Σ_h (a_h² + b_h²) / 4`` (Bó & Poignet eq. 3), half the tremor's
    variance; the amplitude ``2 sqrt(P)``.

    The lock checks cost about 0.25 ms at 100 Hz (0.5 ms on a slow machine), twice a second:
    the median step is unaffected, the 99th percentile is that cost (``bench/tracking.py``).
    """

    name = "ekf"

    def __init__(
        self,
        fs_hz: float,
        *,
        n_harmonics: int = 2,
        voluntary_order: int = 2,
        voluntary_cutoff_hz: float = 1.5,
        band_hz: tuple[float, float] = (2.0, 20.0),
        noise: NoiseLevels | None = None,
        scale: float | None = None,
        init_s: float = 1.0,
        initial_frequency_hz: float = 6.0,
        relock: bool = True,
        relock_window_s: float = 2.0,
        relock_interval_s: float = 0.5,
        relock_prominence_db: float = 6.0,
        relock_explained: float = 0.5,
        offset_time_s: float = 5.0,
        relock_tolerance_hz: float = 0.5,
        relock_fit_s: float = 0.5,
        lock_dominance_db: float = 20.0,
        adapt_coefficients: bool = True,
        nis_time_s: float = 0.05,
        nis_max: float = 1000.0,
        engine: Engine = "fast",
        reject_movements: bool = True,
        movement_nis: float = 9.0,
        movement_ratio: float = 0.5,
        movement_max_s: float = 1.0,
        movement_time_s: float = 0.1,
    ) -> None:
        super().__init__(fs_hz)
        if not (math.isfinite(self.fs_hz) and self.fs_hz > 0):
            raise AnalysisError(f"the sampling rate must be a positive number of Hz, not {fs_hz}")
        lo, hi = float(band_hz[0]), min(float(band_hz[1]), 0.45 * self.fs_hz)
        if not 0 < lo < hi:
            raise AnalysisError(
                f"the tracking band {band_hz[0]:g}-{band_hz[1]:g} Hz is empty at "
                f"{self.fs_hz:g} Hz (its top is capped at 0.45 fs = {0.45 * self.fs_hz:g} Hz)"
            )
        if engine not in ("fast", "filterpy"):
            raise AnalysisError(f"the EKF engine must be 'fast' or 'filterpy', not '{engine}'")
        if not (math.isfinite(lock_dominance_db) and lock_dominance_db >= 0):
            raise AnalysisError(
                f"the lock checks' dominance must be a finite number of dB >= 0, "
                f"not {lock_dominance_db}"
            )
        if not (math.isfinite(nis_max) and nis_max >= 1.0):
            raise AnalysisError(
                f"the EKF's nis_max (the cap of the coefficients' noise gain) must be a finite "
                f"number >= 1, not {nis_max}"
            )
        for label, value, least in (
            ("movement_nis", movement_nis, _EPISODE_END_NIS),
            ("movement_ratio", movement_ratio, 0.0),
            ("movement_max_s", movement_max_s, 0.0),
            ("movement_time_s", movement_time_s, 0.0),
        ):
            if not (math.isfinite(value) and value > least):
                raise AnalysisError(
                    f"the EKF's {label} must be a finite number above {least:g}, not {value}"
                )
        if scale is not None and not (math.isfinite(scale) and scale > 0):
            raise AnalysisError(f"the signal scale must be a positive number, not {scale}")
        self.band_hz = (lo, hi)
        self.model = HarmonicModel(self.fs_hz, n_harmonics, voluntary_order, voluntary_cutoff_hz)
        self.noise = noise if noise is not None else NoiseLevels()
        self.fixed_scale = scale
        self.n_init = max(8, round(init_s * self.fs_hz))
        self.initial_frequency_hz = float(np.clip(initial_frequency_hz, lo, hi))
        self.relock = relock
        self.n_window = max(8, round(relock_window_s * self.fs_hz))
        self.n_interval = max(1, round(relock_interval_s * self.fs_hz))
        self.relock_prominence_db = relock_prominence_db
        self.relock_explained = relock_explained
        self._offset_alpha = min(1.0, 1.0 / (offset_time_s * self.fs_hz))
        self.relock_tolerance_hz = relock_tolerance_hz
        self.n_fit = max(8, min(self.n_window, round(relock_fit_s * self.fs_hz)))
        self.lock_dominance_db = float(lock_dominance_db)
        self.adapt_coefficients = adapt_coefficients
        self._nis_alpha = min(1.0, 1.0 / (nis_time_s * self.fs_hz))
        self.nis_max = nis_max
        self.engine: Engine = engine
        self.reject_movements = reject_movements
        self.movement_nis = movement_nis
        self.movement_ratio = movement_ratio
        self.n_movement_max = max(1, round(movement_max_s * self.fs_hz))
        self._mv_alpha = min(1.0, 1.0 / (movement_time_s * self.fs_hz))
        self._n_lead = max(1, round(2.0 * nis_time_s * self.fs_hz))
        self._n_snap = max(1, round(_SNAPSHOT_INTERVAL_S * self.fs_hz))
        # the voluntary model's filter as floats: s_v = (β/α) ν_v, α_0 = 1
        self._lp_b = tuple(float(v) for v in self.model.beta)
        self._lp_a = tuple(float(v) for v in self.model.alpha[1:])
        self._w_lo, self._w_hi = TWO_PI * lo, TWO_PI * hi
        coef = np.arange(1, 1 + 2 * n_harmonics)
        self._coef_diag = (coef, coef)  # the diagonal entries of a_1 … a_H, b_1 … b_H
        self.reset()

    # --- state ---------------------------------------------------------------------------------
    def reset(self) -> None:
        m = self.model
        self._ready = False
        self._ring = max(self.n_init, self.n_window)
        self._z = np.zeros(self._ring)
        self._sv = np.zeros(self._ring)
        self._st = np.zeros(self._ring)
        self._count = 0
        self._since_check = 0
        self._last_sv = 0.0
        self.scale = self.fixed_scale if self.fixed_scale is not None else 1.0
        self.offset = 0.0
        self.x = np.zeros(m.n)
        self.x[m.i_w] = TWO_PI * self.initial_frequency_hz
        self.P = np.eye(m.n)
        self.relocks = 0
        self.promotions = 0
        self.movements = 0
        self._nis = 1.0
        self._u2 = 1.0
        self._lp2 = 0.0
        self._lp_state = [0.0] * m.F  # the low-pass filter's (transposed direct form II)
        # movement rejection: the last two kept states (oldest first), the samples since the
        # oldest (up to the live filter's: the first is sample _count - len(_inputs)), the open
        # episode as [first sample, highest low-pass share]
        self._snaps: list[dict[str, Any]] = []
        self._inputs: list[float] = []
        self._episode: list[float] | None = None
        self._shadow: dict[str, Any] | None = None  # the movement hypothesis's state
        self._settle = False  # after an episode's time-out: no new one until the NIS settles
        self._set_levels(None)
        self._kf: _FilterpyEKF | None = None
        self._zero_coef = (0.0,) * (2 * m.H)
        # the fast engine's Jacobian: the model's constant part, row s_t rewritten every step
        self._jac = m.base_jacobian.copy()

    def _set_levels(self, levels: WindowLevels | None) -> None:
        """Scale, R and Q from a window's levels (None: from the scale alone)."""
        nz = self.noise
        if levels is not None and self.fixed_scale is None:
            self.scale = max(levels.band_rms, 1e-12)
        noise_std = nz.measurement * self.scale
        voluntary_std = nz.voluntary * self.scale
        if levels is not None and nz.adaptive:
            noise_std = max(noise_std, levels.noise_std)
            voluntary_std = max(voluntary_std, nz.voluntary_margin * levels.slow_rms)
        self.noise_std, self.voluntary_std = noise_std, voluntary_std
        self.Q = self.model.process_noise(nz, self.scale, voluntary_std)
        self.R = noise_std**2 or 1e-300
        # Q_ab, the coefficients' walk, as a whole matrix (zero elsewhere): one addition of
        # (n, n) costs less than an indexed one of its 2H entries
        self._q_coef = np.zeros_like(self.Q)
        self._q_coef[self._coef_diag] = self.Q[self._coef_diag]

    def _window(self, buf: FloatArray, n: int) -> FloatArray:
        """The last ``n`` values written to the ring buffer ``buf``, oldest first."""
        i = self._count % self._ring
        return np.concatenate([buf[i:], buf[:i]])[-n:]

    def _initialise(self) -> None:
        z = self._window(self._z, self.n_init)
        good = np.isfinite(z)
        self.offset = float(z[good].mean()) if good.any() else 0.0
        z = np.where(good, z, self.offset) - self.offset
        # the ring buffers hold offset-free values from now on (gaps: the offset, i.e. 0)
        self._z = np.where(np.isfinite(self._z), self._z, self.offset) - self.offset
        self._sv -= self.offset
        levels = window_levels(z, self.fs_hz, self.band_hz)
        self._set_levels(levels)
        peak = levels.peak if levels is not None else None
        f0 = peak.frequency_hz if peak is not None else self.initial_frequency_hz
        m = self.model
        self.x = np.zeros(m.n)
        a, b, trend = fit_harmonics(z, self.fs_hz, f0, m.H)
        # voluntary registers: the trend's last F values, newest first
        self.x[m.i_sv : m.i_sv + m.F] = trend[::-1][: m.F]
        self.P = np.zeros((m.n, m.n))
        for j in range(m.F):
            self.P[m.i_sv + j, m.i_sv + j] = self.R
            self.P[m.i_nu + j, m.i_nu + j] = self.Q[m.i_nu, m.i_nu]
        self._set_tremor(a, b, f0)
        self._ready = True

    def _set_tremor(self, a: FloatArray, b: FloatArray, frequency_hz: float) -> None:
        """Tremor states from a fit with φ = 0 at the current sample; their covariance afresh."""
        m = self.model
        reset = [m.i_st, *range(1, 1 + 2 * m.H), m.i_w, m.i_phi]
        self.x[m.i_a] = a
        self.x[m.i_b] = b
        self.x[m.i_w] = TWO_PI * frequency_hz
        self.x[m.i_phi] = 0.0
        self.x[m.i_st] = float(b.sum())
        self.P[reset, :] = 0.0
        self.P[:, reset] = 0.0
        self.P[m.i_st, m.i_st] = self.R
        coef_var = (0.5 * self.scale) ** 2
        for i in range(1, 1 + 2 * m.H):
            self.P[i, i] = coef_var
        self.P[m.i_w, m.i_w] = (TWO_PI * 0.5) ** 2
        self.P[m.i_phi, m.i_phi] = 0.1**2
        self._kf = None

    def _check_lock(self) -> None:
        """Levels, then the two lock checks (sub-harmonic, frequency)."""
        m = self.model
        z = self._window(self._z, self.n_window)
        levels = window_levels(z, self.fs_hz, self.band_hz)
        if levels is None:
            return
        self._set_levels(levels)
        cand = levels.peak
        if not self.relock or cand is None:
            return
        f_hat = float(self.x[m.i_w]) / TWO_PI
        # Both checks act only on a peak that dominates the window at f̂ (the tracker is on
        # nothing there); among near-equal peaks the filter keeps its own course.
        if levels.dominance_db(f_hat) < self.lock_dominance_db:
            return
        # 1. Locked on a sub-harmonic: harmonic h carries more than twice the fundamental's
        #    power and the window's spectral peak is there, at h f̂.
        harmonic_power = self.x[m.i_a] ** 2 + self.x[m.i_b] ** 2
        h = int(np.argmax(harmonic_power)) + 1
        if (
            h > 1
            and harmonic_power[h - 1] > 2.0 * harmonic_power[0]
            and abs(cand.frequency_hz - h * f_hat) <= self.relock_tolerance_hz
        ):
            self._promote_harmonic(h)
            return
        # 2. A clear peak elsewhere that the tremor estimate does not carry: re-lock there.
        if (
            cand.prominence_db >= self.relock_prominence_db
            and abs(cand.frequency_hz - f_hat) > self.relock_tolerance_hz
            and explained_fraction(self._window(self._st, self.n_window), self.fs_hz, cand)
            < self.relock_explained
        ):
            u = z - self._window(self._sv, self.n_window)
            self._relock(cand.frequency_hz, u)

    def _promote_harmonic(self, h: int) -> None:
        """Re-parametrise a sub-harmonic lock: harmonic h becomes the fundamental.

        ``ω' = h ω``, ``φ' = h φ``, ``(a'_j, b'_j) = (a_{jh}, b_{jh})`` (0 beyond H): the same
        signal less the weaker components, so the state moves exactly, and the covariance with
        it (``P' = J P Jᵀ`` for the selection J, fresh variance for the states with no source).
        """
        m = self.model
        src = list(range(m.n))
        scale_row = np.ones(m.n)
        fresh: list[int] = []
        for j in range(1, m.H + 1):
            old = j * h
            for base in (1, 1 + m.H):  # a_j, b_j
                if old <= m.H:
                    src[base + j - 1] = base + old - 1
                else:
                    fresh.append(base + j - 1)
        scale_row[m.i_w] = scale_row[m.i_phi] = float(h)
        jac = np.zeros((m.n, m.n))
        jac[np.arange(m.n), src] = scale_row
        jac[fresh, :] = 0.0
        x = jac @ self.x
        x[m.i_phi] %= TWO_PI
        p = jac @ self.P @ jac.T
        for i in fresh:
            p[i, i] = (0.5 * self.scale) ** 2
        self.x, self.P = x, 0.5 * (p + p.T)
        self._kf = None
        self.promotions += 1

    def _relock(self, frequency_hz: float, u: FloatArray) -> None:
        """Re-initialise the tremor states at ``frequency_hz`` from a fit of ``u`` (the last
        ``relock_fit_s``)."""
        recent = u[-self.n_fit :]
        a, b, _ = fit_harmonics(recent, self.fs_hz, frequency_hz, self.model.H, poly_order=0)
        self._set_tremor(a, b, frequency_hz)
        self.relocks += 1

    def _low_pass_innovation(self, u: float, u2: float) -> float:
        """The normalised innovation ``u`` (``u2 = u²``) through the voluntary model's low-pass
        filter, returned; the recent power of both (over ``movement_time_s``) kept."""
        b, a_, z = self._lp_b, self._lp_a, self._lp_state
        v = b[0] * u + z[0]
        last = len(z) - 1
        for i in range(last):
            z[i] = b[i + 1] * u + z[i + 1] - a_[i] * v
        z[last] = b[last + 1] * u - a_[last] * v
        a = self._mv_alpha
        self._lp2 += a * (v * v - self._lp2)
        self._u2 += a * (u2 - self._u2)
        return v

    # --- one step ------------------------------------------------------------------------------
    def _step_fast(
        self, z: float, finite: bool, extra: float, movement: bool
    ) -> tuple[float, float]:
        """Predict (and update when ``finite``) in place; returns the innovation and its
        variance S (NaN, NaN without an update). ``extra``: the coefficients' walk variance
        is ``(1 + extra) Q_ab`` this step. ``movement``: a sample of a movement episode's
        re-run: ``extra`` inflates the voluntary model's noise instead, and the update is a
        Schmidt update (the tremor states' gain zero; the Joseph form below holds for any
        gain).

        The same equations as filterpy's engine, written for this model with as few array
        operations as they allow (each costs a microsecond or more of call overhead at this
        size, far more than its arithmetic): the transition's nonlinear entry and the
        Jacobian's one non-trivial row in scalars (:meth:`HarmonicModel.tremor_prediction`:
        they share their sines); ``H v`` as the sum of two entries, rows or columns
        (``H = e_st + e_sv``); ``ndarray.dot`` rather than ``@`` (the matmul ufunc's dispatch
        costs about twice as much at this size: 3.5 against 1.9 µs for ``F P Fᵀ``); a scalar
        S; the Joseph form as two rank-one products,
        ``M = (I − K H) P⁻ = P⁻ − K (H P⁻)`` and
        ``P⁺ = M (I − K H)ᵀ + K R Kᵀ = M − (M Hᵀ − R K) Kᵀ``, which keeps the Joseph form's
        guard against a high-gain step (the rounding error of ``M`` along the measured
        direction is projected out by the second product; the algebraically equal
        ``P⁻ − K S Kᵀ`` loses definiteness there); one symmetrisation at the end.
        """
        m = self.model
        phi, st, row = m.tremor_prediction(self.x.tolist())
        jac = self._jac
        jac[m.i_st, 1 : 3 + 2 * m.H] = row
        xp = m.base_jacobian.dot(self.x)
        xp[m.i_st] = st
        xp[m.i_phi] = phi
        P = jac.dot(self.P).dot(jac.T)  # P⁻ = F P Fᵀ + Q
        P += self.Q
        if extra > 0.0:
            if movement:  # rare (episodes only): built here rather than kept
                P += extra * m.voluntary_noise(self.voluntary_std)
            else:
                P += extra * self._q_coef
        y = s = math.nan
        if finite:
            i, j = m.i_st, m.i_sv  # H = e_st + e_sv: H v is v_st + v_sv
            pht = P[:, i] + P[:, j]  # P⁻ Hᵀ
            s = pht.item(i) + pht.item(j) + self.R  # S = H P⁻ Hᵀ + R
            if s > 0.0:  # always, unless P⁻ lost definiteness: then predict only
                y = z - st - xp.item(j)  # y = z − H x⁻
                k = pht / s  # K = P⁻ Hᵀ / S
                if movement:  # Schmidt: the tremor states are not updated
                    k[: m.i_sv] = 0.0
                xp += k * y  # x = x⁻ + K y
                M = P - k[:, None] * pht  # (I − K H) P⁻, with H P⁻ = (P⁻ Hᵀ)ᵀ
                P = M - (M[:, i] + M[:, j] - self.R * k)[:, None] * k  # M (I − K H)ᵀ + K R Kᵀ
            else:
                s = math.nan
        P += P.T  # symmetric exactly (a + b = b + a); halving is exact too
        P *= 0.5
        self.x, self.P = xp, P
        return y, s

    def _step_filterpy(
        self, z: float, finite: bool, extra: float, movement: bool
    ) -> tuple[float, float]:
        m = self.model
        q = self.Q
        if movement:  # filterpy's update has no Schmidt form: the same equations as above
            return self._step_fast(z, finite, extra, movement)
        if extra > 0.0:
            q = q + extra * self._q_coef
        kf = self._kf
        if kf is None:
            kf = self._kf = _FilterpyEKF(m)
        kf.x, kf.P, kf.Q, kf.R = self.x, self.P, q, np.array([[self.R]])
        kf.F = m.jacobian(kf.x)
        kf.predict()
        y = s = math.nan
        if finite:
            row = m.measurement_row[None, :]
            kf.update(np.array([z]), HJacobian=lambda _x: row, Hx=lambda xx: row @ xx)
            y, s = float(kf.y[0]), float(kf.S[0, 0])
        self.x, self.P = np.asarray(kf.x, dtype=np.float64), 0.5 * (kf.P + kf.P.T)
        return y, s

    def step(self, sample: float) -> Estimate:
        z = float(sample)
        if not (self._ready and self.reject_movements):
            return self._advance(z, False)
        self._inputs.append(z)
        est = self._advance(z, False)
        # an open episode: the movement hypothesis beside it
        moved = self._follow_hypothesis(None) if self._shadow is not None else est
        return self._watch_movement(est, moved)

    #: the state a movement's re-run starts from: every attribute a step or a lock check changes
    _SNAPSHOT = (
        "x",
        "P",
        "_nis",
        "offset",
        "_count",
        "_since_check",
        "_z",
        "_sv",
        "_st",
        "_last_sv",
        "scale",
        "noise_std",
        "voluntary_std",
        "Q",
        "R",
        "_q_coef",
        "relocks",
        "promotions",
        "_u2",
        "_lp2",
        "_lp_state",
    )

    def _snapshot(self) -> dict[str, Any]:
        return {name: _copied(getattr(self, name)) for name in self._SNAPSHOT}

    def _restore(self, snap: dict[str, Any]) -> None:
        """Back to a kept state (its arrays are taken over: a state is restored once)."""
        for name, v in snap.items():
            setattr(self, name, v)
        self._kf = None

    def _watch_movement(self, live: Estimate, moved: Estimate | None) -> Estimate:
        """Keep a state every 0.1 s outside episodes; open, follow and close an episode (see
        ``reject_movements``). Returns the estimate to report: during an episode that has
        turned out a movement so far, the movement hypothesis's (``moved``; None while its
        re-run has not caught up with the live filter), else ``live``."""
        ep = self._episode
        ratio = self._lp2 / self._u2 if self._u2 > 0 else 0.0
        if ep is None:
            if self._settle:
                self._settle = self._nis >= _EPISODE_END_NIS
            elif self._snaps and self._nis > self.movement_nis:
                start = max(self._snaps[0]["_count"], self._count - self._n_lead)
                self._episode = [start, ratio]
                moved = self._follow_hypothesis(self._snaps[0])
                return moved if moved is not None and ratio >= self.movement_ratio else live
            if not self._snaps or self._count - self._snaps[-1]["_count"] >= self._n_snap:
                self._snaps = [*self._snaps[-1:], self._snapshot()]
                del self._inputs[: len(self._inputs) - (self._count - self._snaps[0]["_count"])]
            return live
        ep[1] = max(ep[1], ratio)
        movement = ep[1] >= self.movement_ratio
        assert self._shadow is not None
        # over when both hypotheses explain the signal again (the tremor model's alone can,
        # by having taken the movement in, while it still goes on)
        if moved is not None and max(self._nis, self._shadow["_nis"]) < _EPISODE_END_NIS:
            if movement:  # it was a movement: the hypothesis's state goes on
                self._restore(self._shadow)
                self.movements += 1
        elif self._count - ep[0] <= self.n_movement_max:
            return moved if movement and moved is not None else live
        else:  # too long for a movement: the live state goes on, and no episode re-opens on
            # it (from a state that has already taken it in) until the NIS has settled
            movement = False
            self._settle = True
        self._episode = self._shadow = None
        self._snaps = [self._snapshot()]
        self._inputs.clear()
        return moved if movement and moved is not None else live

    def _follow_hypothesis(self, opening: dict[str, Any] | None) -> Estimate | None:
        """The movement hypothesis, kept in ``_shadow``: the filter re-run from a kept state
        (``opening``, when the episode opens; else the hypothesis so far), the episode's
        samples (from its first on) as movement, at most ``_RERUN_PER_STEP`` samples this
        step. Returns its last estimate once it has caught up with the live filter, else
        None."""
        live = self._snapshot()
        upto = self._count  # the live filter's
        first = upto - len(self._inputs)  # the sample number of _inputs[0]
        if opening is not None:
            self._restore({k: _copied(v) for k, v in opening.items()})
        else:
            assert self._shadow is not None
            self._restore(self._shadow)
        assert self._episode is not None
        start = self._episode[0]
        est = None
        for z in self._inputs[
            self._count - first : min(upto, self._count + _RERUN_PER_STEP) - first
        ]:
            est = self._advance(z, self._count >= start)
        caught_up = self._count == upto
        self._shadow = self._snapshot()
        self._restore(live)
        return est if caught_up else None

    def _advance(self, z: float, movement: bool) -> Estimate:
        """One sample through the filter (``movement``: as part of a movement's re-run)."""
        # non-finite: missing; beyond 1e100 (no sensor measures that in SI): missing too, so
        # that no square in the filter can overflow
        finite = math.isfinite(z) and abs(z) < _ABSURD
        if not finite:
            z = math.nan
        m = self.model
        slot = self._count % self._ring
        self._z[slot] = z
        if not self._ready:
            self._count += 1
            if finite:
                self._last_sv = z
            self._sv[slot] = self._last_sv
            self._st[slot] = 0.0
            if self._count >= self.n_init:
                self._initialise()
            return Estimate(
                0.0, self._last_sv, self.initial_frequency_hz, self._zero_coef, 0.0, 0.0
            )
        if finite:
            self.offset += self._offset_alpha * (z - self.offset)  # slow mean, EMA
        z -= self.offset
        old_x, old_p = self.x, self.P
        # adaptive noise: Q_ab (in a movement's re-run, the voluntary model's Q) × the recent
        # normalised innovation squared
        extra = 0.0
        if self._nis > 1.0 and (self.adapt_coefficients or movement):
            extra = min(self._nis, self.nis_max) - 1.0
        engine = self._step_fast if self.engine == "fast" else self._step_filterpy
        y, s = engine(z, finite, extra, movement)
        if finite and s > 0.0:  # s: NaN without an update
            u2 = y * y / s
            self._nis += self._nis_alpha * (u2 - self._nis)
            if self.reject_movements:
                self._low_pass_innovation(y / math.sqrt(s), u2)
        xl = self.x.tolist()
        w = xl[m.i_w]
        if w < self._w_lo or w > self._w_hi:
            xl[m.i_w] = self.x[m.i_w] = min(max(w, self._w_lo), self._w_hi)
        # every state squared finite (so is the power), and every covariance entry (the squares
        # in Python floats: they overflow to inf without numpy's overflow warning)
        if not math.isfinite(sum(v * v for v in xl) + float(self.P.sum())):
            self.x, self.P, y, finite, self._nis = old_x, old_p, math.nan, False, 1.0
            self._kf = None
            xl = self.x.tolist()
        self._count += 1
        st, sv = xl[m.i_st], xl[m.i_sv]
        self._sv[slot] = sv
        self._z[slot] = z if finite else st + sv
        self._st[slot] = st
        self._since_check += 1
        if self._since_check >= self.n_interval and self._count >= self.n_window:
            self._since_check = 0
            self._check_lock()
            xl = self.x.tolist()
        coef = xl[1 : 1 + 2 * m.H]
        power = 0.25 * sum(c * c for c in coef)  # P = Σ (a_h² + b_h²) / 4, eq. 3
        return Estimate(
            xl[m.i_st],
            xl[m.i_sv] + self.offset,
            xl[m.i_w] / TWO_PI,
            tuple(coef),
            power,
            2.0 * math.sqrt(power),
        )
