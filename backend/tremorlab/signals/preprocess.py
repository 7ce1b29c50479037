"""Preprocessing before spectral analysis: resampling, high-pass, EMG envelope.

Defaults follow Gebai et al. (section 2): 5 kHz recordings downsampled by 100 to 50 Hz with an
anti-aliasing filter, then a zero-phase high-pass at 1.5 Hz against drift and movement artefacts.
"""

import math
from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy import signal

from tremorlab.errors import AnalysisError
from tremorlab.signals._types import FloatArray

__all__ = ["downsample", "emg_envelope", "highpass", "resample_factors"]


def resample_factors(fs_hz: float, target_fs_hz: float, *, max_up: int = 10) -> tuple[int, int]:
    """Integer factors ``(up, down)`` taking ``fs_hz`` close to ``target_fs_hz``.

    Never upsamples: a rate at or below ``1.05 * target_fs_hz`` is kept (``(1, 1)``). Otherwise
    the smallest ``up`` (at most ``max_up``) whose rate ``fs up / down`` is within 2.5% of the
    target is taken, else the nearest: 5000 -> 50 Hz is ``(1, 100)``, 1000 -> 50 is ``(1, 20)``,
    99.8 -> 49.9 is ``(1, 2)``, 128 -> 51.2 is ``(2, 5)`` and 120 -> 50 is ``(5, 12)``.
    """
    if target_fs_hz <= 0:
        raise AnalysisError(f"the target rate must be positive, not {target_fs_hz} Hz")
    if fs_hz <= 1.05 * target_fs_hz:
        return 1, 1
    best = (math.inf, 1, 1)
    for up in range(1, max_up + 1):
        down = max(up, round(fs_hz * up / target_fs_hz))
        err = abs(fs_hz * up / down - target_fs_hz)
        if err <= 0.025 * target_fs_hz:
            best = (err, up, down)
            break
        if err < best[0]:
            best = (err, up, down)
    g = math.gcd(best[1], best[2])
    return best[1] // g, best[2] // g


def edge_padding(n_samples: int) -> Literal["line", "mean"]:
    """``resample_poly``'s extension beyond the ends: along the line through the first and
    last samples, or, for a single sample (whose line is 0/0: all NaN), by itself."""
    return "line" if n_samples >= 2 else "mean"


def downsample(x: npt.ArrayLike, fs_hz: float, target_fs_hz: float) -> tuple[FloatArray, float]:
    """Anti-aliased resampling along axis 0 towards ``target_fs_hz``.

    Uses ``scipy.signal.resample_poly`` (a Kaiser-windowed FIR low-pass at the new Nyquist, applied
    polyphase, so zero phase and linear cost), each channel extended beyond its ends along the
    line through its first and last samples (``padtype="line"``; a single sample: by itself):
    with the default zero padding an offset (gravity on an accelerometer axis, a rectified
    EMG's mean) is a step at both ends, whose ringing reaches the tremor band.

    Returns
    -------
    y : (m, ...) array
    fs_out_hz : float, Hz
        ``fs_hz * up / down``; equals ``target_fs_hz`` when the ratio is rational and small.
    """
    arr = np.asarray(x, dtype=np.float64)
    up, down = resample_factors(fs_hz, target_fs_hz)
    if (up, down) == (1, 1):
        return arr, float(fs_hz)
    y = signal.resample_poly(arr, up, down, axis=0, padtype=edge_padding(arr.shape[0]))
    return np.asarray(y, dtype=np.float64), fs_hz * up / down


def highpass(x: npt.ArrayLike, fs_hz: float, cutoff_hz: float, *, order: int = 4) -> FloatArray:
    """Zero-phase Butterworth high-pass along axis 0.

    The filter runs forward and backward (``sosfiltfilt``), so the phase is zero and the
    magnitude is the square of an order-``order`` Butterworth: -6 dB at ``cutoff_hz``.
    ``cutoff_hz <= 0`` returns the mean-removed signal.
    """
    arr = np.asarray(x, dtype=np.float64)
    if cutoff_hz <= 0:
        return np.asarray(arr - arr.mean(axis=0), dtype=np.float64)
    if cutoff_hz >= fs_hz / 2:
        raise AnalysisError(
            f"the high-pass cut-off {cutoff_hz:g} Hz is above the Nyquist frequency "
            f"{fs_hz / 2:g} Hz"
        )
    sos = signal.butter(order, cutoff_hz, btype="highpass", fs=fs_hz, output="sos")
    padlen = min(arr.shape[0] - 1, 3 * (2 * len(sos) + 1) * 4)
    return np.asarray(signal.sosfiltfilt(sos, arr, axis=0, padlen=padlen), dtype=np.float64)


def emg_envelope(
    x: npt.ArrayLike,
    fs_hz: float,
    *,
    band_hz: tuple[float, float] = (20.0, 450.0),
    order: int = 4,
) -> FloatArray:
    """Full-wave rectified, band-passed surface EMG along axis 0.

    Tremor shows in EMG as a rhythmic modulation of a broadband carrier; its spectrum appears
    after band-pass (default 20-450 Hz, the upper edge lowered to 0.45 ``fs_hz`` when needed) and
    rectification. The downsampling that follows is the envelope's low-pass.
    """
    arr = np.asarray(x, dtype=np.float64)
    lo, hi = band_hz[0], min(band_hz[1], 0.45 * fs_hz)
    if hi <= lo:
        raise AnalysisError(
            f"EMG at {fs_hz:g} Hz is too slow for an envelope above {lo:g} Hz; "
            "give it as an already rectified envelope"
        )
    sos = signal.butter(order, (lo, hi), btype="bandpass", fs=fs_hz, output="sos")
    return np.abs(np.asarray(signal.sosfiltfilt(sos, arr, axis=0), dtype=np.float64))
