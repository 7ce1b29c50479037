"""The state-space model of Bó & Poignet's tremor/voluntary EKF (SCIENCE.md section 1).

State vector (``n = 3 + 2H + 2F`` entries), in the paper's order with the carried phase added
after ω::

    x = [s_t, a_1 … a_H, b_1 … b_H, ω, φ, s_v(k) … s_v(k−F+1), ν_v(k) … ν_v(k−F+1)]

- Tremor (Bó & Poignet eq. 2): ``s_t(k) = Σ_h a_h sin(h φ(k)) + b_h cos(h φ(k)) + ν_st`` with
  the phase ``φ(k+1) = φ(k) + ω(k) T`` (the integral ``∫ ω dτ``, rad, wrapped to [0, 2π)), ω in
  rad/s; ``a_h``, ``b_h`` and ω are random walks.
- Voluntary motion: low-pass filtered white noise, an order-F Butterworth filter
  ``s_v(k) = Σ_{i=0..F} β_i ν_v(k−i) − Σ_{i=1..F} α_i s_v(k−i)`` (cut-off below 2 Hz); its state
  holds the last F outputs and the last F inputs, as in the paper.
- Measurement (eq. 1): ``s(k) = s_t(k) + s_v(k) + ν_s``: linear, ``H = e_st + e_sv``.

Only the transition is nonlinear (``s_t`` depends on φ, a, b): its Jacobian has one non-trivial
row, ``∂s_t(k+1)/∂(a_h, b_h, ω, φ) = (sin hφ', cos hφ', T D, D)`` with ``φ' = φ + ωT`` and
``D = Σ_h h (a_h cos hφ' − b_h sin hφ')``.
"""

import math
from dataclasses import dataclass

import numpy as np
from scipy import linalg, signal

from tremorlab.errors import AnalysisError
from tremorlab.tracking.base import FloatArray

__all__ = ["HarmonicModel", "NoiseLevels", "fit_harmonics"]

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class NoiseLevels:
    """Every noise level of the EKF, relative to a signal scale ``A`` (signal unit).

    The filter is scale-free: multiplying the signal and ``A`` by the same factor leaves every
    gain unchanged. ``A`` is the RMS of the tremor band in the initialisation window unless given
    (see :class:`~tremorlab.tracking.ekf.EKFTracker`). Rates are per √s so the behaviour does not
    depend on the sampling rate (a random walk with variance ``q² T`` per sample).

    Attributes
    ----------
    measurement : float
        Sensor noise ν_s standard deviation, in units of ``A`` (R = (measurement A)²).
    model : float
        Tremor-model error ν_st standard deviation, in units of ``A``, per sample.
    coefficient_per_sqrt_s : float
        Random-walk rate of every ``a_h``, ``b_h``, units of ``A`` per √s.
    frequency_hz_per_sqrt_s : float
        Random-walk rate of the fundamental, Hz per √s.
    phase_rad_per_sqrt_s : float
        Random-walk rate of the phase, rad per √s (covers jitter the frequency walk misses).
    voluntary : float
        Stationary standard deviation of the voluntary model's output ``s_v``, units of ``A``
        (sets the variance of ν_v).
    harmonic_decay : float
        Harmonic h's coefficients walk at ``coefficient_per_sqrt_s / h^harmonic_decay``: a
        prior that harmonics are weaker than the fundamental, which keeps the filter off a
        sub-harmonic (a fundamental at f/2 whose second harmonic explains the tremor at f).
    voluntary_margin : float
        With ``adaptive``: the voluntary model's standard deviation is this multiple of the
        measured slow-motion RMS (a model wider than the motion follows it with less lag).
    adaptive : bool
        Estimate the sensor noise and the voluntary motion's RMS from the data (the
        initialisation window, then the last seconds at every lock check); ``measurement`` and
        ``voluntary`` are then floors (units of ``A``) instead of fixed levels.
    """

    measurement: float = 0.3
    model: float = 0.05
    coefficient_per_sqrt_s: float = 0.5
    frequency_hz_per_sqrt_s: float = 0.3
    phase_rad_per_sqrt_s: float = 0.3
    voluntary: float = 0.5
    voluntary_margin: float = 2.0
    harmonic_decay: float = 2.0
    adaptive: bool = True

    def __post_init__(self) -> None:
        for name in self.__slots__:
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise AnalysisError(
                    f"the EKF noise level '{name}' must be a finite number >= 0, not {value}"
                )
        if self.measurement <= 0 and self.model <= 0:
            raise AnalysisError("the EKF needs a measurement or model noise level above 0")


class HarmonicModel:
    """Transition, Jacobian and noise covariances of the EKF state (see the module docstring).

    Parameters
    ----------
    fs_hz : float, Hz
    n_harmonics : int, H >= 1
    voluntary_order : int, F >= 1
    voluntary_cutoff_hz : float, Hz, in (0, 2]
    """

    def __init__(
        self, fs_hz: float, n_harmonics: int, voluntary_order: int, voluntary_cutoff_hz: float
    ) -> None:
        if n_harmonics < 1 or voluntary_order < 1:
            raise AnalysisError(
                f"the EKF needs H >= 1 harmonics and a voluntary filter of order F >= 1, "
                f"not H={n_harmonics}, F={voluntary_order}"
            )
        if not 0 < voluntary_cutoff_hz < min(2.0, 0.5 * fs_hz) + 1e-12:
            raise AnalysisError(
                f"the voluntary-motion cut-off must be in (0, 2] Hz, not {voluntary_cutoff_hz:g}"
            )
        self.T = 1.0 / fs_hz
        self.H = n_harmonics
        self.F = voluntary_order
        h = self.H
        self.i_st = 0
        self.i_a = slice(1, 1 + h)
        self.i_b = slice(1 + h, 1 + 2 * h)
        self.i_w = 1 + 2 * h
        self.i_phi = 2 + 2 * h
        self.i_sv = 3 + 2 * h
        self.i_nu = self.i_sv + self.F
        self.n = self.i_nu + self.F
        self.harmonic = np.arange(1, h + 1, dtype=np.float64)
        # Voluntary filter: Butterworth low-pass, s_v = (β/α) ν_v.
        b, a = signal.butter(self.F, voluntary_cutoff_hz, btype="lowpass", fs=fs_hz)
        self.beta = np.asarray(b, dtype=np.float64)
        self.alpha = np.asarray(a, dtype=np.float64)
        # Linear part of the transition: identity for a, b, ω; φ' = φ + ωT; the voluntary block.
        base = np.eye(self.n)
        base[self.i_st, self.i_st] = 0.0
        base[self.i_phi, self.i_w] = self.T
        iv, inu, f = self.i_sv, self.i_nu, self.F
        base[iv : iv + f, iv : iv + f] = 0.0
        base[inu : inu + f, inu : inu + f] = 0.0
        # s_v(k+1) = −Σ α_i s_v(k+1−i) + β_0 ν(k+1) + Σ_{i≥1} β_i ν(k+1−i); ν(k+1) is the noise
        base[iv, iv : iv + f] = -self.alpha[1:]
        base[iv, inu : inu + f] = self.beta[1:]
        for j in range(1, f):  # shift registers
            base[iv + j, iv + j - 1] = 1.0
            base[inu + j, inu + j - 1] = 1.0
        self.base_jacobian = base
        # ν(k+1) enters s_v(k+1) (gain β_0) and the ν(k+1) register (gain 1): correlated noise.
        g = np.zeros(self.n)
        g[iv] = self.beta[0]
        g[inu] = 1.0
        self._g_voluntary = g
        self.measurement_row = np.zeros(self.n)
        self.measurement_row[self.i_st] = 1.0
        self.measurement_row[self.i_sv] = 1.0
        self.voluntary_gain = self._voluntary_stationary_std()

    def _voluntary_stationary_std(self) -> float:
        """Stationary std of the voluntary model's output for a unit-variance input ν_v."""
        sl = slice(self.i_sv, self.n)
        a_v = self.base_jacobian[sl, sl]
        g = self._g_voluntary[sl]
        cov = linalg.solve_discrete_lyapunov(a_v, np.outer(g, g))
        return float(math.sqrt(cov[0, 0]))

    def process_noise(self, noise: NoiseLevels, scale: float, voluntary_std: float) -> FloatArray:
        """Q, ``(n, n)``, for the signal scale ``scale`` and a voluntary model of stationary
        standard deviation ``voluntary_std`` (both signal unit)."""
        t = self.T
        q = np.zeros((self.n, self.n))
        q[self.i_st, self.i_st] = (noise.model * scale) ** 2
        # harmonic h walks h^-k times as fast as the fundamental (harmonics are weaker)
        coef = (noise.coefficient_per_sqrt_s * scale) ** 2 * t
        per_h = coef * self.harmonic ** (-2.0 * noise.harmonic_decay)
        q[self.i_a, self.i_a] = np.diag(per_h)
        q[self.i_b, self.i_b] = np.diag(per_h)
        q[self.i_w, self.i_w] = (TWO_PI * noise.frequency_hz_per_sqrt_s) ** 2 * t
        q[self.i_phi, self.i_phi] = noise.phase_rad_per_sqrt_s**2 * t
        q += self.voluntary_noise(voluntary_std)
        return q

    def voluntary_noise(self, voluntary_std: float) -> FloatArray:
        """The voluntary model's part of Q, ``(n, n)``, for an output of stationary standard
        deviation ``voluntary_std`` (signal unit): ``σ_v² g gᵀ``, where ν_v(k+1) enters
        s_v(k+1) with gain β_0 and its own register with gain 1."""
        sigma_v = voluntary_std / self.voluntary_gain
        return sigma_v**2 * np.outer(self._g_voluntary, self._g_voluntary)

    def tremor_prediction(self, x: list[float]) -> tuple[float, float, list[float]]:
        """The transition's nonlinear part at the state ``x`` (a list, for scalar speed).

        Returns the predicted phase ``φ' = φ + ωT`` wrapped to [0, 2π), the predicted tremor
        ``s_t' = Σ_h a_h sin hφ' + b_h cos hφ'``, and the Jacobian's one non-trivial row
        ``∂s_t'/∂(a_1..a_H, b_1..b_H, ω, φ) = (sin hφ', cos hφ', T D, D)`` with
        ``D = Σ_h h (a_h cos hφ' − b_h sin hφ')`` (the entries ``1 : 3 + 2H`` of row ``s_t``).
        """
        n_h, t = self.H, self.T
        phi = (x[self.i_phi] + x[self.i_w] * t) % TWO_PI
        row = [0.0] * (2 * n_h + 2)
        st = d = 0.0
        for h in range(1, n_h + 1):
            sh, ch = math.sin(h * phi), math.cos(h * phi)
            a, b = x[h], x[n_h + h]
            st += a * sh + b * ch
            d += h * (a * ch - b * sh)
            row[h - 1], row[n_h + h - 1] = sh, ch
        row[2 * n_h], row[2 * n_h + 1] = d * t, d
        return phi, st, row

    def transition(self, x: FloatArray) -> FloatArray:
        """``f(x)``: the predicted state, ``(n,)`` (φ wrapped to [0, 2π))."""
        out = self.base_jacobian @ x
        out[self.i_phi], out[self.i_st], _ = self.tremor_prediction(x.tolist())
        return out

    def jacobian(self, x: FloatArray) -> FloatArray:
        """``∂f/∂x`` at ``x``, ``(n, n)``."""
        jac = self.base_jacobian.copy()
        jac[self.i_st, 1 : 3 + 2 * self.H] = self.tremor_prediction(x.tolist())[2]
        return jac


def fit_harmonics(
    x: FloatArray, fs_hz: float, frequency_hz: float, n_harmonics: int, *, poly_order: int = 2
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Least-squares fit of ``Σ a_h sin(hφ) + b_h cos(hφ) + polynomial(t)`` to ``x`` ``(m,)``.

    The phase is ``φ = 2π f (t − t_last)``, zero at the last sample, so the coefficients are those
    of the EKF state with ``φ = 0`` at that sample. The polynomial (order ``poly_order``) stands
    for the slow voluntary motion over the window.

    Returns
    -------
    a, b : (H,) arrays, signal unit
    trend : (m,) array
        The fitted polynomial at every sample, signal unit.
    """
    m = x.size
    t = (np.arange(m) - (m - 1)) / fs_hz
    phi = TWO_PI * frequency_hz * t
    h = np.arange(1, n_harmonics + 1)
    tn = t / max(1e-12, float(-t[0]) or 1.0)
    design = np.column_stack(
        [np.sin(np.outer(phi, h)), np.cos(np.outer(phi, h))]
        + [tn**p for p in range(poly_order + 1)]
    )
    coef, *_ = np.linalg.lstsq(design, x, rcond=None)
    a = np.asarray(coef[:n_harmonics], dtype=np.float64)
    b = np.asarray(coef[n_harmonics : 2 * n_harmonics], dtype=np.float64)
    trend = np.asarray(design[:, 2 * n_harmonics :] @ coef[2 * n_harmonics :], dtype=np.float64)
    return a, b, trend
