"""Build the spectral tremor report (a JSON-safe dict) from a recording.

The pipeline (Gebai et al., section 2, with the defaults of :class:`ReportParams`):

1. optional time span and channel selection; NaN/inf samples refused;
2. raw surface EMG (rate >= 500 Hz) band-passed 20-450 Hz and rectified (its tremor is in the
   envelope); EMG at lower rates is taken as an envelope already;
3. anti-aliased downsampling to about 50 Hz, zero-phase high-pass at 1.5 Hz;
4. Welch PSD of every channel and of the principal axis of each 3-axis sensor;
5. per spectrum: dominant peak in the tremor band, harmonics, half-power band and damping (raw
   and corrected for the window), band power, RMS in band and amplitude in clinical units;
6. coherence of every EMG channel with every motion channel at the dominant frequency;
7. frequency over time on the dominant signal and the fraction of windows with tremor.

The keys are part of the public API (docs/api.md).
"""

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from tremorlab import __version__
from tremorlab.analysis import ANALYSIS_VERSION
from tremorlab.errors import AnalysisError
from tremorlab.recordings import Channel, FloatArray, Recording
from tremorlab.recordings.model import span_text
from tremorlab.reports.params import ReportParams
from tremorlab.signals import (
    angle_amplitude_deg,
    band_power,
    correct_damping_ratio,
    displacement_amplitude_cm,
    downsample,
    emg_envelope,
    expected_half_power_damping,
    find_harmonics,
    find_peak,
    frequency_over_time,
    half_power_band,
    highpass,
    principal_axis,
    welch_psd,
    window_half_power_bandwidth_hz,
)
from tremorlab.signals.coherence import coherence_at, coherence_spectrum
from tremorlab.signals.damping import lobe_half_width_bins
from tremorlab.signals.metrics import equivalent_sine_amplitude
from tremorlab.signals.peaks import prominence_db
from tremorlab.signals.spectrum import Spectrum

__all__ = ["POWER_CONVENTION", "SCHEMA_VERSION", "build_report"]

SCHEMA_VERSION = 1
RAW_EMG_MIN_FS_HZ = 500.0
POWER_CONVENTION = (
    "band_power is the one-sided Welch PSD integrated over the tremor band, i.e. the variance of "
    "the signal in that band (unit²); rms is its square root. The tracker's tremor power "
    "P = Σ(a_h² + b_h²)/4 is half of that variance."
)
_MOTION_KINDS = ("gyro", "acc", "angle")

Progress = Callable[[str], None]


def _num(x: float | None) -> float | None:
    """A JSON-safe float: NaN and inf become None."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


# The SI unit each clinical conversion assumes. A channel whose kind comes from its name while its
# unit says otherwise (acc_x[1], theta[1], an "angle" in mm) keeps its own unit.
_CLINICAL_SI_UNIT = {"acc": "m/s²", "gyro": "rad/s", "angle": "rad"}


def _amplitude(channel: Channel, power_si: float, f_hz: float | None) -> tuple[float | None, str]:
    """Clinical amplitude of a tremor with this band power at this frequency."""
    a = equivalent_sine_amplitude(power_si)
    kind = channel.kind if _CLINICAL_SI_UNIT.get(channel.kind) == channel.si_unit else None
    if kind == "acc":
        return (_num(displacement_amplitude_cm(a, f_hz)) if f_hz else None), "cm"
    if kind == "gyro":
        return (_num(angle_amplitude_deg(a, f_hz)) if f_hz else None), "deg"
    if kind == "angle":
        return _num(math.degrees(a)), "deg"
    return _num(a / channel.to_si), channel.unit


def _spectrum_metrics(
    channel: Channel,
    name: str,
    spectrum: Spectrum,
    column: int,
    params: ReportParams,
    analysis_band: tuple[float, float],
) -> dict[str, Any]:
    f = spectrum.frequency_hz
    p = spectrum.psd[:, column]
    lobe = lobe_half_width_bins(params.window, params.nperseg)
    peak = find_peak(f, p, params.tremor_band_hz, lobe_bins=lobe)
    in_band = (f >= analysis_band[0]) & (f <= analysis_band[1])
    floor = float(np.median(p[in_band])) if in_band.any() else 0.0
    bp = band_power(f, p, params.tremor_band_hz)
    si = channel.si_unit
    out: dict[str, Any] = {
        "name": name,
        "unit": channel.unit,
        "si_unit": si,
        "kind": channel.kind,
        "peak_frequency_hz": None,
        "peak_power": None,
        "peak_power_unit": f"({si})²",
        "peak_snr_db": None,
        "peak_prominence_db": None,
        "tremor_detected": False,
        "half_power_band_hz": [None, None],
        "damping_ratio": None,
        "damping_ratio_corrected": None,
        "damping_bias_pct": None,
        "damping_floor": None,
        "harmonics_hz": [],
        "band_power": _num(bp),
        "band_power_unit": f"({si})²",
        "rms": _num(math.sqrt(bp)),
        "rms_unit": si,
        "amplitude": None,
        "amplitude_unit": _amplitude(channel, bp, 1.0)[1],
    }
    if peak is None:
        return out
    f0 = peak.frequency_hz
    snr_db = 10 * math.log10(peak.density / floor) if floor > 0 and peak.density > 0 else None
    prom_db = prominence_db(f, p, peak)
    f1, f2 = half_power_band(f, p, peak, analysis_band)
    zeta = (f2 - f1) / (2 * f0) if f1 is not None and f2 is not None else None
    corrected = (
        correct_damping_ratio(
            zeta, f0, spectrum.fs_hz, window=params.window, nperseg=params.nperseg
        )
        if zeta is not None
        else None
    )
    floor_zeta = expected_half_power_damping(
        1e-4, f0, spectrum.fs_hz, window=params.window, nperseg=params.nperseg
    )
    harmonics = find_harmonics(
        f,
        p,
        peak,
        analysis_band,
        n_harmonics=params.n_harmonics,
        min_snr_db=params.harmonic_snr_db,
        lobe_bins=lobe,
    )
    # the amplitude at the peak (SCIENCE.md section 3, |a|/(2πf)²): the power of the peak's
    # main lobe, not the band's, whose harmonics and noise floor the peak's 2πf would scale as
    # the fundamental (a 10 Hz harmonic's displacement 4 times too large; a weak tremor over
    # sensor noise read +53 %); the lobe also holds a peak on the band's edge whole
    amplitude, amplitude_unit = _amplitude(channel, peak.power, f0)
    out.update(
        peak_frequency_hz=_num(f0),
        peak_power=_num(peak.power),
        peak_snr_db=_num(snr_db),
        peak_prominence_db=_num(prom_db),
        tremor_detected=bool(
            snr_db is not None
            and snr_db >= params.tremor_snr_db
            and prom_db is not None
            and prom_db >= params.tremor_prominence_db
        ),
        half_power_band_hz=[_num(f1), _num(f2)],
        damping_ratio=_num(zeta),
        damping_ratio_corrected=_num(corrected),
        damping_bias_pct=_num(100 * (zeta / corrected - 1)) if zeta and corrected else None,
        damping_floor=_num(floor_zeta),
        harmonics_hz=[_num(h.frequency_hz) for h in harmonics],
        amplitude=amplitude,
        amplitude_unit=amplitude_unit,
    )
    return out


def build_report(
    recording: Recording,
    params: ReportParams | None = None,
    *,
    source: dict[str, Any] | None = None,
    progress: Progress | None = None,
    include_spectra: bool = True,
    gaps: bool = False,
) -> dict[str, Any]:
    """The spectral tremor report of ``recording``.

    Parameters
    ----------
    recording : Recording
    params : ReportParams, optional
        Defaults to Gebai et al.'s processing.
    source : dict, optional
        Where the recording came from (file name, sha256), copied into ``recording.source``.
    progress : callable, optional
        Called with a short stage name as the work advances (for a CLI progress line).
    include_spectra : bool
        Include the PSD and coherence arrays (for plots); off for a compact report.
    gaps : bool
        NaN samples mark gaps (TremorLab's own format writes a sensor's outage so: see
        :func:`tremorlab.recordings.marks_gaps`): the report covers the longest stretch without
        one and says so in its notes. Otherwise a NaN sample is an error.

    Raises
    ------
    RecordingError
        NaN (unless ``gaps``) or infinite samples.
    AnalysisError
        A rate too low for the tremor band, or a recording shorter than one analysis window.
    """
    params = params or ReportParams()
    say = progress or (lambda _stage: None)
    rec = recording
    if params.start_s is not None or params.end_s is not None:
        rec = rec.slice_time(params.start_s, params.end_s)
    if params.channels:
        rec = rec.select(params.channels)
    rec.check_finite(missing_ok=gaps)
    beyond = 0
    if gaps:  # a live session's sensor fault, stored as it came before 2026-12-24: a gap
        rec, beyond = rec.beyond_range_as_missing()
    t_hi = params.tremor_band_hz[1]
    if rec.fs_hz <= 2 * t_hi:
        raise AnalysisError(
            f"the sampling rate {rec.fs_hz:g} Hz is too low for the tremor band "
            f"{params.tremor_band_hz[0]:g}-{t_hi:g} Hz: it must be above {2 * t_hi:g} Hz"
        )
    notes: list[str] = []
    if params.end_s is not None and params.end_s > recording.duration_s + 1.0 / recording.fs_hz:
        # (a trial's span may outlast its recording: its report covers less than it asks)
        notes.append(
            f"The time span asked for, {span_text(params.start_s, params.end_s)}, ends after "
            f"the recording does ({recording.duration_s:.2f} s): this report covers "
            f"{span_text(params.start_s or 0.0, recording.duration_s)}."
        )
    skipped = _skipped_signals(recording.metadata.get("skipped_signals"))
    # an EDF's side signals (a temperature, SpO2) in units TremorLab does not read, and signals
    # it cannot scale (an empty digital range)
    units = [s for s in skipped if str(s.get("reason", "")).startswith("unknown unit")]
    if units:
        named = ", ".join(f"{s['label'] or s['signal']} ({s['unit'] or 'no unit'})" for s in units)
        notes.append(
            f"Not in this report: the file's {'signal' if len(units) == 1 else 'signals'} "
            f"{named}, in units TremorLab does not read."
        )
    for s in skipped:
        if s not in units:
            notes.append(
                f"Not in this report: the file's signal {s['label'] or s['signal']}: "
                f"{s.get('reason') or 'it could not be read'}."
            )
    if beyond:
        notes.append(
            f"The recording holds {beyond} sample{'' if beyond == 1 else 's'} beyond any "
            "sensor's range (a sensor fault): taken as missing."
        )
    whole_s = rec.duration_s
    rec, first, missing = rec.longest_complete_stretch()
    if missing:
        # a gap (a sensor unplugged in a live session, values that were not numbers): the
        # spectra need evenly spaced samples, so the report covers the longest stretch
        # without one rather than filling it in
        t0 = (params.start_s or 0.0) + first / rec.fs_hz
        notes.append(
            f"The recording misses {missing} samples (a gap: the sensor unplugged, or values "
            f"that were not numbers): this report covers its longest stretch without one, "
            f"{t0:.2f}-{t0 + rec.duration_s:.2f} s ({rec.duration_s:.1f} of {whole_s:.1f} s)."
        )

    # 1. EMG envelope at the original rate, then one resampling for every channel.
    say("preprocessing")
    data = rec.samples
    emg_idx = [i for i, c in enumerate(rec.channels) if c.kind == "emg"]
    emg_processing = "none"
    if emg_idx and params.emg_envelope:
        if rec.fs_hz >= RAW_EMG_MIN_FS_HZ:
            data = data.copy()
            data[:, emg_idx] = emg_envelope(data[:, emg_idx], rec.fs_hz, band_hz=params.emg_band_hz)
            hi = min(params.emg_band_hz[1], 0.45 * rec.fs_hz)
            emg_processing = f"band-pass {params.emg_band_hz[0]:g}-{hi:g} Hz, full-wave rectified"
            if hi < params.emg_band_hz[1]:  # (said, as the analysis band's cut is)
                notes.append(
                    f"The EMG band {params.emg_band_hz[0]:g}-{params.emg_band_hz[1]:g} Hz was "
                    f"cut at {hi:g} Hz (0.45 of the {rec.fs_hz:g} Hz rate)."
                )
        else:
            emg_processing = "taken as an envelope (rate below 500 Hz)"
    y, fs = downsample(data, rec.fs_hz, params.target_fs_hz)
    if rec.fs_hz < params.target_fs_hz:  # (not a 99.8 Hz watch brought to 49.9 Hz)
        notes.append(
            f"The target rate {params.target_fs_hz:g} Hz is above the recording's: it was "
            f"analysed at {fs:g} Hz."
        )
    if y.shape[0] < params.nperseg:
        if missing:
            what = f"its longest stretch without a gap is {rec.duration_s:.2f} s"
        elif params.start_s is not None or params.end_s is not None:
            what = (
                f"the time span {span_text(params.start_s, params.end_s)} of the "
                f"{recording.duration_s:.2f} s recording holds {rec.duration_s:.2f} s"
            )
        else:
            what = f"the recording is {rec.duration_s:.2f} s long"
        raise AnalysisError(
            f"{what}, shorter than one analysis window "
            f"({params.nperseg / fs:.2f} s = {params.nperseg} points at {fs:g} Hz)"
        )
    y = highpass(y, fs, params.highpass_hz, order=params.highpass_order)
    a_lo, a_hi = params.analysis_band_hz
    if a_hi > 0.45 * fs:
        a_hi = 0.45 * fs
        notes.append(f"The analysis band was cut at {a_hi:g} Hz (0.45 of the {fs:g} Hz rate).")
    analysis_band = (a_lo, a_hi)

    # 2. Spectra of the channels and of the principal axes.
    say("spectra")
    spectrum = welch_psd(
        y, fs, window=params.window, nperseg=params.nperseg, overlap=params.overlap
    )
    channels = [
        _spectrum_metrics(c, c.name, spectrum, i, params, analysis_band)
        for i, c in enumerate(rec.channels)
    ]
    axes: list[dict[str, Any]] = []
    axis_signals: dict[str, FloatArray] = {}
    axis_psd: dict[str, FloatArray] = {}
    for kind in ("gyro", "acc"):
        sensors = rec.sensors(kind)
        for sensor, idx in sensors:
            if len(idx) < 2:
                continue
            pa = principal_axis(y[:, idx], fs, params.tremor_band_hz)
            ax_spec = welch_psd(
                pa.projected,
                fs,
                window=params.window,
                nperseg=params.nperseg,
                overlap=params.overlap,
            )
            # one sensor of the kind: acc_principal; two wrists: acc_left_principal, ...
            name = f"{kind if len(sensors) == 1 else sensor}_principal"
            metrics = _spectrum_metrics(
                rec.channels[idx[0]], name, ax_spec, 0, params, analysis_band
            )
            metrics.update(
                sensor=kind,
                channels=[rec.channels[i].name for i in idx],
                direction=[round(float(v), 6) for v in pa.direction],
                band_power_fraction=_num(pa.band_power_fraction),
            )
            axes.append(metrics)
            axis_signals[name] = pa.projected
            axis_psd[name] = ax_spec.psd[:, 0]

    # 3. The dominant spectrum: a motion sensor's principal axis, else its strongest channel.
    dominant_entry, dominant_signal = _dominant(rec, y, channels, axes, axis_signals)

    # 4. Coherence of EMG with motion at the dominant frequency.
    say("coherence")
    coherence: list[dict[str, Any]] = []
    coherence_spectra: dict[str, list[float | None]] = {}
    f_dom = dominant_entry.get("peak_frequency_hz") if dominant_entry else None
    motion = [(c.name, y[:, i]) for i, c in enumerate(rec.channels) if c.kind in _MOTION_KINDS]
    motion += list(axis_signals.items())
    coh_f: FloatArray | None = None
    for i in emg_idx:
        for mname, msig in motion:
            coh_f, coh = coherence_spectrum(
                y[:, i],
                msig,
                fs,
                window=params.window,
                nperseg=params.nperseg,
                overlap=params.overlap,
            )
            if f_dom is not None:
                fb, value = coherence_at(coh_f, coh, f_dom)
                coherence.append(
                    {
                        "emg": rec.channels[i].name,
                        "acc": mname,
                        "frequency_hz": fb,
                        "value": _num(value),
                    }
                )
            if include_spectra:
                coherence_spectra[f"{rec.channels[i].name}|{mname}"] = _band_list(
                    coh_f, coh, analysis_band
                )

    # 5. Frequency over time.
    say("frequency over time")
    track = frequency_over_time(
        dominant_signal,
        fs,
        nperseg=params.nperseg,
        overlap=params.tf_overlap,
        window=params.window,
        analysis_band_hz=analysis_band,
        tremor_band_hz=params.tremor_band_hz,
        snr_threshold_db=params.tremor_snr_db,
        prominence_threshold_db=params.tremor_prominence_db,
    )

    f_res = spectrum.df_hz
    w_bw = window_half_power_bandwidth_hz(params.window, params.nperseg, fs)
    notes.append(
        f"Frequency resolution {f_res:.3f} Hz (bin spacing); the {params.window} window widens "
        f"every peak to at least {w_bw:.3f} Hz at half power, so half-power damping ratios are "
        "biased upwards; damping_ratio_corrected removes that bias assuming a second-order "
        "resonance, and is null when the peak is no wider than the window."
    )
    report: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "analysis_version": ANALYSIS_VERSION,
        "generator": f"tremorlab {__version__}",
        "recording": {**rec.describe(), "source": source or {}},
        "analysis": {
            "fs_hz": fs,
            "input_fs_hz": rec.fs_hz,
            "highpass_hz": params.highpass_hz,
            "highpass_order": params.highpass_order,
            "window": params.window,
            "nperseg": params.nperseg,
            "overlap": params.overlap,
            "noverlap": spectrum.noverlap,
            "window_s": params.nperseg / fs,
            "frequency_resolution_hz": f_res,
            "window_half_power_bandwidth_hz": w_bw,
            "analysis_band_hz": list(analysis_band),
            "tremor_band_hz": list(params.tremor_band_hz),
            "emg_processing": emg_processing,
            "tremor_snr_db": params.tremor_snr_db,
            "tremor_prominence_db": params.tremor_prominence_db,
            "power_convention": POWER_CONVENTION,
            "params": params.to_dict(),
        },
        "channels": channels,
        "principal_axes": axes,
        "dominant": dominant_entry,
        "coherence": coherence,
        "frequency_over_time": {
            "times_s": [_num(v) for v in track.times_s],
            "frequency_hz": [_num(v) for v in track.frequency_hz],
            "snr_db": [_num(v) for v in track.snr_db],
            "prominence_db": [_num(v) for v in track.prominence_db],
            "tremor": [bool(v) for v in track.tremor],
            "window_s": track.window_s,
            "snr_threshold_db": track.snr_threshold_db,
            "prominence_threshold_db": track.prominence_threshold_db,
        },
        "tremor_time_fraction": track.tremor_fraction,
        "notes": notes,
    }
    if include_spectra:
        report["spectra"] = {
            "frequency_hz": _band_list(spectrum.frequency_hz, spectrum.frequency_hz, analysis_band),
            "psd": {
                **{
                    c.name: _band_list(spectrum.frequency_hz, spectrum.psd[:, i], analysis_band)
                    for i, c in enumerate(rec.channels)
                },
                **{
                    k: _band_list(spectrum.frequency_hz, v, analysis_band)
                    for k, v in axis_psd.items()
                },
            },
            "psd_unit": {
                **{c.name: f"({c.si_unit})²/Hz" for c in rec.channels},
                **{a["name"]: f"({a['si_unit']})²/Hz" for a in axes},
            },
            "coherence": coherence_spectra,
            "coherence_frequency_hz": (
                _band_list(coh_f, coh_f, analysis_band) if coh_f is not None else []
            ),
        }
    say("done")
    return report


def _band_list(f: FloatArray, values: FloatArray, band: tuple[float, float]) -> list[float | None]:
    inside = (f >= band[0]) & (f <= band[1])
    return [_num(v) for v in values[inside]]


def _dominant(
    rec: Recording,
    y: FloatArray,
    channels: list[dict[str, Any]],
    axes: list[dict[str, Any]],
    axis_signals: dict[str, FloatArray],
) -> tuple[dict[str, Any], FloatArray]:
    """The spectrum a clinician reads first, and its signal.

    Order of preference: the gyroscope's principal axis, the accelerometer's (of several
    sensors of the kind, two wrists, the one with the most tremor band power), the motion
    channel (gyro, acc, angle) with the highest peak SNR, then any channel with the highest
    peak SNR.
    """
    for kind in ("gyro", "acc"):
        found = [a for a in axes if a["sensor"] == kind and a["peak_frequency_hz"] is not None]
        if found:
            best = max(found, key=lambda a: a["band_power"] or 0.0)
            return _dominant_entry(best), axis_signals[best["name"]]
    for kinds in (_MOTION_KINDS, None):
        cands = [
            (i, m)
            for i, m in enumerate(channels)
            if (kinds is None or rec.channels[i].kind in kinds)
            and m["peak_frequency_hz"] is not None
        ]
        if cands:
            i, m = max(cands, key=lambda im: im[1]["peak_snr_db"] or -math.inf)
            return _dominant_entry(m), y[:, i]
    return _dominant_entry(channels[0]), y[:, 0]


def _dominant_entry(m: dict[str, Any]) -> dict[str, Any]:
    keys = (
        "peak_frequency_hz",
        "half_power_band_hz",
        "damping_ratio",
        "damping_ratio_corrected",
        "harmonics_hz",
        "amplitude",
        "amplitude_unit",
        "band_power",
        "band_power_unit",
        "peak_snr_db",
        "tremor_detected",
    )
    return {"channel": m["name"], **{k: m[k] for k in keys}}


def build_report_from_file(
    path: str, fs_hz: float | None, params_json: dict[str, Any], source: dict[str, Any]
) -> dict[str, Any]:
    """:func:`build_report` of the recording in ``path`` (read with ``fs_hz`` for a CSV without
    a time column): plain arguments in, the report JSON out, so that a worker process can run
    it (:mod:`tremorlab.api.compute`)."""
    from tremorlab.recordings import marks_gaps, read_recording

    samples = read_recording(path, fs_hz=fs_hz)
    return build_report(
        samples, ReportParams.from_mapping(params_json), source=source, gaps=marks_gaps(path)
    )


def _skipped_signals(value: Any) -> list[dict[str, Any]]:
    """The EDF reader's list of the signals it left out; anything else under that key (a CSV's
    own comment line "# skipped_signals: ...", kept as text) is not that list."""
    if not isinstance(value, list):
        return []
    return [s for s in value if isinstance(s, dict) and {"label", "signal", "unit"} <= s.keys()]
