"""Finding the tremor to lock on: the spectral peak of a short window (start-up and re-lock).

The EKF starts from the Welch peak of its first second and, while it runs, looks twice a second
at the last two seconds: if the measured tremor band has a clear peak away from the tracked
frequency that the filter's tremor estimate does not carry, the tracker is not locked (the
tremor stopped and restarted elsewhere, or jumped) and re-initialises there; but only onto a
peak that dominates the spectrum at the tracked frequency (:meth:`WindowLevels.dominance_db`),
so that on a broad tremor with several near-equal peaks it keeps its course. The same window
gives the levels the EKF's noise is scaled to (tremor band RMS, white-noise floor, slow motion).
"""

import functools
import math
from dataclasses import dataclass

import numpy as np

from tremorlab.signals.peaks import find_peak, median, prominence_db
from tremorlab.signals.spectrum import periodogram_psd
from tremorlab.tracking.base import FloatArray

__all__ = ["LockCandidate", "WindowLevels", "explained_fraction", "window_levels"]


@dataclass(frozen=True, slots=True)
class LockCandidate:
    """A tremor peak in a short window.

    Attributes
    ----------
    frequency_hz : float, Hz
    power : float, signal unit²
        Lobe power of the peak (A²/2 for a sine of amplitude A).
    prominence_db : float, dB
        Height above the higher flank (see :func:`tremorlab.signals.peaks.prominence_db`).
    """

    frequency_hz: float
    power: float
    prominence_db: float


@dataclass(frozen=True, slots=True)
class WindowLevels:
    """What a short window says about the signal's parts (all signal unit).

    Attributes
    ----------
    peak : LockCandidate or None
        The tremor peak in the band, if there is one.
    band_rms : float
        RMS within the band (tremor plus in-band noise), from the detrended window.
    noise_std : float
        White-noise standard deviation implied by the median PSD level in the band: for white
        noise of variance σ² the one-sided density is 2σ²/fs and its periodogram ordinates are
        exponential, median = ln 2 × mean, so ``σ² = median / ln 2 × fs / 2``.
    slow_rms : float
        RMS below the band (the voluntary motion), mean included.
    frequency_hz, psd : (f,) arrays, Hz and signal unit²/Hz
        The detrended window's periodogram (for :meth:`dominance_db`).
    """

    peak: LockCandidate | None
    band_rms: float
    noise_std: float
    slow_rms: float
    frequency_hz: FloatArray
    psd: FloatArray

    def level_at(self, frequency_hz: float) -> float:
        """The window's highest PSD within one bin of ``frequency_hz``, signal unit²/Hz."""
        df = float(self.frequency_hz[1] - self.frequency_hz[0])
        near = np.abs(self.frequency_hz - frequency_hz) <= df
        return float(self.psd[near].max()) if near.any() else 0.0

    def dominance_db(self, frequency_hz: float) -> float:
        """How far the peak stands above the window's PSD at ``frequency_hz``, dB (each level
        the highest bin within one bin of its frequency); 0 without a peak, inf over an empty
        bin.

        The lock checks act only on a peak that dominates the tracked frequency this way. A
        periodogram's ordinates are exponentially distributed (χ² with 2 degrees of freedom):
        of two bins with the same true power, one exceeds the other by a factor r with
        probability 1 / (1 + r), 9% for 10 dB and 1% for 20 dB. On a broad, weak tremor (peaks
        within a few dB of each other) a smaller margin moves the tracker between them at
        random.
        """
        if self.peak is None:
            return 0.0
        top, here = self.level_at(self.peak.frequency_hz), self.level_at(frequency_hz)
        if here <= 0:
            return math.inf
        return 10.0 * math.log10(top / here) if top > 0 else -math.inf


@functools.lru_cache(maxsize=16)
def _quadratics(n: int) -> FloatArray:
    """An orthonormal basis ``(n, 3)`` of the quadratics on ``n`` equally spaced points (made
    once per window length: the lock checks use one or two lengths)."""
    t = np.linspace(-1.0, 1.0, n)
    basis, _ = np.linalg.qr(np.vander(t, 3))
    basis = np.asarray(basis, dtype=np.float64)
    basis.setflags(write=False)
    return basis


def _detrended(x: FloatArray) -> FloatArray:
    """``x`` less its least-squares quadratic (slow voluntary motion leaks less into the band):
    the residual of the projection onto the quadratics, ``x − Q (Qᵀ x)``."""
    q = _quadratics(x.size)
    return np.asarray(x - q.dot(x.dot(q)), dtype=np.float64)


def window_levels(
    x: FloatArray, fs_hz: float, band_hz: tuple[float, float], *, slow: FloatArray | None = None
) -> WindowLevels | None:
    """Peak and levels of ``x`` ``(m,)``, one Hamming window over the whole of it, or None.

    ``x`` is the tremor part (the measurement less the voluntary estimate, if any); ``slow``
    ``(m,)`` is the signal whose part below the band (mean included) gives ``slow_rms``
    (default ``x``). None when ``x`` holds a non-finite value or is under 8 points.
    """
    if x.size < 8 or not np.isfinite(x).all():
        return None
    spectrum = periodogram_psd(_detrended(x), fs_hz)
    f, p = spectrum.frequency_hz, spectrum.column(0)
    df = spectrum.df_hz
    in_band = (f >= band_hz[0]) & (f <= band_hz[1])
    band_rms = math.sqrt(float(p[in_band].sum()) * df)
    noise_std = math.sqrt(median(p[in_band]) / math.log(2.0) * fs_hz / 2.0)
    s_arr = x if slow is None or not np.isfinite(slow).all() else slow
    raw = periodogram_psd(s_arr, fs_hz)
    below = raw.frequency_hz < band_hz[0]
    slow_rms = math.sqrt(float(raw.column(0)[below].sum()) * df + float(s_arr.mean()) ** 2)
    peak = find_peak(f, p, band_hz)
    cand = None
    if peak is not None:
        prom = prominence_db(f, p, peak)
        cand = LockCandidate(
            frequency_hz=peak.frequency_hz,
            power=peak.power,
            prominence_db=prom if prom is not None else 0.0,
        )
    return WindowLevels(
        peak=cand,
        band_rms=band_rms,
        noise_std=noise_std,
        slow_rms=slow_rms,
        frequency_hz=f,
        psd=p,
    )


def explained_fraction(estimate: FloatArray, fs_hz: float, candidate: LockCandidate) -> float:
    """Share of the candidate peak's power that the tracker's tremor estimate ``(m,)`` carries
    at the peak's frequency, in [0, inf): about 1 when the tracker follows that tremor, about 0
    when it does not (it tracks something else, or the voluntary model absorbed the tremor)."""
    if not np.isfinite(estimate).all() or candidate.power <= 0:
        return 1.0
    spectrum = periodogram_psd(_detrended(estimate), fs_hz)
    f, p = spectrum.frequency_hz, spectrum.column(0)
    lobe = np.abs(f - candidate.frequency_hz) <= 2.5 * spectrum.df_hz
    return float(p[lobe].sum() * spectrum.df_hz) / candidate.power
