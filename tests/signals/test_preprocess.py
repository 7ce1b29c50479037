import numpy as np
import pytest
from scipy import signal

from tremorlab.errors import AnalysisError
from tremorlab.signals import downsample, emg_envelope, highpass, resample_factors, welch_psd
from tremorlab.signals.synthetic import sine


@pytest.mark.parametrize(
    ("fs", "target", "expected"),
    [
        (5000, 50, (1, 100)),
        (1000, 50, (1, 20)),
        (100, 50, (1, 2)),
        (128, 50, (2, 5)),
        (50, 50, (1, 1)),
        (40, 50, (1, 1)),
        (250, 50, (1, 5)),
        (120, 50, (5, 12)),
    ],
)
def test_resample_factors(fs: float, target: float, expected: tuple[int, int]) -> None:
    assert resample_factors(fs, target) == expected


def test_downsampling_keeps_the_tremor_and_removes_aliases() -> None:
    fs = 5000.0
    y, fs_out = downsample(sine(fs, 20.0, 6.6, 1.0), fs, 50.0)
    assert fs_out == 50.0
    assert y[100:-100].var() == pytest.approx(0.5, rel=0.01)  # tremor amplitude kept
    # 55 Hz would alias onto 5 Hz at 50 Hz: the anti-aliasing filter removes it (< -60 dB)
    alias, _ = downsample(sine(fs, 20.0, 55.0, 1.0), fs, 50.0)
    assert 10 * np.log10(alias[100:-100].var() / 0.5) < -60


def test_highpass_is_zero_phase_and_removes_drift() -> None:
    fs = 50.0
    t = np.arange(int(fs * 60)) / fs
    tremor = np.sin(2 * np.pi * 6.0 * t)
    y = highpass(tremor + 3.0 + 0.5 * t / 60, fs, 1.5)
    core = slice(200, -200)
    np.testing.assert_allclose(y[core], tremor[core], atol=0.01)  # no phase shift, no offset
    # -6 dB at the cut-off (forward-backward Butterworth)
    _w, h = signal.sosfreqz(signal.butter(4, 1.5, "highpass", fs=fs, output="sos"), [1.5], fs=fs)
    assert abs(h[0]) ** 2 == pytest.approx(0.5, rel=1e-6)


def test_highpass_refuses_cutoff_above_nyquist() -> None:
    with pytest.raises(AnalysisError, match="above the Nyquist frequency"):
        highpass(np.zeros(100), 2.0, 1.5)


def test_emg_envelope_reveals_the_modulation() -> None:
    fs = 2000.0
    rng = np.random.default_rng(1)
    n = int(fs * 30)
    carrier = signal.sosfilt(
        signal.butter(4, (30, 300), "bandpass", fs=fs, output="sos"), rng.standard_normal(n)
    )
    t = np.arange(n) / fs
    x = carrier * (1 + 0.5 * np.sin(2 * np.pi * 5.0 * t))
    env, fs_out = downsample(emg_envelope(x, fs), fs, 50.0)
    spec = welch_psd(env - env.mean(), fs_out)
    k = int(np.argmax(spec.psd[(spec.frequency_hz > 2), 0]))
    assert spec.frequency_hz[spec.frequency_hz > 2][k] == pytest.approx(5.0, abs=0.2)


@pytest.mark.parametrize("fs", [100.0, 128.0, 1000.0])
def test_downsampling_a_constant_gives_the_constant_no_ringing_at_the_ends(fs: float) -> None:
    """Gravity (1 g on an accelerometer axis) is a constant: before, the resampler's zero
    padding turned it into a step at both ends, whose ringing reached the tremor band."""
    y, _ = downsample(np.full((int(fs * 10), 2), [9.81, -3.0]), fs, 50.0)
    # (at 128 -> 51.2 Hz the two polyphase branches pass DC with gains 1e-4 apart: a pattern at
    # the new Nyquist frequency, outside the tremor band; the ends ringed by 50 % before)
    np.testing.assert_allclose(y, np.broadcast_to([9.81, -3.0], y.shape), rtol=1e-4)


@pytest.mark.parametrize("fs", [100.0, 128.0, 1000.0])
def test_gravity_adds_no_tremor_band_power_after_downsampling(fs: float) -> None:
    """A 1 mg, 5 Hz tremor on the gravity axis: the same band power as without gravity (it was
    33 % more at 100 Hz, 20 s, a reviewer's case)."""
    tremor = 1e-3 * 9.81 * sine(fs, 20.0, 5.0, 1.0)

    def band_power(x: np.ndarray) -> float:
        y, fs_out = downsample(x, fs, 50.0)
        spec = welch_psd(highpass(y, fs_out, 1.0), fs_out)
        band = (spec.frequency_hz >= 3) & (spec.frequency_hz <= 12)
        return float(np.trapezoid(spec.psd[band, 0], spec.frequency_hz[band]))

    alone, with_gravity = band_power(tremor[:, None]), band_power(tremor[:, None] + 9.81)
    assert with_gravity == pytest.approx(alone, rel=0.01)
