"""Matplotlib figures of a report (PSD with peak and half-power band, frequency over time,
coherence). Built from the report's JSON only, so a stored report can be re-rendered."""

from contextlib import AbstractContextManager
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.figure import Figure

__all__ = ["coherence_figure", "frequency_figure", "plain_text", "psd_figure"]


def plain_text() -> AbstractContextManager[None]:
    """Around the making of a rendering's figures: channel and file names are text, not
    mathtext (matplotlib parses what stands between two '$': ``acc$^$`` failed to render)."""
    return plt.rc_context({"text.parse_math": False})


_COLORS = ("#1f5fa8", "#c2410c", "#15803d", "#7c3aed", "#b91c1c", "#0f766e", "#a16207")


def psd_figure(report: dict[str, Any], names: list[str], title: str) -> Figure:
    """PSDs of ``names`` on a log scale, each peak marked and its half-power band shaded."""
    spectra = report["spectra"]
    f = spectra["frequency_hz"]
    metrics = {m["name"]: m for m in report["channels"] + report.get("principal_axes", [])}
    fig, ax = plt.subplots(figsize=(8.0, 3.4), layout="constrained")
    for j, name in enumerate(names):
        psd = spectra["psd"].get(name)
        if psd is None:
            continue
        color = _COLORS[j % len(_COLORS)]
        ax.semilogy(f, [v if v and v > 0 else None for v in psd], color=color, lw=1.4, label=name)
        m = metrics.get(name, {})
        f0 = m.get("peak_frequency_hz")
        f1, f2 = m.get("half_power_band_hz", [None, None])
        if f1 is not None and f2 is not None:
            ax.axvspan(f1, f2, color=color, alpha=0.12, lw=0)
        if f0 is not None:
            k = min(range(len(f)), key=lambda i: abs(f[i] - f0))
            ax.plot([f0], [psd[k]], marker="v", color=color, ms=7)
    ax.set_xlabel("Frequency (Hz)")
    unit = spectra["psd_unit"].get(names[0], "") if names else ""
    ax.set_ylabel(f"PSD {unit}")
    ax.set_title(title, loc="left", fontsize=11)
    band = report["analysis"]["tremor_band_hz"]
    ax.axvline(band[0], color="0.6", lw=0.8, ls=":")
    ax.axvline(band[1], color="0.6", lw=0.8, ls=":")
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=8, loc="upper right")
    return fig


def frequency_figure(report: dict[str, Any]) -> Figure:
    """Peak frequency per window; windows with tremor filled, others hollow."""
    tf = report["frequency_over_time"]
    fig, ax = plt.subplots(figsize=(8.0, 2.8), layout="constrained")
    t, fr, trem = tf["times_s"], tf["frequency_hz"], tf["tremor"]
    on = [(a, b) for a, b, c in zip(t, fr, trem, strict=True) if c and b is not None]
    off = [(a, b) for a, b, c in zip(t, fr, trem, strict=True) if not c and b is not None]
    if off:
        ax.plot(*zip(*off, strict=True), "o", mfc="none", color="0.55", ms=4, label="no tremor")
    if on:
        ax.plot(*zip(*on, strict=True), "o", color=_COLORS[0], ms=4, label="tremor")
    ax.set_xlabel("Time (s)")
    ax.set_ylabel("Peak frequency (Hz)")
    ax.set_ylim(*report["analysis"]["tremor_band_hz"])
    ax.set_title(
        f"Frequency over time ({tf['window_s']:.1f} s windows; tremor: peak ≥ "
        f"{tf['snr_threshold_db']:g} dB over the band, ≥ {tf['prominence_threshold_db']:g} dB "
        "over its flanks)",
        loc="left",
        fontsize=11,
    )
    ax.grid(True, alpha=0.25)
    if ax.get_legend_handles_labels()[0]:  # nothing to name when no window held tremor
        ax.legend(fontsize=8, loc="upper right")
    return fig


def coherence_figure(report: dict[str, Any]) -> Figure | None:
    """EMG–motion coherence spectra (principal axes only, when there are any)."""
    spectra = report.get("spectra", {})
    coh = spectra.get("coherence", {})
    if not coh:
        return None
    keys = [k for k in coh if k.endswith("_principal")] or list(coh)
    f = spectra["coherence_frequency_hz"]
    fig, ax = plt.subplots(figsize=(8.0, 2.8), layout="constrained")
    for j, key in enumerate(keys):
        ax.plot(f, coh[key], color=_COLORS[j % len(_COLORS)], lw=1.3, label=key.replace("|", " – "))
    ax.set_ylim(0, 1)
    ax.set_xlabel("Frequency (Hz)")
    ax.set_ylabel("Coherence")
    ax.set_title("Magnitude-squared coherence, EMG with motion", loc="left", fontsize=11)
    ax.grid(True, alpha=0.25)
    ax.legend(fontsize=8, loc="upper right")
    return fig


def report_figures(report: dict[str, Any]) -> list[tuple[str, Figure]]:
    """Every figure of a report, titled, in reading order."""
    if "spectra" not in report:
        return [("Frequency over time", frequency_figure(report))]
    groups: dict[str, list[str]] = {}
    for m in report["channels"]:
        groups.setdefault(m["kind"], []).append(m["name"])
    for a in report.get("principal_axes", []):
        groups.setdefault(a["sensor"], []).append(a["name"])
    titles = {
        "acc": "Acceleration",
        "gyro": "Angular rate",
        "emg": "EMG (envelope)",
        "angle": "Angle",
        "other": "Other channels",
    }
    figures = [
        (titles[k], psd_figure(report, names, f"{titles[k]}: power spectral density"))
        for k, names in groups.items()
    ]
    figures.append(("Frequency over time", frequency_figure(report)))
    coh = coherence_figure(report)
    if coh is not None:
        figures.append(("Coherence", coh))
    return figures
