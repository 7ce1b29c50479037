"""Parameters of a spectral tremor report, with Gebai et al.'s defaults."""

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

from scipy.signal import get_window

from tremorlab.errors import AnalysisError

__all__ = ["ReportParams"]


@dataclass(frozen=True, slots=True)
class ReportParams:
    """What a report computes and how. All frequencies in Hz, times in s.

    Defaults follow Gebai et al. (section 2): downsample to 50 Hz, zero-phase high-pass at
    1.5 Hz, Welch PSD with a 256-point Hamming window and 80% overlap, analysis band 2-20 Hz,
    tremor band 3-12 Hz.
    """

    target_fs_hz: float = 50.0
    highpass_hz: float = 1.5
    highpass_order: int = 4
    window: str = "hamming"
    nperseg: int = 256
    overlap: float = 0.8
    analysis_band_hz: tuple[float, float] = (2.0, 20.0)
    tremor_band_hz: tuple[float, float] = (3.0, 12.0)
    n_harmonics: int = 4
    harmonic_snr_db: float = 6.0
    emg_envelope: bool = True
    emg_band_hz: tuple[float, float] = (20.0, 450.0)
    tf_overlap: float = 0.5
    tremor_snr_db: float = 13.0
    tremor_prominence_db: float = 6.0
    start_s: float | None = None
    end_s: float | None = None
    channels: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        for f in fields(self):  # NaN passes every comparison below; inf breaks the slicing
            value = getattr(self, f.name)
            numbers = value if f.name.endswith("_band_hz") else (value,)
            if any(isinstance(v, float) and not math.isfinite(v) for v in numbers):
                shown = list(value) if isinstance(value, tuple) else value
                raise AnalysisError(f"the report parameter {f.name} must be finite, not {shown}")
        lo, hi = self.analysis_band_hz
        tlo, thi = self.tremor_band_hz
        if not 0 <= lo < hi:
            raise AnalysisError(f"the analysis band {lo}-{hi} Hz must have 0 <= low < high")
        if not 0 < tlo < thi:
            raise AnalysisError(f"the tremor band {tlo}-{thi} Hz must have 0 < low < high")
        if not 0 <= self.overlap < 1 or not 0 <= self.tf_overlap < 1:
            raise AnalysisError("window overlaps must be in [0, 1)")
        if self.nperseg < 16:
            raise AnalysisError(f"the analysis window needs at least 16 points, not {self.nperseg}")
        if self.target_fs_hz <= 2 * thi:
            raise AnalysisError(
                f"the target rate {self.target_fs_hz:g} Hz must be above twice the tremor band's "
                f"upper edge ({2 * thi:g} Hz)"
            )
        if self.highpass_hz < 0 or self.highpass_hz >= tlo:
            raise AnalysisError(
                f"the high-pass cut-off {self.highpass_hz:g} Hz must be below the tremor band "
                f"({tlo:g} Hz)"
            )
        for name in ("start_s", "end_s"):  # seconds from the recording's start
            value = getattr(self, name)
            if value is not None and value < 0:
                raise AnalysisError(
                    f"the report parameter {name} counts seconds from the recording's start: "
                    f"it cannot be negative ({value:g})"
                )
        if self.start_s is not None and self.end_s is not None and self.end_s <= self.start_s:
            raise AnalysisError("the time span must end after it starts")
        if not 0 < self.emg_band_hz[0] < self.emg_band_hz[1]:
            raise AnalysisError(
                f"the EMG band {self.emg_band_hz[0]}-{self.emg_band_hz[1]} Hz must have "
                "0 < low < high"
            )
        try:
            get_window(self.window, self.nperseg)
        except ValueError:
            raise AnalysisError(
                f"'{self.window}' is not a window scipy.signal knows: use hamming, hann, "
                "blackman, boxcar, ..."
            ) from None

    @classmethod
    def from_mapping(cls, values: dict[str, Any]) -> "ReportParams":
        """Parameters from a JSON-like mapping; unknown keys are refused by name."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise AnalysisError(
                f"unknown report parameter(s) {', '.join(unknown)}; "
                f"known: {', '.join(sorted(known))}"
            )
        clean: dict[str, Any] = {}
        for key, value in values.items():
            if value is None:
                continue
            if key.endswith("_band_hz"):
                if not isinstance(value, list | tuple) or len(value) != 2:
                    raise AnalysisError(f"{key} must be a pair [low, high] of Hz")
                value = (float(value[0]), float(value[1]))
            elif key == "channels":
                value = tuple(str(v) for v in value)
            clean[key] = value
        try:
            return cls(**clean)
        except TypeError as err:
            raise AnalysisError(f"bad report parameters: {err}") from None

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        for key, value in out.items():
            if isinstance(value, tuple):
                out[key] = list(value)
        return out
