"""Sampling rate from a column of sample times, with the checks a clinician's file needs."""

from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from tremorlab.errors import RecordingError

__all__ = ["rate_from_times"]

# A sample interval may jitter by this fraction of the typical interval before we call it a gap.
_MAX_JITTER = 0.5


def rate_from_times(
    time_s: npt.ArrayLike,
    *,
    row_label: str = "row",
    row_number: Callable[[int], int] | None = None,
) -> float:
    """The mean sampling rate of strictly increasing, near-uniform sample times.

    Parameters
    ----------
    time_s : (n,) array, s
    row_label : str
        What a position is called in messages ("line", "row").
    row_number : callable, optional
        The number to give sample i in messages (a CSV file's line number, counting its
        header, blank and comment lines); default i. Asked only for a message.

    Returns
    -------
    float, Hz
        ``(n - 1) / (t[-1] - t[0])``: the mean rate, which keeps spectral frequencies right
        when a device's clock jitters.

    Raises
    ------
    RecordingError
        On fewer than two samples, non-finite times, duplicated or decreasing times, or a gap
        (an interval more than 50% away from the median interval).
    """
    at = row_number or (lambda i: i)
    t = np.asarray(time_s, dtype=np.float64)
    if t.ndim != 1 or t.size < 2:
        raise RecordingError("the time column needs at least two samples to give a sampling rate")
    bad = ~np.isfinite(t)
    if bad.any():
        i = int(np.argmax(bad))
        raise RecordingError(
            f"the time column has {int(bad.sum())} missing or non-numeric values "
            f"(first at {row_label} {at(i)})"
        )
    dt = np.diff(t)
    if (dt == 0).any():
        i = int(np.argmax(dt == 0))
        raise RecordingError(
            f"duplicated time {t[i]:.6g} s at {row_label}s {at(i)} and {at(i + 1)}"
        )
    if (dt < 0).any():
        i = int(np.argmax(dt < 0))
        raise RecordingError(
            f"time goes backwards at {row_label} {at(i + 1)} "
            f"({t[i + 1]:.6g} s after {t[i]:.6g} s): times must increase"
        )
    median = float(np.median(dt))
    off = np.abs(dt - median) > _MAX_JITTER * median
    if off.any():
        i = int(np.argmax(off))
        raise RecordingError(
            f"the sample interval jumps to {dt[i]:.6g} s at {row_label} {at(i + 1)} "
            f"(typical {median:.6g} s): the recording has a gap or an irregular clock; "
            "split it or resample it uniformly"
        )
    return float((t.size - 1) / (t[-1] - t[0]))
