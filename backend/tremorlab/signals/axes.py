"""The principal tremor axis of a multi-axis sensor."""

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import signal

from tremorlab.errors import AnalysisError
from tremorlab.signals._types import FloatArray

__all__ = ["PrincipalAxis", "principal_axis"]


@dataclass(frozen=True, slots=True)
class PrincipalAxis:
    """The direction with the most power in the tremor band.

    Attributes
    ----------
    direction : (k,) array
        Unit vector in the sensor's axes; its largest component is positive (the sign of an
        axis is arbitrary, this makes it repeatable).
    projected : (n,) array
        The input projected on ``direction`` (same unit as the input).
    band_power_fraction : float
        Share of the tremor-band power along the axis (1 for a purely linear tremor, 1/k for an
        isotropic one).
    band_power : float
        The band-passed signal's mean square along the axis (the input's unit squared): which
        of two sensors moves more in the band.
    """

    direction: FloatArray
    projected: FloatArray
    band_power_fraction: float
    band_power: float


def principal_axis(
    x: npt.ArrayLike, fs_hz: float, band_hz: tuple[float, float] = (3.0, 12.0), *, order: int = 4
) -> PrincipalAxis:
    """Principal axis of ``x`` ``(n, k)`` in ``band_hz``.

    The band-passed (zero-phase Butterworth) signals' covariance ``C`` is the real part of the
    cross-spectral matrix integrated over the band; its leading eigenvector maximises the band
    power ``uᵀ C u`` over unit vectors ``u``.
    """
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] < 2:
        raise AnalysisError(f"a principal axis needs an (n, k>=2) array, found shape {arr.shape}")
    hi = min(band_hz[1], 0.45 * fs_hz)
    if hi <= band_hz[0]:
        raise AnalysisError(
            f"{fs_hz:g} Hz is too slow for the band {band_hz[0]:g}-{band_hz[1]:g} Hz"
        )
    sos = signal.butter(order, (band_hz[0], hi), btype="bandpass", fs=fs_hz, output="sos")
    # sosfiltfilt pads each end by 3 filter lengths (its default padlen) and needs more samples
    edge = 3 * (2 * len(sos) + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum())))
    if arr.shape[0] <= edge:
        raise AnalysisError(
            f"a principal axis in {band_hz[0]:g}-{hi:g} Hz needs more than {edge} samples, "
            f"found {arr.shape[0]}"
        )
    filtered = np.asarray(signal.sosfiltfilt(sos, arr - arr.mean(axis=0), axis=0))
    cov = filtered.T @ filtered / max(1, filtered.shape[0])
    values, vectors = np.linalg.eigh(cov)
    u = vectors[:, -1]
    if u[np.argmax(np.abs(u))] < 0:
        u = -u
    total = float(values.sum())
    fraction = float(values[-1] / total) if total > 0 else 1.0 / arr.shape[1]
    return PrincipalAxis(
        direction=np.asarray(u, dtype=np.float64),
        projected=np.asarray(arr @ u, dtype=np.float64),
        band_power_fraction=fraction,
        band_power=max(float(values[-1]), 0.0),
    )
