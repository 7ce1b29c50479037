"""Tremor frequency over time: the spectrogram's peak per window."""

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import signal

from tremorlab.errors import AnalysisError
from tremorlab.signals._types import BoolArray, FloatArray
from tremorlab.signals.peaks import find_peak, median, prominence_db

__all__ = ["FrequencyTrack", "frequency_over_time"]


@dataclass(frozen=True, slots=True)
class FrequencyTrack:
    """Per-window peak frequency and whether the window shows tremor.

    Attributes
    ----------
    times_s : (m,) array, s
        Window centres from the start of the signal.
    frequency_hz : (m,) array, Hz
        Interpolated largest local peak in the tremor band (NaN where the band has none).
    snr_db : (m,) array, dB
        Peak density over the median density of the analysis band (NaN without a peak).
    prominence_db : (m,) array, dB
        Peak density over the higher of its flanks, 0.75-2 Hz away on each side (NaN without a
        peak).
    tremor : (m,) bool array
        ``snr_db >= snr_threshold_db`` and ``prominence_db >= prominence_threshold_db``.
    window_s : float, s
    """

    times_s: FloatArray
    frequency_hz: FloatArray
    snr_db: FloatArray
    prominence_db: FloatArray
    tremor: BoolArray
    window_s: float
    snr_threshold_db: float
    prominence_threshold_db: float

    @property
    def tremor_fraction(self) -> float:
        """Fraction of windows with tremor (0 when there are no windows)."""
        return float(self.tremor.mean()) if self.tremor.size else 0.0


def frequency_over_time(
    x: npt.ArrayLike,
    fs_hz: float,
    *,
    nperseg: int = 256,
    overlap: float = 0.5,
    window: str = "hamming",
    analysis_band_hz: tuple[float, float] = (2.0, 20.0),
    tremor_band_hz: tuple[float, float] = (3.0, 12.0),
    snr_threshold_db: float = 13.0,
    prominence_threshold_db: float = 6.0,
) -> FrequencyTrack:
    """Peak frequency per spectrogram window of ``x`` ``(n,)``.

    A window counts as tremor when the largest local peak of its periodogram in the tremor band
    stands ``snr_threshold_db`` above the median of the analysis band *and*
    ``prominence_threshold_db`` above its own flanks. The first test rejects flat spectra, the
    second the slope of voluntary motion leaking into the band's low edge. 13 dB keeps the
    false-alarm rate of a single Hamming periodogram of white noise near 1e-4 per window (each
    bin is exponential; the largest of ~45 in the band passes 20 times the median with
    probability about 45 e^-13.8). Both are simple
    spectral rules, not a tremor classifier: a rhythmic voluntary movement in the band passes
    them too.
    """
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 1:
        raise AnalysisError(f"frequency over time needs a 1-D signal, found shape {arr.shape}")
    if arr.size < nperseg:
        raise AnalysisError(
            f"the signal is {arr.size / fs_hz:.2f} s long, shorter than one window "
            f"({nperseg / fs_hz:.2f} s)"
        )
    noverlap = min(nperseg - 1, round(overlap * nperseg))
    f, t, sxx = signal.spectrogram(
        arr,
        fs=fs_hz,
        window=window,
        nperseg=nperseg,
        noverlap=noverlap,
        detrend="constant",
        scaling="density",
        mode="psd",
    )
    f = np.asarray(f, dtype=np.float64)
    analysis = (f >= analysis_band_hz[0]) & (f <= analysis_band_hz[1])
    if not ((f >= tremor_band_hz[0]) & (f <= tremor_band_hz[1])).any() or not analysis.any():
        raise AnalysisError("the spectrogram has no bin in the tremor band; use a longer window")
    m = sxx.shape[1]
    freq = np.full(m, np.nan)
    snr = np.full(m, np.nan)
    prom = np.full(m, np.nan)
    for j in range(m):
        col = np.asarray(sxx[:, j], dtype=np.float64)
        peak = find_peak(f, col, tremor_band_hz)
        if peak is None:
            continue
        freq[j] = peak.frequency_hz
        floor = median(col[analysis])
        if floor > 0 and peak.density > 0:
            snr[j] = 10.0 * np.log10(peak.density / floor)
        pr = prominence_db(f, col, peak)
        if pr is not None:
            prom[j] = pr
    with np.errstate(invalid="ignore"):
        tremor = (snr >= snr_threshold_db) & (prom >= prominence_threshold_db)
    return FrequencyTrack(
        times_s=np.asarray(t, dtype=np.float64),
        frequency_hz=freq,
        snr_db=snr,
        prominence_db=prom,
        tremor=np.asarray(tremor, dtype=np.bool_),
        window_s=nperseg / fs_hz,
        snr_threshold_db=snr_threshold_db,
        prominence_threshold_db=prominence_threshold_db,
    )
