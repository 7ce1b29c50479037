"""Synthetic tracking scenarios with known answers, for the tests and ``bench/tracking.py``.

Each scenario returns the measured signal and its truth: the tremor component ``s_t``, the
voluntary component ``s_v``, the instantaneous fundamental (NaN where there is no tremor) and the
true tremor power ``P = Σ_h A_h² / 4`` (SCIENCE.md section 1, Bó & Poignet eq. 3; ``A_h`` is the
amplitude of harmonic h, so ``A_h² = a_h² + b_h²`` whatever the phase convention).

The tremor is ``s_t = Σ_h A_h sin(h φ(t) + θ_h)`` with ``φ(t) = 2π ∫ f(τ) dτ`` integrated exactly
(cumulative trapezoid of the sampled frequency), so a chirp or a drift has the phase it claims.
Signals are unit-free (think rad/s of a gyroscope): the fundamental has amplitude 1 unless said.
"""

import math
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from tremorlab.errors import AnalysisError
from tremorlab.tracking.base import FloatArray

__all__ = [
    "SCENARIOS",
    "Scenario",
    "ScenarioName",
    "jerk_signal",
    "make_scenario",
    "tremor_signal",
    "voluntary_signal",
]

ScenarioName = Literal[
    "stationary",
    "drift",
    "chirp",
    "jump",
    "bursts",
    "harmonics",
    "voluntary",
    "snr20",
    "snr10",
    "jerks",
]
SCENARIOS: tuple[ScenarioName, ...] = get_args(ScenarioName)


@dataclass(frozen=True, slots=True)
class Scenario:
    """A synthetic signal with its truth, all ``(n,)`` arrays sampled at ``fs_hz``.

    Attributes
    ----------
    name : str
    measured : (n,) array
        ``s_t + s_v + noise``, signal unit.
    s_t, s_v : (n,) arrays
        True tremor and voluntary components, signal unit.
    frequency_hz : (n,) array, Hz
        True fundamental; NaN where the tremor is off.
    tremor_power : (n,) array, signal unit²
        True ``P = Σ_h A_h² / 4`` (0 where the tremor is off).
    fs_hz : float, Hz
    events_s : tuple of float, s
        Times after which a tracker must (re)converge: the start, a frequency jump, a burst onset.
    description : str
    """

    name: str
    measured: FloatArray
    s_t: FloatArray
    s_v: FloatArray
    frequency_hz: FloatArray
    tremor_power: FloatArray
    fs_hz: float
    events_s: tuple[float, ...]
    description: str

    @property
    def n_samples(self) -> int:
        return int(self.measured.shape[0])

    def time_s(self) -> FloatArray:
        return np.arange(self.n_samples, dtype=np.float64) / self.fs_hz


def tremor_signal(
    frequency_hz: FloatArray,
    fs_hz: float,
    amplitudes: tuple[float, ...] = (1.0,),
    phases_rad: tuple[float, ...] | None = None,
) -> FloatArray:
    """``Σ_h A_h sin(h φ + θ_h)`` with ``φ = 2π ∫ f dt`` (trapezoid), ``(n,)``.

    ``frequency_hz`` is ``(n,)``, Hz; ``amplitudes`` are ``A_1 ... A_H`` (signal unit).
    """
    f = np.asarray(frequency_hz, dtype=np.float64)
    phi = np.zeros_like(f)
    phi[1:] = np.cumsum(0.5 * (f[1:] + f[:-1])) * (2 * np.pi / fs_hz)
    theta = phases_rad if phases_rad is not None else tuple(0.0 for _ in amplitudes)
    out = np.zeros_like(f)
    for h, (amp, th) in enumerate(zip(amplitudes, theta, strict=True), start=1):
        out += amp * np.sin(h * phi + th)
    return out


def voluntary_signal(
    n: int,
    fs_hz: float,
    rng: np.random.Generator,
    *,
    frequencies_hz: tuple[float, ...] = (0.2, 0.45, 0.7, 1.0),
    rms: float = 3.0,
) -> FloatArray:
    """A slow voluntary movement: sines at ``frequencies_hz`` with random phases and amplitudes
    falling as 1/f (reaching is smooth), scaled to ``rms`` (signal unit), ``(n,)``."""
    t = np.arange(n) / fs_hz
    out = np.zeros(n)
    for f in frequencies_hz:
        out += (1.0 / f) * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    return np.asarray(out * (rms / out.std()), dtype=np.float64)


def jerk_signal(
    n: int,
    fs_hz: float,
    *,
    starts_s: tuple[float, ...] = (5.0, 15.0, 25.0),
    frequency_hz: float = 2.5,
    amplitude: float = 20.0,
) -> FloatArray:
    """Brief movements (a jerk of the arm): at each of ``starts_s``, one cycle of a sine at
    ``frequency_hz`` (0.4 s at 2.5 Hz, inside the tremor band's bottom) of ``amplitude`` (signal
    unit; 20 times a unit tremor), swinging down first; zero elsewhere, ``(n,)``."""
    t = np.arange(n) / fs_hz
    out = np.zeros(n)
    for start in starts_s:
        on = (t >= start) & (t < start + 1.0 / frequency_hz)
        out[on] = -amplitude * np.sin(2 * np.pi * frequency_hz * (t[on] - start))
    return out


def _noise_std(tremor: FloatArray, snr_db: float) -> float:
    """Noise standard deviation for ``snr_db`` relative to the tremor's RMS (where it is on)."""
    on = tremor[np.abs(tremor) > 0]
    rms = float(np.sqrt(np.mean(on**2))) if on.size else 1.0
    return rms * 10 ** (-snr_db / 20)


def make_scenario(
    name: ScenarioName,
    *,
    fs_hz: float = 100.0,
    duration_s: float = 30.0,
    seed: int = 0,
    snr_db: float = 30.0,
) -> Scenario:
    """One of :data:`SCENARIOS`; ``seed`` fixes the noise and the random phases.

    - ``stationary``: 5 Hz, amplitude 1, SNR ``snr_db`` (default 30 dB).
    - ``drift``: 5 -> 7 Hz linearly over the duration.
    - ``chirp``: 4 -> 8 Hz in 30 s (then 8 Hz if longer).
    - ``jump``: 5 Hz, then 7.5 Hz from half the duration.
    - ``bursts``: 6 Hz tremor on for 4 s, off for 3 s (first burst at 1 s), noise throughout.
    - ``harmonics``: 5.5 Hz with a second harmonic of amplitude 0.5.
    - ``voluntary``: 5 Hz tremor plus a 0.2-1 Hz movement of RMS 3 (4.2 times the tremor's).
    - ``snr20``, ``snr10``: ``stationary`` at 20 and 10 dB.
    - ``jerks``: 5 Hz tremor plus, every 10 s from 5 s, one cycle of a 2.5 Hz movement 20 times
      the tremor's amplitude (:func:`jerk_signal`; the voluntary component).

    Raises
    ------
    AnalysisError
        For an unknown name or a duration under 4 s.
    """
    if name not in SCENARIOS:
        raise AnalysisError(
            f"unknown tracking scenario '{name}': expected one of {', '.join(SCENARIOS)}"
        )
    if duration_s < 4:
        raise AnalysisError(f"a tracking scenario needs at least 4 s, not {duration_s:g} s")
    rng = np.random.default_rng(seed)
    n = round(fs_hz * duration_s)
    t = np.arange(n) / fs_hz
    amplitudes: tuple[float, ...] = (1.0,)
    freq = np.full(n, 5.0)
    on = np.ones(n, dtype=bool)
    events: list[float] = [0.0]
    s_v = np.zeros(n)
    envelope = np.ones(n)
    description = "5 Hz tremor"
    if name == "drift":
        freq = 5.0 + 2.0 * t / duration_s
        description = "5 -> 7 Hz linear drift"
    elif name == "chirp":
        freq = 4.0 + 4.0 * np.minimum(t, 30.0) / 30.0
        description = "4 -> 8 Hz chirp in 30 s"
    elif name == "jump":
        t_jump = 0.5 * duration_s
        freq = np.where(t < t_jump, 5.0, 7.5)
        events.append(t_jump)
        description = f"5 Hz, jump to 7.5 Hz at {t_jump:g} s"
    elif name == "bursts":
        freq = np.full(n, 6.0)
        on = ((t - 1.0) % 7.0 < 4.0) & (t >= 1.0)
        events = [float(s) for s in np.arange(1.0, duration_s, 7.0)]
        description = "6 Hz bursts, 4 s on / 3 s off"
    elif name == "harmonics":
        freq = np.full(n, 5.5)
        amplitudes = (1.0, 0.5)
        description = "5.5 Hz with a second harmonic of half its amplitude"
    elif name == "voluntary":
        s_v = voluntary_signal(n, fs_hz, rng)
        description = "5 Hz tremor + 0.2-1 Hz voluntary movement, RMS 4.2x the tremor's"
    elif name == "jerks":
        s_v = jerk_signal(
            n, fs_hz, starts_s=tuple(float(v) for v in np.arange(5.0, duration_s, 10.0))
        )
        description = "5 Hz tremor + a 0.4 s, 2.5 Hz jerk 20x the tremor every 10 s"
    elif name == "snr20":
        snr_db = 20.0
        description = "5 Hz tremor at 20 dB SNR"
    elif name == "snr10":
        snr_db = 10.0
        description = "5 Hz tremor at 10 dB SNR"
    phases = tuple(float(v) for v in rng.uniform(0, 2 * np.pi, len(amplitudes)))
    s_t = tremor_signal(freq, fs_hz, amplitudes, phases)
    if name == "bursts":
        # smooth 0.2 s raised-cosine edges so a burst has no step
        ramp = np.clip(np.minimum((t - 1.0) % 7.0, 4.0 - (t - 1.0) % 7.0) / 0.2, 0.0, 1.0)
        envelope = np.where(on, 0.5 - 0.5 * np.cos(np.pi * ramp), 0.0)
        s_t *= envelope
        on = envelope > 0
    noise = _noise_std(s_t, snr_db) * rng.standard_normal(n)
    if name not in ("snr20", "snr10"):
        description += f", {snr_db:g} dB SNR"
    power = math.fsum(a * a for a in amplitudes) / 4
    return Scenario(
        name=name,
        measured=np.asarray(s_t + s_v + noise, dtype=np.float64),
        s_t=np.asarray(s_t, dtype=np.float64),
        s_v=np.asarray(s_v, dtype=np.float64),
        frequency_hz=np.where(on, freq, np.nan),
        tremor_power=np.where(on, power * envelope**2, 0.0),
        fs_hz=float(fs_hz),
        events_s=tuple(events),
        description=description,
    )
