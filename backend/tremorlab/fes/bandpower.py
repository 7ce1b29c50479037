"""A narrow-band tremor power estimator behind the Tracker interface (a reference beside the EKF).

Band-pass the signal around the tremor band (Butterworth, second-order sections, causal), keep an
exponential mean of its square, and report ``P = mean(y²) / 2``: for ``y = a sin + b cos`` the
mean square is ``(a² + b²) / 2``, so P matches the trackers' convention
``P = Σ (a_h² + b_h²) / 4`` (SCIENCE.md section 1). The frequency is Rice's estimate from the
same exponential means, ``ω T = arccos(1 − mean(Δy²) / (2 mean(y²)))``, exact for a sine.

It does not separate voluntary motion from tremor (``s_v`` is simply what lies outside the band)
nor estimate harmonics or phase (``coefficients`` is ``(2 sqrt(P), 0)``: the amplitude of the
single sine with power P). ``tremorlab fes simulate --tracker bandpower`` runs the closed loop
on it, as a baseline for the EKF the loop runs on by default and live; it is not a substitute
for the EKF.
"""

import math

import numpy as np
from scipy import signal

from tremorlab.errors import AnalysisError
from tremorlab.tracking.base import Estimate, Tracker

__all__ = ["BandPowerTracker"]


class BandPowerTracker(Tracker):
    """Band-pass power estimator (see the module docstring).

    Parameters
    ----------
    fs_hz : float, Hz
    band_hz : (low, high), Hz
        Pass band (3-8 Hz by default: the tremor band of the FES experiments).
    time_constant_s : float, s
        Time constant of the exponential means.
    order : int
        Butterworth order per band edge.
    """

    name = "bandpower"

    def __init__(
        self,
        fs_hz: float,
        *,
        band_hz: tuple[float, float] = (3.0, 8.0),
        time_constant_s: float = 1.0,
        order: int = 2,
    ) -> None:
        super().__init__(fs_hz)
        lo, hi = band_hz
        if not 0 < lo < hi < fs_hz / 2:
            raise AnalysisError(
                f"the band must satisfy 0 < low < high < {fs_hz / 2:g} Hz (Nyquist), not {band_hz}"
            )
        if time_constant_s <= 0:
            raise AnalysisError(f"the time constant must be positive, not {time_constant_s}")
        self.band_hz = (float(lo), float(hi))
        self._sos = np.asarray(
            signal.butter(order, self.band_hz, btype="bandpass", fs=fs_hz, output="sos")
        )
        self._alpha = 1.0 - math.exp(-1.0 / (time_constant_s * fs_hz))
        self.reset()

    def reset(self) -> None:
        self._z = np.zeros((self._sos.shape[0], 2))
        self._ms = 0.0  # exponential mean of y², signal unit²
        self._md = 0.0  # exponential mean of (Δy)²
        self._y = 0.0
        self._last = 0.0

    def _filter(self, x: float) -> float:
        z = self._z
        for i, (b0, b1, b2, _a0, a1, a2) in enumerate(self._sos):
            y = b0 * x + z[i, 0]  # transposed direct form II
            z[i, 0] = b1 * x - a1 * y + z[i, 1]
            z[i, 1] = b2 * x - a2 * y
            x = y
        return float(x)

    def step(self, sample: float) -> Estimate:
        x = float(sample)
        if math.isfinite(x):  # a missing sample leaves the estimates where they are
            self._last = x
            y = self._filter(x)
            a = self._alpha
            self._ms += a * (y * y - self._ms)
            self._md += a * ((y - self._y) ** 2 - self._md)
            self._y = y
        p = self._ms / 2.0
        if self._ms > 0:
            c = min(max(1.0 - self._md / (2.0 * self._ms), -1.0), 1.0)
            f = math.acos(c) * self.fs_hz / (2 * math.pi)
        else:
            f = math.sqrt(self.band_hz[0] * self.band_hz[1])
        amp = 2.0 * math.sqrt(p)
        return Estimate(
            s_t=self._y,
            s_v=self._last - self._y,
            frequency_hz=f,
            coefficients=(amp, 0.0),
            tremor_power=p,
            amplitude=amp,
        )
