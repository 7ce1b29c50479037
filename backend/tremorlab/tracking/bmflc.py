"""BMFLC: the band-limited multiple Fourier linear combiner (Veluvolu et al. 2007).

A fixed grid of frequencies ``f_r = f0 + r Δf`` covers the tremor band; the tremor is
``ŝ_t = Σ_r a_r sin(ω_r t) + b_r cos(ω_r t)`` and the weights adapt by LMS, ``w ← w + 2 μ x ε``
with ``ε = s − wᵀx`` (SCIENCE.md section 1). There is no frequency state: the estimate is the
power-weighted mean ``f̂ = Σ (a_r² + b_r²) f_r / Σ (a_r² + b_r²)``.

References
----------
K. C. Veluvolu, U. X. Tan, W. T. Latt, C. Y. Shee, W. T. Ang, "Bandlimited multiple Fourier
linear combiner for real-time tremor compensation", IEEE EMBS 2007. K. C. Veluvolu, W. T. Ang,
"Estimation of physiological tremor from accelerometers for real-time applications", Sensors
11(3):3020-3036, 2011.
"""

import math

import numpy as np

from tremorlab.errors import AnalysisError
from tremorlab.tracking.base import Estimate, FloatArray, Tracker
from tremorlab.tracking.frontend import BandPass

__all__ = ["BMFLCTracker", "BandLimitedCombiner"]

TWO_PI = 2.0 * math.pi
_DIVERGED = 1e4  # Σ|w| above this many times the largest input: diverged
POWER_TIME_CONSTANT_S = 0.5
"""Time constant of the mean square of ``ŝ_t`` behind a grid combiner's tremor power, s: its
ripple at twice a 5 Hz tremor's frequency is ±3 % of it; a change shows within about 1 s."""


class BandLimitedCombiner(Tracker):
    """The grid, the references and the estimate shared by BMFLC and KF-BMFLC.

    Parameters
    ----------
    fs_hz : float, Hz
    band_hz : (low, high), Hz
        The grid spans it (default 3-12 Hz, the pathological band of SCIENCE.md).
    df_hz : float, Hz
        Grid spacing (default 0.2 Hz, inside the published 0.1-0.5 Hz).
    front_end_order : int or None
        Butterworth order N of a band-pass front end over ``band_hz`` (order 2N), or None for
        the raw signal (default 1).
    """

    name = ""

    def __init__(
        self,
        fs_hz: float,
        *,
        band_hz: tuple[float, float] = (3.0, 12.0),
        df_hz: float = 0.2,
        front_end_order: int | None = 1,
    ) -> None:
        super().__init__(fs_hz)
        lo, hi = float(band_hz[0]), min(float(band_hz[1]), 0.45 * self.fs_hz)
        if not (0 < lo < hi and df_hz > 0):
            raise AnalysisError(
                f"a band-limited combiner needs 0 < low < high <= 0.45 fs and Δf > 0, found "
                f"{band_hz[0]:g}-{band_hz[1]:g} Hz, Δf {df_hz:g} Hz at {self.fs_hz:g} Hz"
            )
        self.band_hz = (lo, hi)
        self.frequencies_hz = np.arange(lo, hi + 1e-9, df_hz, dtype=np.float64)
        self.n_freq = int(self.frequencies_hz.size)
        # the references advance by one rotation per sample: e^{iω_r (k+1)} = e^{iω_r k} e^{iω_r T}
        self._rotation = np.exp(1j * TWO_PI * self.frequencies_hz / self.fs_hz)
        self._power_alpha = 1.0 - math.exp(-1.0 / (self.fs_hz * POWER_TIME_CONSTANT_S))
        self.front_end = (
            BandPass(self.fs_hz, self.band_hz, order=front_end_order) if front_end_order else None
        )
        self.reset()

    def reset(self) -> None:
        if self.front_end is not None:
            self.front_end.reset()
        self._phasor = np.ones(self.n_freq, dtype=np.complex128)
        self.w = np.zeros(2 * self.n_freq)  # (a_1 … a_N, b_1 … b_N)
        self._k = 0
        self._mean_square = 0.0
        self._last_sv = 0.0
        self._peak = 0.0
        self._reset_weights()

    def _reset_weights(self) -> None:
        """Hook for the KF's covariance."""

    def _references(self) -> FloatArray:
        """``x = (sin ω_r k, cos ω_r k)``, ``(2N,)``."""
        p = self._phasor
        return np.concatenate([p.imag, p.real])

    def _adapt(self, x: FloatArray, eps: float) -> None:
        raise NotImplementedError

    def step(self, sample: float) -> Estimate:
        s = float(sample)
        x = self._references()
        y = float(self.w @ x)  # ŝ_t = wᵀx, the prediction
        if not math.isfinite(s):
            s = math.nan
        if math.isfinite(s):
            u = self.front_end.step(s) if self.front_end is not None else s
            self._peak = max(self._peak, abs(u))
            self._adapt(x, u - y)  # ε = s − wᵀx
            # |ŝ_t| <= Σ|w|: weights summing to far more than the input ever was mean the
            # adaptation diverged (too large a step): start afresh
            if not float(np.abs(self.w).sum()) <= _DIVERGED * self._peak:
                self.w[:] = 0.0
                self._reset_weights()
            self._last_sv = s - y
        n = self.n_freq
        # P: half the mean square of ŝ_t over the last POWER_TIME_CONSTANT_S (SCIENCE.md's half
        # the tremor variance). Not Σ (a_r² + b_r²)/4: the grid's components are not orthogonal
        # over the adaptation's memory, and neighbours grow large in opposite phases that
        # cancel in ŝ_t but not in Σ w² (a unit sine at 5.05 Hz read P = 7.2 where ŝ_t's half
        # variance was 0.063, the truth 0.25); nor the
        # envelope |Σ (b_r − i a_r) e^{iω_r k}|²/4, whose imaginary part no update constrains
        self._mean_square += self._power_alpha * (y * y - self._mean_square)
        power = 0.5 * self._mean_square
        self._phasor = self._phasor * self._rotation
        self._k += 1
        if self._k % 1024 == 0:  # keep |e^{iωk}| = 1 against rounding
            self._phasor /= np.abs(self._phasor)
        pw = self.w[:n] ** 2 + self.w[n:] ** 2
        total = float(pw.sum())
        freq = (
            float(pw @ self.frequencies_hz) / total
            if total > 0
            else float(self.frequencies_hz.mean())
        )
        return Estimate(
            s_t=y,
            s_v=self._last_sv,
            frequency_hz=freq,
            coefficients=tuple(self.w.tolist()),
            tremor_power=power,
            amplitude=2.0 * math.sqrt(power),
        )


class BMFLCTracker(BandLimitedCombiner):
    """BMFLC with LMS weights, ``w ← w + 2 μ x ε`` (default μ = 0.01 and Δf = 0.1 Hz, the
    published values; 3-12 Hz; a first-order band-pass front end).

    Notes
    -----
    ``s_t`` is the prediction ``wᵀx``; ``s_v = s − ŝ_t`` (no voluntary model). The tremor power
    is half the mean square of ``ŝ_t`` over the last ``POWER_TIME_CONSTANT_S`` (an exponential
    mean): half the tremor estimate's variance, so ``A²/4`` as far as ``ŝ_t`` tracks a sine of
    amplitude A (the published step tracks poorly between grid points: a unit sine at 5.05 Hz
    gives 0.48) (the grid's weights are not orthogonal, so ``Σ_r (a_r² + b_r²)/4`` is not P:
    it read 7.2 there). The coefficients reported are the whole grid's, 2N of them (they are not
    harmonics). A NaN sample: nothing adapts.
    """

    name = "bmflc"

    def __init__(
        self,
        fs_hz: float,
        *,
        mu: float = 0.01,
        band_hz: tuple[float, float] = (3.0, 12.0),
        df_hz: float = 0.1,
        front_end_order: int | None = 1,
    ) -> None:
        self.mu = mu
        super().__init__(fs_hz, band_hz=band_hz, df_hz=df_hz, front_end_order=front_end_order)

    def _adapt(self, x: FloatArray, eps: float) -> None:
        self.w += (2.0 * self.mu * eps) * x  # w ← w + 2 μ x ε
