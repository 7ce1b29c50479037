"""The version of TremorLab's spectral analysis: what a stored report's numbers were made by.

A report is made once and stored; a later TremorLab whose analysis gives other numbers for the
same recording and parameters must not serve the old ones as its own, nor plot them beside its
own in a patient's trend. ``ANALYSIS_VERSION`` is raised whenever a report's figures change for
the same input; it is part of a report's cache key and is in the report (``analysis_version``),
so a report of an older version is made again when asked for, and is left out of the trend
when one of this version describes the same recording, trial and parameters.

History:

1. Up to 2026-12-24 (reports without the key).
2. 2026-12-24: the clinical amplitude is the peak's (``sqrt(2 peak_power)``), not the band's;
   the paper-shaped example recording is damped as the paper read it; gaps are counted in
   samples; notes for a span past the recording's end, a cut EMG band, a target rate above the
   recording's. (The resampler's line padding and the per-sensor principal axes of the day
   before changed accelerometer figures too, without a version.)

A light module (no numerical imports): the API reads it at every report it lists.
"""

__all__ = ["ANALYSIS_VERSION"]

ANALYSIS_VERSION = 2
