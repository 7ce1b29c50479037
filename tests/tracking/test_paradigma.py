"""The trackers on the real ParaDigMa wrist gyroscope, against the Welch peak of ParaDigMa's
tremor windows."""

from typing import Any

import numpy as np
import pytest

from tremorlab.cli.track import tracked_signal
from tremorlab.recordings import Recording
from tremorlab.tracking import TRACKERS, EKFTracker, make_tracker
from tremorlab.tracking.evaluation import WindowAgreement, window_agreement

WINDOW_S = 4.0


@pytest.fixture(scope="module")
def gyro(paradigma: Recording, paradigma_windows: list[dict[str, Any]]) -> np.ndarray:
    """The gyroscope's principal axis (rad/s), up to the end of the last tremor window."""
    name, signal = tracked_signal(paradigma, None)
    assert name == "gyro_principal"
    starts = [w["start_s"] for w in paradigma_windows if w["tremor"]]
    assert len(starts) == 15
    return signal[: round((max(starts) + WINDOW_S) * paradigma.fs_hz)]


@pytest.fixture(scope="module")
def starts(paradigma_windows: list[dict[str, Any]]) -> list[float]:
    return [w["start_s"] for w in paradigma_windows if w["tremor"]]


def agreement(
    name: str, gyro: np.ndarray, fs_hz: float, starts: list[float], **options: Any
) -> WindowAgreement:
    est = make_tracker(name, fs_hz, **options).run(gyro)
    return window_agreement(est.frequency_hz, gyro, fs_hz, starts, window_s=WINDOW_S)


@pytest.fixture(scope="module")
def ekf(gyro: np.ndarray, paradigma: Recording, starts: list[float]) -> WindowAgreement:
    return agreement(EKFTracker.name, gyro, paradigma.fs_hz, starts)


def test_ekf_frequency_in_paradigma_tremor_windows(ekf: WindowAgreement) -> None:
    assert np.isfinite(ekf.reference_hz).all()
    # measured: 12 of 15 within 0.5 Hz, median error 0.27 Hz. The three misses
    # (docs/tracking.md): at 172 s the Welch peak (6.9 Hz) is 0.9 dB above a lobe at 3.7 Hz,
    # ParaDigMa's own freq_peak is 3.5 Hz, and the spectrum at the EKF's 5.3 Hz is 2 dB below
    # the peak; at 312 s the zero-padded spectrum's top is at 6.6 Hz, not at the reference's
    # 5.0 Hz, and is 0.7 dB higher at the EKF's 6.9 Hz than there; at 316 s the 4.3 Hz peak is
    # largely a movement inside the window (316.1-316.7 s, which the EKF gives back to the
    # voluntary model), after which 4.4 and 6.1 Hz (the EKF's) lie 3 dB apart. The movement at
    # 278.1-278.5 s no longer holds the filter near 3 Hz for the 280 s window (5.80 Hz against
    # 6.09; 2.79 without movement rejection)
    assert ekf.agree >= 12, ekf.error_hz
    missed = ekf.start_s[ekf.error_hz > ekf.tolerance_hz]
    assert set(missed.tolist()) <= {172.0, 312.0, 316.0}, missed
    assert ekf.median_error_hz < 0.30


def test_ekf_agreement_does_not_depend_on_when_the_tracker_started(
    ekf: WindowAgreement, gyro: np.ndarray, paradigma: Recording, starts: list[float]
) -> None:
    # the same windows, the tracker switched on 0, 2.5, 5 or 7.5 s into the recording: the
    # lock checks act only on a dominant peak, so the course through the weak, broad tremor of
    # these windows is the same (before they did, these counts were 10, 10, 9, 9; with the
    # same checks and no movement rejection, 13 each)
    fs = paradigma.fs_hz
    counts = [ekf.agree]  # switched on at 0 s: the module's run
    for offset_s in (2.5, 5.0, 7.5):
        k = round(offset_s * fs)
        f = EKFTracker(fs, engine="fast").run(gyro[k:]).frequency_hz
        f = np.concatenate([np.full(k, np.nan), f])
        counts.append(window_agreement(f, gyro, fs, starts, window_s=WINDOW_S).agree)
    assert counts == [12, 12, 12, 12]


def test_ekf_agrees_with_the_reference_more_often_than_every_baseline(
    ekf: WindowAgreement, gyro: np.ndarray, paradigma: Recording, starts: list[float]
) -> None:
    # measured: EKF 12 of 15 (median error 0.27 Hz); WFLC 7 (0.58), BMFLC 8 (0.49),
    # KF-BMFLC 9 (0.45), all with their defaults
    baselines = [name for name in TRACKERS if name != EKFTracker.name]
    assert len(baselines) == 3
    for name in baselines:
        base = agreement(name, gyro, paradigma.fs_hz, starts)
        assert ekf.agree > base.agree, (name, base.agree)
        assert ekf.median_error_hz < base.median_error_hz, (name, base.median_error_hz)
