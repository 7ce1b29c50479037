"""Spectral peaks: sub-bin frequency, lobe power, harmonics and the half-power band."""

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from tremorlab.signals._types import FloatArray

__all__ = [
    "Peak",
    "find_harmonics",
    "find_peak",
    "half_power_band",
    "interpolate_log_parabola",
    "local_maxima",
    "median",
    "prominence_db",
]

_TINY = 1e-300


@dataclass(frozen=True, slots=True)
class Peak:
    """A spectral peak.

    Attributes
    ----------
    frequency_hz : float, Hz
        Sub-bin frequency from a parabola through the log-power of the top three bins (exact for
        a Gaussian lobe; for a Hamming window the error is below 2% of a bin).
    index : int
        The bin of the largest value.
    density : float, unit²/Hz
        The interpolated height of the peak.
    power : float, unit²
        The PSD integrated over the window's main lobe around the peak (bins within
        ``lobe_bins + 0.5`` bins of ``frequency_hz``): A²/2 for a sine of amplitude A, whatever
        its position between bins.
    """

    frequency_hz: float
    index: int
    density: float
    power: float


def median(values: npt.ArrayLike) -> float:
    """The median of all of ``values`` (flattened), the value ``np.median`` gives (NaN when one
    is NaN or there is none), at a tenth of its cost on the few dozen bins of a spectrum's band
    (a sort; ``np.median``'s checks and dispatch cost about 20 µs a call, and the tracker's lock
    checks make three twice a second)."""
    ordered = np.sort(np.asarray(values, dtype=np.float64), axis=None)  # NaN sorts last
    n = ordered.size
    if n == 0 or math.isnan(ordered[-1]):
        return math.nan
    k = n // 2
    return float(ordered[k]) if n % 2 else 0.5 * (float(ordered[k - 1]) + float(ordered[k]))


def interpolate_log_parabola(
    p_left: npt.ArrayLike, p_mid: npt.ArrayLike, p_right: npt.ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Offset (bins, in [-0.5, 0.5]) and height of the vertex of a parabola in log power.

    Vectorised over any shape; for three bins ``p_left, p_mid, p_right`` around a maximum.
    """
    a = np.log(np.maximum(np.asarray(p_left, dtype=np.float64), _TINY))
    b = np.log(np.maximum(np.asarray(p_mid, dtype=np.float64), _TINY))
    c = np.log(np.maximum(np.asarray(p_right, dtype=np.float64), _TINY))
    denom = a - 2.0 * b + c
    safe = np.where(denom < 0, denom, -1.0)
    delta = np.where(denom < 0, 0.5 * (a - c) / safe, 0.0)
    delta = np.clip(delta, -0.5, 0.5)
    height = np.exp(b - 0.25 * (a - c) * delta)
    return np.asarray(delta, dtype=np.float64), np.asarray(height, dtype=np.float64)


def local_maxima(p: FloatArray, candidates: npt.NDArray[np.intp]) -> npt.NDArray[np.intp]:
    """The candidate bins that are interior local maxima of ``p`` (``p[k-1] < p[k] >= p[k+1]``)."""
    inner = candidates[(candidates > 0) & (candidates < p.size - 1)]
    keep = (p[inner] > p[inner - 1]) & (p[inner] >= p[inner + 1])
    return inner[keep]


def find_peak(
    frequency_hz: npt.ArrayLike,
    psd: npt.ArrayLike,
    band_hz: tuple[float, float],
    *,
    lobe_bins: float = 2.0,
    local_max: bool = True,
) -> Peak | None:
    """The largest peak of ``psd`` within ``band_hz``, or None.

    Parameters
    ----------
    frequency_hz : (f,) array, Hz, uniformly spaced
    psd : (f,) array, unit²/Hz
    band_hz : (low, high), Hz
    lobe_bins : float
        Half-width of the window's main lobe in bins (2 for Hamming and Hann, 1 for a
        rectangular window, 3 for Blackman).
    local_max : bool
        Only accept a true local maximum (neighbours may lie outside the band). A spectrum that
        merely falls through the band (voluntary motion leaking in at its low edge) then has no
        peak, instead of a "peak" at the band edge. A maximum on the first bin outside the band
        is accepted too when its interpolated frequency lies inside: a sine at 3.0 Hz has its top
        bin at 2.93 Hz (50 Hz, 256 points) and belongs to a 3-12 Hz band. With False, the
        largest bin inside the band is taken.
    """
    f = np.asarray(frequency_hz, dtype=np.float64)
    p = np.asarray(psd, dtype=np.float64)
    idx = np.flatnonzero((f >= band_hz[0]) & (f <= band_hz[1]))
    if local_max:
        idx = np.union1d(local_maxima(p, idx), _edge_maxima(f, p, idx, band_hz))
    if idx.size == 0 or not np.any(p[idx] > 0):
        return None
    k = int(idx[np.argmax(p[idx])])
    df = float(f[1] - f[0])
    if 0 < k < p.size - 1:
        d, h = interpolate_log_parabola(p[k - 1], p[k], p[k + 1])
        delta, height = float(d), float(h)
    else:
        delta, height = 0.0, float(p[k])
    f0 = float(f[k] + delta * df)
    in_lobe = np.abs(f - f0) <= (lobe_bins + 0.5) * df
    power = float(p[in_lobe].sum() * df)
    return Peak(frequency_hz=f0, index=k, density=height, power=power)


def _edge_maxima(
    f: FloatArray, p: FloatArray, inside: npt.NDArray[np.intp], band_hz: tuple[float, float]
) -> npt.NDArray[np.intp]:
    """The local maxima on the bins just outside ``band_hz`` (``inside`` are the bins in it)
    whose log-parabola frequency lies inside the band."""
    if inside.size == 0 or f.size < 3:
        return np.empty(0, dtype=np.intp)
    edge = local_maxima(p, np.array([inside[0] - 1, inside[-1] + 1], dtype=np.intp))
    if edge.size == 0:
        return edge
    delta, _ = interpolate_log_parabola(p[edge - 1], p[edge], p[edge + 1])
    f0 = f[edge] + delta * (f[1] - f[0])
    keep = (f0 >= band_hz[0]) & (f0 <= band_hz[1])
    return np.asarray(edge[keep], dtype=np.intp)


def prominence_db(
    frequency_hz: npt.ArrayLike,
    psd: npt.ArrayLike,
    peak: Peak,
    *,
    inner_hz: float = 0.75,
    outer_hz: float = 2.0,
) -> float | None:
    """How far the peak rises above the higher of its two flanks, dB.

    Each flank's level is the median PSD between ``inner_hz`` and ``outer_hz`` from the peak on
    that side; taking the higher one means a slope (a spectrum falling through the band) has no
    prominence however high it starts. None when a flank has no bin.
    """
    f = np.asarray(frequency_hz, dtype=np.float64)
    p = np.asarray(psd, dtype=np.float64)
    d = f - peak.frequency_hz
    left = p[(d <= -inner_hz) & (d >= -outer_hz)]
    right = p[(d >= inner_hz) & (d <= outer_hz)]
    if left.size == 0 or right.size == 0 or peak.density <= 0:
        return None
    level = max(median(left), median(right))
    return 10.0 * math.log10(peak.density / level) if level > 0 else None


def half_power_band(
    frequency_hz: npt.ArrayLike,
    psd: npt.ArrayLike,
    peak: Peak,
    band_hz: tuple[float, float] | None = None,
) -> tuple[float | None, float | None]:
    """The -3 dB (half-power) edges around ``peak``, interpolated linearly between bins.

    Walks outwards from the peak bin until the PSD falls to half the peak height; an edge that
    is not reached inside ``band_hz`` (default: the whole spectrum) is None.

    Notes
    -----
    With the edges ``f1 < f0 < f2``, the half-power damping ratio is ``(f2 - f1) / (2 f0)``
    (exact to first order for a lightly damped second-order resonance). The window widens every
    peak: see :mod:`tremorlab.signals.damping` for the bias and its correction.
    """
    f = np.asarray(frequency_hz, dtype=np.float64)
    p = np.asarray(psd, dtype=np.float64)
    lo_hz, hi_hz = band_hz if band_hz is not None else (float(f[0]), float(f[-1]))
    level = 0.5 * peak.density
    k = peak.index
    f1: float | None = None
    j = k
    while j > 0 and f[j - 1] >= lo_hz:
        if p[j - 1] <= level:
            f1 = _cross(f[j - 1], f[j], p[j - 1], p[j], level)
            break
        j -= 1
    f2: float | None = None
    j = k
    while j < p.size - 1 and f[j + 1] <= hi_hz:
        if p[j + 1] <= level:
            f2 = _cross(f[j], f[j + 1], p[j], p[j + 1], level)
            break
        j += 1
    return f1, f2


def _cross(fa: float, fb: float, pa: float, pb: float, level: float) -> float:
    if pb == pa:
        return float(0.5 * (fa + fb))
    return float(fa + (level - pa) * (fb - fa) / (pb - pa))


def find_harmonics(
    frequency_hz: npt.ArrayLike,
    psd: npt.ArrayLike,
    fundamental: Peak,
    band_hz: tuple[float, float],
    *,
    n_harmonics: int = 4,
    min_snr_db: float = 6.0,
    tolerance: float = 0.05,
    lobe_bins: float = 2.0,
) -> list[Peak]:
    """Peaks near ``h * f0`` (h = 2 ... n_harmonics) that stand out of the spectrum.

    A harmonic is accepted when the largest local maximum within ``h f0 (1 ± tolerance)`` (at
    least ±2 bins) lies inside ``band_hz`` and is ``min_snr_db`` above the median PSD of
    ``band_hz``.
    """
    f = np.asarray(frequency_hz, dtype=np.float64)
    p = np.asarray(psd, dtype=np.float64)
    idx = np.flatnonzero((f >= band_hz[0]) & (f <= band_hz[1]))
    if idx.size == 0:
        return []
    threshold = median(p[idx]) * 10 ** (min_snr_db / 10)
    df = float(f[1] - f[0])
    found: list[Peak] = []
    for h in range(2, n_harmonics + 1):
        target = h * fundamental.frequency_hz
        half = max(2 * df, tolerance * target)
        lo, hi = target - half, min(target + half, band_hz[1])
        if lo < band_hz[0] or lo >= hi:
            continue
        cand = find_peak(f, p, (lo, hi), lobe_bins=lobe_bins)
        if cand is not None and cand.density >= threshold:
            found.append(cand)
    return found
