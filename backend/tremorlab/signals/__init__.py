"""Pure numerics of tremor spectra (numpy and scipy only).

Preprocessing as in Gebai et al. (anti-aliased downsampling, zero-phase high-pass), Welch PSD,
dominant peaks with sub-bin frequency, harmonics, half-power bands and damping (with the bias the
analysis window causes), band power and clinical amplitudes, the principal tremor axis of a
3-axis sensor, EMG-motion coherence, and frequency over time.
"""

from tremorlab.signals.axes import principal_axis
from tremorlab.signals.coherence import coherence_at
from tremorlab.signals.damping import (
    correct_damping_ratio,
    expected_half_power_damping,
    nperseg_for_damping,
    window_half_power_bandwidth_hz,
)
from tremorlab.signals.metrics import (
    angle_amplitude_deg,
    band_power,
    displacement_amplitude_cm,
)
from tremorlab.signals.peaks import Peak, find_harmonics, find_peak, half_power_band
from tremorlab.signals.preprocess import (
    downsample,
    emg_envelope,
    highpass,
    resample_factors,
)
from tremorlab.signals.spectrum import Spectrum, periodogram_psd, welch_psd
from tremorlab.signals.timefreq import FrequencyTrack, frequency_over_time

__all__ = [
    "FrequencyTrack",
    "Peak",
    "Spectrum",
    "angle_amplitude_deg",
    "band_power",
    "coherence_at",
    "correct_damping_ratio",
    "displacement_amplitude_cm",
    "downsample",
    "emg_envelope",
    "expected_half_power_damping",
    "find_harmonics",
    "find_peak",
    "frequency_over_time",
    "half_power_band",
    "highpass",
    "nperseg_for_damping",
    "periodogram_psd",
    "principal_axis",
    "resample_factors",
    "welch_psd",
    "window_half_power_bandwidth_hz",
]
