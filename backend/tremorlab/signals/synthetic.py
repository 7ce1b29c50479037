"""Synthetic tremor signals with known answers, for tests, benchmarks and the demo.

The resonator is the discrete filter whose poles are those of a continuous second-order system
(``exp(s T)`` with ``s = -ζω0 ± jω0 sqrt(1-ζ²)``), so its decay rate and frequency are exact at any
sampling rate; :func:`resonator_half_power_band_hz` gives its half-power band from the filter's
own transfer function (the "as generated" truth), not from a formula.
"""

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import signal

from tremorlab.signals._types import FloatArray

__all__ = [
    "ChannelSpec",
    "SyntheticSignals",
    "paper_shaped",
    "resonance_noise",
    "resonator_half_power_band_hz",
    "resonator_sos",
    "shaped_noise",
    "sine",
]

STANDARD_GRAVITY = 9.80665


def sine(
    fs_hz: float,
    duration_s: float,
    frequency_hz: float,
    amplitude: float = 1.0,
    phase_rad: float = 0.0,
) -> FloatArray:
    """``amplitude sin(2π f t + phase)`` sampled at ``fs_hz`` for ``duration_s``: ``(n,)``."""
    t = np.arange(round(fs_hz * duration_s)) / fs_hz
    return amplitude * np.sin(2 * np.pi * frequency_hz * t + phase_rad)


def resonator_sos(fs_hz: float, f0_hz: float, zeta: float) -> FloatArray:
    """Second-order section of the matched-pole resonator, unit gain at DC: ``(1, 6)``."""
    t = 1.0 / fs_hz
    w0 = 2 * np.pi * f0_hz
    r = math.exp(-zeta * w0 * t)
    theta = w0 * math.sqrt(1 - zeta**2) * t
    a1, a2 = -2 * r * math.cos(theta), r * r
    gain = 1 + a1 + a2  # unit DC gain, like 1/(s² + 2ζω0 s + ω0²) scaled by ω0²
    return np.array([[gain, 0.0, 0.0, 1.0, a1, a2]], dtype=np.float64)


def resonator_half_power_band_hz(
    fs_hz: float, f0_hz: float, zeta: float
) -> tuple[float, float, float]:
    """``(f1, f_peak, f2)`` of the resonator's power response, from its transfer function."""
    sos = resonator_sos(fs_hz, f0_hz, zeta)
    f = np.linspace(max(0.0, f0_hz * (1 - 8 * zeta) - 0.5), f0_hz * (1 + 8 * zeta) + 0.5, 200_001)
    _, h = signal.sosfreqz(sos, worN=f, fs=fs_hz)
    p = np.abs(h) ** 2
    k = int(np.argmax(p))
    above = np.flatnonzero(p >= p[k] / 2)
    return float(f[above[0]]), float(f[k]), float(f[above[-1]])


def resonance_noise(
    n: int, fs_hz: float, f0_hz: float, zeta: float, rng: np.random.Generator, *, std: float = 1.0
) -> FloatArray:
    """White noise through the resonator, scaled to standard deviation ``std``: ``(n,)``.

    The first ``10 / (ζ ω0)`` seconds of the filter's transient are generated and dropped.
    """
    warm = int(10 * fs_hz / (zeta * 2 * np.pi * f0_hz)) + 1
    w = rng.standard_normal(n + warm)
    y = signal.sosfilt(resonator_sos(fs_hz, f0_hz, zeta), w)[warm:]
    return np.asarray(std * y / y.std(), dtype=np.float64)


def _resonance_with_band(f1_hz: float, f2_hz: float) -> tuple[float, float]:
    """Natural frequency and damping of the second-order resonance whose power response has its
    half-power points at ``f1_hz`` and ``f2_hz``.

    For ``1 / ((f0² − f²)² + (2ζ f0 f)²)`` the half-power points satisfy
    ``f² = f0² (1 − 2ζ² ∓ 2ζ sqrt(1 − ζ²))``, so
    ``(f2² − f1²) / (f2² + f1²) = 2ζ sqrt(1−ζ²) / (1 − 2ζ²)``.
    """
    from scipy.optimize import brentq

    ratio = (f2_hz**2 - f1_hz**2) / (f2_hz**2 + f1_hz**2)
    zeta = float(
        brentq(lambda z: 2 * z * math.sqrt(1 - z * z) / (1 - 2 * z * z) - ratio, 1e-6, 0.4)
    )
    f0 = math.sqrt((f1_hz**2 + f2_hz**2) / (2 * (1 - 2 * zeta**2)))
    return f0, zeta


def _resonance_power(f: FloatArray, f0_hz: float, zeta: float) -> FloatArray:
    """Power response of a second-order resonance, ``1 / ((f0² − f²)² + (2ζ f0 f)²)``."""
    return np.asarray(
        1.0 / ((f0_hz**2 - f**2) ** 2 + (2 * zeta * f0_hz * f) ** 2), dtype=np.float64
    )


def shaped_noise(
    n: int, fs_hz: float, power: Callable[[FloatArray], FloatArray], phase_rad: FloatArray
) -> FloatArray:
    """A random-phase multisine of unit variance whose periodogram over ``n`` samples is exactly
    proportional to ``power(f)``: ``(n,)``.

    Unlike filtered white noise, its spectrum has no chi-square scatter over the whole record,
    so a short synthetic recording still has the peak and band it was generated with; Welch
    segments keep a small scatter from the phases. ``phase_rad`` is ``(n // 2 + 1,)``.
    """
    f = np.fft.rfftfreq(n, 1.0 / fs_hz)
    amp = np.sqrt(power(np.asarray(f, dtype=np.float64)))
    amp[0] = 0.0
    y = np.fft.irfft(amp * np.exp(1j * phase_rad[: f.size]), n)
    return np.asarray(y / y.std(), dtype=np.float64)


@dataclass(frozen=True, slots=True)
class ChannelSpec:
    name: str
    unit: str
    kind: str


@dataclass(frozen=True, slots=True)
class SyntheticSignals:
    """Generated samples (SI units) with the channel list and the truth used to generate them."""

    samples: FloatArray
    fs_hz: float
    channels: tuple[ChannelSpec, ...]
    truth: dict[str, Any] = field(default_factory=dict)


PAPER_EMG_DAMPING_READ = (0.028, 0.017)
"""The half-power damping ratios Gebai et al. read off the ECR PSD at 6.6 and 13.2 Hz (section 2:
50 Hz, a 256-point Hamming window): as read, window included."""
PAPER_PROCESSING_FS_HZ = 50.0


def paper_true_damping(
    fundamental_hz: float = 6.6, harmonic_hz: float = 13.2
) -> tuple[float, float]:
    """The true damping ratios that read as the paper's 2.8% and 1.7% through its processing."""
    from tremorlab.signals.damping import correct_damping_ratio  # (it imports this package)

    out = []
    for read, f_hz in zip(PAPER_EMG_DAMPING_READ, (fundamental_hz, harmonic_hz), strict=True):
        true = correct_damping_ratio(read, f_hz, PAPER_PROCESSING_FS_HZ)
        if true is None:
            raise ValueError(f"{read:.1%} at {f_hz:g} Hz is below the paper's window's own width")
        out.append(true)
    return out[0], out[1]


def paper_shaped(
    *,
    seed: int = 0,
    fs_hz: float = 5000.0,
    duration_s: float = 60.0,
    fundamental_hz: float = 6.6,
    harmonic_hz: float = 13.2,
    emg_damping: tuple[float, float] | None = None,
    acc_band_hz: tuple[float, float] = (6.2, 7.0),
    acc_rms_m_per_s2: float = 0.6,
    emg_rms_mv: float = 0.15,
) -> SyntheticSignals:
    """A recording shaped like Gebai et al.'s data set.

    Index-finger acceleration on three axes (``acc_x`` weaker than ``acc_y`` and ``acc_z``, gravity
    on ``acc_y``, a slow voluntary drift and sensor noise) and raw surface EMG of ECR and FCR at
    5 kHz for 60 s. The tremor is a random-phase multisine (:func:`shaped_noise`) shaped by a
    second-order resonance at ``fundamental_hz``: damped ``emg_damping[0]`` for the EMG drive
    and with a half-power band of ``acc_band_hz`` for the acceleration (the paper gives the EMG's
    damping and the acceleration's band), with the same phases for both. A second multisine
    shaped at ``harmonic_hz`` (damping ``emg_damping[1]``) adds the harmonic to all.
    The EMG is a 20-450 Hz carrier whose amplitude the drive modulates (FCR in antiphase), so its
    tremor shows after rectification, as in a real recording; motion and EMG are coherent at the
    peaks because they share the drive.

    ``emg_damping`` defaults to the true damping ratios behind the paper's published 2.8% (6.6
    Hz) and 1.7% (13.2 Hz): those were read off its PSD (50 Hz, 256-point Hamming), whose window
    widens every half-power band, so a resonance that reads 2.8% there is damped 1.25%
    (:func:`~tremorlab.signals.damping.correct_damping_ratio`). Processed as the paper, this
    recording reads the paper's figures (``damping_ratio``); corrected, the truth.

    ``truth`` holds the frequencies, the acceleration's half-power band and peak as generated
    (from the resonance's exact power response), and the damping ratios.
    """
    if emg_damping is None:
        emg_damping = paper_true_damping(fundamental_hz, harmonic_hz)
    rng = np.random.default_rng(seed)
    n = round(fs_hz * duration_s)
    f0_acc, zeta_acc = _resonance_with_band(*acc_band_hz)
    # Random-phase multisines: one set of phases for the fundamental (shared by motion and EMG,
    # hence their coherence), another for the harmonic.
    phase1 = rng.uniform(0, 2 * np.pi, n // 2 + 1)
    phase2 = rng.uniform(0, 2 * np.pi, n // 2 + 1)

    def through(phase: FloatArray, f0: float, z: float) -> FloatArray:
        return shaped_noise(n, fs_hz, lambda f: _resonance_power(f, f0, z), phase)

    acc_tremor = through(phase1, f0_acc, zeta_acc) + 0.35 * through(
        phase2, harmonic_hz, emg_damping[1]
    )
    emg_drive = through(phase1, fundamental_hz, emg_damping[0]) + 0.35 * through(
        phase2, harmonic_hz, emg_damping[1]
    )
    acc_tremor *= acc_rms_m_per_s2 / acc_tremor.std()
    t = np.arange(n) / fs_hz
    axes_gain = np.array([0.35, 1.0, 0.8])
    voluntary = 0.15 * np.sin(2 * np.pi * 0.2 * t + rng.uniform(0, 2 * np.pi))
    acc = acc_tremor[:, None] * axes_gain[None, :]
    acc += voluntary[:, None] * np.array([0.5, 0.2, 1.0])[None, :]
    acc[:, 1] += STANDARD_GRAVITY
    acc += 0.02 * rng.standard_normal((n, 3))

    carrier_sos = signal.butter(
        4, (20.0, min(450.0, 0.45 * fs_hz)), btype="bandpass", fs=fs_hz, output="sos"
    )
    modulation = 0.3 * emg_drive / emg_drive.std()
    emg = np.empty((n, 2))
    for j, sign in enumerate((1.0, -1.0)):
        carrier = signal.sosfilt(carrier_sos, rng.standard_normal(n))
        carrier /= carrier.std()
        emg[:, j] = carrier * np.clip(1.0 + sign * modulation, 0.0, None)
    emg *= emg_rms_mv * 1e-3  # V
    emg += 2e-6 * rng.standard_normal((n, 2))

    grid = np.linspace(5.0, 8.5, 350_001)
    shape = _resonance_power(grid, f0_acc, zeta_acc)
    above = grid[shape >= shape.max() / 2]
    f1, fp, f2 = float(above[0]), float(grid[np.argmax(shape)]), float(above[-1])
    channels = (
        ChannelSpec("acc_x", "g", "acc"),
        ChannelSpec("acc_y", "g", "acc"),
        ChannelSpec("acc_z", "g", "acc"),
        ChannelSpec("emg_ecr", "mV", "emg"),
        ChannelSpec("emg_fcr", "mV", "emg"),
    )
    truth: dict[str, Any] = {
        "fundamental_hz": fundamental_hz,
        "harmonic_hz": harmonic_hz,
        "acc_half_power_band_hz": (f1, f2),
        "acc_peak_hz": fp,
        "acc_damping_ratio": zeta_acc,
        "emg_damping_ratios": emg_damping,
        "acc_axes_gain": axes_gain.tolist(),
        "seed": seed,
    }
    return SyntheticSignals(np.column_stack([acc, emg]), fs_hz, channels, truth)
