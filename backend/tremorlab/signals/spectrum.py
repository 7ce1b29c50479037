"""Welch power spectral density of multichannel signals, and the one-window periodogram."""

import functools
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import signal

from tremorlab.errors import AnalysisError
from tremorlab.signals._types import FloatArray

__all__ = ["Spectrum", "periodogram_psd", "welch_psd"]


@dataclass(frozen=True, slots=True)
class Spectrum:
    """A one-sided power spectral density.

    Attributes
    ----------
    frequency_hz : (f,) array, Hz
    psd : (f, c) array, unit²/Hz
        One-sided density: integrating it over all frequencies gives the variance, so a sine of
        amplitude A integrates to A²/2 over its peak.
    fs_hz, nperseg, noverlap, window
        The estimator's parameters.
    """

    frequency_hz: FloatArray
    psd: FloatArray
    fs_hz: float
    nperseg: int
    noverlap: int
    window: str

    @property
    def df_hz(self) -> float:
        """Bin spacing, Hz (``fs_hz / nperseg``)."""
        return self.fs_hz / self.nperseg

    def column(self, i: int) -> FloatArray:
        return self.psd[:, i]


def welch_psd(
    x: npt.ArrayLike,
    fs_hz: float,
    *,
    window: str = "hamming",
    nperseg: int = 256,
    overlap: float = 0.8,
) -> Spectrum:
    """Welch PSD along axis 0 of ``x`` ``(n,)`` or ``(n, c)``.

    Defaults are Gebai et al.'s: a 256-point Hamming window with 80% overlap (5.12 s at 50 Hz,
    bins 0.195 Hz apart). Each segment's mean is removed.

    Raises
    ------
    AnalysisError
        If the signal is shorter than one window or the overlap is outside [0, 1).
    """
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[:, None]
    if not 0 <= overlap < 1:
        raise AnalysisError(f"the window overlap must be in [0, 1), not {overlap}")
    if nperseg < 8:
        raise AnalysisError(f"the analysis window needs at least 8 points, not {nperseg}")
    if arr.shape[0] < nperseg:
        raise AnalysisError(
            f"the signal is {arr.shape[0] / fs_hz:.2f} s long, shorter than one analysis window "
            f"({nperseg / fs_hz:.2f} s = {nperseg} points at {fs_hz:g} Hz)"
        )
    noverlap = min(nperseg - 1, round(overlap * nperseg))
    f, p = signal.welch(
        arr,
        fs=fs_hz,
        window=window,
        nperseg=nperseg,
        noverlap=noverlap,
        detrend="constant",
        scaling="density",
        axis=0,
    )
    return Spectrum(
        frequency_hz=np.asarray(f, dtype=np.float64),
        psd=np.asarray(p, dtype=np.float64),
        fs_hz=float(fs_hz),
        nperseg=int(nperseg),
        noverlap=noverlap,
        window=window,
    )


@functools.lru_cache(maxsize=32)
def _window(name: str, n: int) -> tuple[FloatArray, float]:
    w = np.asarray(signal.get_window(name, n), dtype=np.float64)
    w.setflags(write=False)
    return w, float(w @ w)


def periodogram_psd(x: npt.ArrayLike, fs_hz: float, *, window: str = "hamming") -> Spectrum:
    """One-sided PSD of ``x`` ``(n,)`` from one window over all of it: what
    ``welch_psd(x, fs_hz, window=window, nperseg=n, overlap=0)`` gives, without scipy's
    per-call set-up (the tracker's lock checks call this twice a second on the sample path).

    The mean is removed; ``P_k = c |Σ w_i x_i e^{-2πjik/n}|² / (fs Σ w_i²)`` with ``c = 2``
    except at 0 Hz and, for even n, at Nyquist (``c = 1``), so the density integrates to the
    windowed variance.

    Raises
    ------
    AnalysisError
        If ``x`` is not one-dimensional or has fewer than 8 points.
    """
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 1 or arr.size < 8:
        raise AnalysisError(
            f"the periodogram needs one channel of at least 8 points, not shape {arr.shape}"
        )
    n = arr.size
    w, w_energy = _window(window, n)
    spec = np.fft.rfft((arr - arr.mean()) * w)
    psd = (spec.real**2 + spec.imag**2) / (fs_hz * w_energy)
    psd[1 : n // 2 + (n % 2)] *= 2.0
    return Spectrum(
        frequency_hz=np.asarray(np.fft.rfftfreq(n, 1.0 / fs_hz), dtype=np.float64),
        psd=psd[:, None],
        fs_hz=float(fs_hz),
        nperseg=n,
        noverlap=0,
        window=window,
    )
