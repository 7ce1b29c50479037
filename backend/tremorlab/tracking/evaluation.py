"""How well a tracker did: on a scenario (accuracy %, frequency RMSE, convergence time) and on a
real recording (its frequency against the spectral peak of labelled windows).

The literature's accuracy figure (SCIENCE.md section 1) is
``accuracy % = 100 (1 − RMS(s_t − ŝ_t) / RMS(s_t))``: 100 is perfect, 0 is no better than
estimating zero, negative is worse than that.
"""

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from tremorlab.errors import AnalysisError
from tremorlab.signals.peaks import find_peak
from tremorlab.signals.spectrum import welch_psd
from tremorlab.signals.timefreq import frequency_over_time
from tremorlab.tracking.base import Estimates, FloatArray
from tremorlab.tracking.scenarios import Scenario

__all__ = [
    "Score",
    "WindowAgreement",
    "accuracy_percent",
    "causal_peak_frequency",
    "convergence_time_s",
    "frequency_rmse_hz",
    "rms",
    "score",
    "window_agreement",
    "window_peak_hz",
]


def rms(x: npt.ArrayLike) -> float:
    """Root mean square of the finite values of ``x`` (NaN if there are none)."""
    arr = np.asarray(x, dtype=np.float64)
    arr = arr[np.isfinite(arr)]
    return float(np.sqrt(np.mean(arr**2))) if arr.size else math.nan


def accuracy_percent(true: npt.ArrayLike, estimate: npt.ArrayLike) -> float:
    """``100 (1 − RMS(true − estimate) / RMS(true))``, %.

    Raises
    ------
    AnalysisError
        If the arrays differ in length or ``true`` is identically zero.
    """
    s = np.asarray(true, dtype=np.float64)
    e = np.asarray(estimate, dtype=np.float64)
    if s.shape != e.shape:
        raise AnalysisError(f"expected two arrays of the same shape, found {s.shape} and {e.shape}")
    ref = rms(s)
    if not ref > 0:
        raise AnalysisError("the accuracy is undefined for a true tremor that is zero throughout")
    return 100.0 * (1.0 - rms(s - e) / ref)


def frequency_rmse_hz(true_hz: npt.ArrayLike, estimate_hz: npt.ArrayLike) -> float:
    """RMS frequency error over the samples where the true frequency is defined (not NaN), Hz."""
    f = np.asarray(true_hz, dtype=np.float64)
    g = np.asarray(estimate_hz, dtype=np.float64)
    return rms(np.where(np.isfinite(f), g - f, np.nan))


def convergence_time_s(
    true_hz: FloatArray,
    estimate_hz: FloatArray,
    fs_hz: float,
    *,
    event_s: float = 0.0,
    end_s: float = math.inf,
    tolerance_hz: float = 0.5,
    hold_s: float = 1.0,
) -> float:
    """Time from ``event_s`` until the frequency error stays within ``tolerance_hz``, s.

    "Stays" means: from that sample to ``end_s`` (the next event, default the end of the
    scenario), the median absolute error over every following ``hold_s`` window is within the
    tolerance. Samples without tremor (NaN truth) end the stretch considered. ``inf`` when the
    tracker never converges.
    """
    i0 = round(event_s * fs_hz)
    i1 = true_hz.size if math.isinf(end_s) else min(true_hz.size, round(end_s * fs_hz))
    f = true_hz[i0:i1]
    g = estimate_hz[i0:i1]
    defined = np.isfinite(f)
    if not defined.any():
        return math.inf
    first = int(np.argmax(defined))
    stop = first + (int(np.argmin(defined[first:])) if not defined[first:].all() else f.size)
    stop = min(stop, f.size)
    err = np.abs(g[first:stop] - f[first:stop])
    w = max(1, round(hold_s * fs_hz))
    if err.size < w:
        return math.inf
    # median of each window starting at sample i, i = 0 ... m-w
    windows = np.lib.stride_tricks.sliding_window_view(err, w)
    med = np.median(windows, axis=1)
    bad = np.flatnonzero(med > tolerance_hz)
    if bad.size == 0:
        return first / fs_hz
    k = int(bad[-1]) + 1
    if k >= med.size:
        return math.inf
    return (first + k) / fs_hz


@dataclass(frozen=True, slots=True)
class Score:
    """A tracker's figures on one scenario.

    Attributes
    ----------
    accuracy_percent : float, %
        Tremor estimation accuracy after ``skip_s``.
    frequency_rmse_hz : float, Hz
        After ``skip_s``, over the samples with tremor.
    convergence_s : float, s
        Worst over the scenario's events (start, jump, burst onsets followed by at least 3 s)
        of :func:`convergence_time_s`, each up to the next event.
    voluntary_rmse : float, signal unit
        ``RMS(s_v − ŝ_v)`` after ``skip_s``.
    power_error_percent : float, %
        Median over the samples with tremor after ``skip_s`` of ``100 (P̂ − P) / P``.
    """

    accuracy_percent: float
    frequency_rmse_hz: float
    convergence_s: float
    voluntary_rmse: float
    power_error_percent: float


def score(scenario: Scenario, estimates: Estimates, *, skip_s: float = 2.0) -> Score:
    """Score ``estimates`` against ``scenario``'s truth, ignoring the first ``skip_s`` seconds."""
    if len(estimates) != scenario.n_samples:
        raise AnalysisError(
            f"expected {scenario.n_samples} estimates (one per sample), found {len(estimates)}"
        )
    i = round(skip_s * scenario.fs_hz)
    duration_s = scenario.n_samples / scenario.fs_hz
    ends = (*scenario.events_s[1:], duration_s)
    # events followed by less than 3 s of scenario cannot show convergence: left out
    spans = [(e, end) for e, end in zip(scenario.events_s, ends, strict=True) if end - e >= 3.0]
    conv = max(
        convergence_time_s(
            scenario.frequency_hz, estimates.frequency_hz, scenario.fs_hz, event_s=e, end_s=end
        )
        for e, end in spans or [(0.0, duration_s)]
    )
    true_p = scenario.tremor_power[i:]
    on = true_p > 0
    rel = 100.0 * (estimates.tremor_power[i:][on] - true_p[on]) / true_p[on]
    return Score(
        accuracy_percent=accuracy_percent(scenario.s_t[i:], estimates.s_t[i:]),
        frequency_rmse_hz=frequency_rmse_hz(scenario.frequency_hz[i:], estimates.frequency_hz[i:]),
        convergence_s=conv,
        voluntary_rmse=rms(scenario.s_v[i:] - estimates.s_v[i:]),
        power_error_percent=float(np.median(rel)) if rel.size else math.nan,
    )


# --- real recordings: a tracker's frequency against the spectral peak of labelled windows ------
def _window_bounds(n: int, fs_hz: float, start_s: float, window_s: float) -> tuple[int, int] | None:
    """Sample indices ``[i0, i1)`` of ``start_s`` + ``window_s`` in ``n`` samples; None when the
    window is not wholly inside them."""
    i0, i1 = round(start_s * fs_hz), round((start_s + window_s) * fs_hz)
    return (i0, i1) if i0 >= 0 and i1 <= n else None


def window_peak_hz(
    signal: FloatArray,
    fs_hz: float,
    start_s: float,
    *,
    window_s: float = 4.0,
    band_hz: tuple[float, float] = (3.0, 12.0),
) -> float:
    """The Welch peak of ``signal[start_s : start_s + window_s]`` in ``band_hz``, Hz.

    One Hamming window over the whole stretch (the resolution is ``1 / window_s``), the peak
    interpolated between bins (:func:`tremorlab.signals.find_peak`). NaN when the stretch is not
    wholly inside the signal, holds a non-finite value, or has no peak in the band.
    """
    bounds = _window_bounds(signal.size, fs_hz, start_s, window_s)
    if bounds is None or bounds[1] - bounds[0] < 8:
        return math.nan
    x = signal[bounds[0] : bounds[1]]
    if not np.isfinite(x).all():
        return math.nan
    spectrum = welch_psd(x, fs_hz, nperseg=x.size)
    peak = find_peak(spectrum.frequency_hz, spectrum.column(0), band_hz)
    return math.nan if peak is None else peak.frequency_hz


@dataclass(frozen=True, slots=True)
class WindowAgreement:
    """A frequency estimate against the spectral peak of windows of a recording.

    Attributes
    ----------
    start_s : (w,) array, s
        Where each window starts.
    reference_hz : (w,) array, Hz
        :func:`window_peak_hz` of each window.
    estimate_hz : (w,) array, Hz
        Median of the estimate's finite values within each window (NaN if none).
    tolerance_hz : float, Hz
    """

    start_s: FloatArray
    reference_hz: FloatArray
    estimate_hz: FloatArray
    tolerance_hz: float

    @property
    def error_hz(self) -> FloatArray:
        """``|estimate − reference|`` per window (NaN where either is undefined)."""
        return np.asarray(np.abs(self.estimate_hz - self.reference_hz), dtype=np.float64)

    @property
    def agree(self) -> int:
        """Windows whose error is within the tolerance."""
        return int(np.count_nonzero(self.error_hz <= self.tolerance_hz))

    @property
    def median_error_hz(self) -> float:
        """Median of :attr:`error_hz`; NaN if any window's error is undefined (a window outside
        the signal, with a gap, or with no peak: nothing is left out silently)."""
        err = self.error_hz
        return float(np.median(err)) if np.isfinite(err).all() and err.size else math.nan


def window_agreement(
    frequency_hz: npt.ArrayLike,
    signal: npt.ArrayLike,
    fs_hz: float,
    starts_s: npt.ArrayLike,
    *,
    window_s: float = 4.0,
    band_hz: tuple[float, float] = (3.0, 12.0),
    tolerance_hz: float = 0.5,
) -> WindowAgreement:
    """How often a per-sample frequency ``(n,)`` agrees with the Welch peak of ``signal``
    ``(n,)`` in the windows starting at ``starts_s`` (each ``window_s`` long).

    Raises
    ------
    AnalysisError
        If ``frequency_hz`` and ``signal`` differ in length.
    """
    f = np.asarray(frequency_hz, dtype=np.float64)
    x = np.asarray(signal, dtype=np.float64)
    if f.shape != x.shape:
        raise AnalysisError(
            f"expected one frequency per sample, found {f.size} for {x.size} samples"
        )
    starts = np.asarray(starts_s, dtype=np.float64).reshape(-1)
    ref = np.array(
        [window_peak_hz(x, fs_hz, s, window_s=window_s, band_hz=band_hz) for s in starts]
    )
    est = np.full(starts.size, math.nan)
    for k, s in enumerate(starts):
        bounds = _window_bounds(f.size, fs_hz, s, window_s)
        if bounds is None:
            continue  # as window_peak_hz: a window not wholly inside the signal has no figure
        seg = f[bounds[0] : bounds[1]]
        seg = seg[np.isfinite(seg)]
        if seg.size:
            est[k] = float(np.median(seg))
    return WindowAgreement(starts, ref, est, tolerance_hz)


def causal_peak_frequency(
    signal: npt.ArrayLike,
    fs_hz: float,
    *,
    window_s: float = 2.0,
    interval_s: float = 0.5,
    band_hz: tuple[float, float] = (3.0, 12.0),
) -> FloatArray:
    """What the reference estimator would report online: at every sample ``(n,)``, the Welch
    peak (:func:`window_peak_hz`) of the last ``window_s``, recomputed every ``interval_s`` and
    held in between, Hz. NaN until the first window is full, and while the last window held a
    non-finite sample or had no peak. Not a tracker (no tremor component; its estimate describes
    the last ``window_s``, centred about ``window_s / 2`` back, plus up to ``interval_s``); a
    yardstick for the trackers on real data, where the truth is not known. The windows are
    :func:`tremorlab.signals.frequency_over_time`'s (the Hamming periodogram of
    :func:`window_peak_hz`), one every ``interval_s``.

    Raises
    ------
    AnalysisError
        If ``interval_s`` is longer than ``window_s`` (samples would go unseen).
    """
    x = np.asarray(signal, dtype=np.float64)
    n_win, n_step = round(window_s * fs_hz), max(1, round(interval_s * fs_hz))
    if n_step > n_win:
        raise AnalysisError(
            f"the online peak is recomputed every {interval_s:g} s, longer than its "
            f"{window_s:g} s window: samples would go unseen"
        )
    out = np.full(x.size, math.nan)
    if x.size < n_win:
        return out
    # the spectrogram's segments start every n_step samples: segment j ends at j n_step + n_win
    track = frequency_over_time(
        x, fs_hz, nperseg=n_win, overlap=1.0 - n_step / n_win, tremor_band_hz=band_hz
    )
    for j, peak_hz in enumerate(track.frequency_hz):
        end = j * n_step + n_win
        out[end - 1 : end - 1 + n_step] = peak_hz
    return out
