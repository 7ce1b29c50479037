"""Benchmark of the online tremor trackers (issue 3): every tracker on every scenario.

Figures per tracker and scenario (``tremorlab.tracking.scenarios``, 30 s at 100 Hz, seed 2026 —
not a seed any default was tuned on): tremor accuracy ``100 (1 − RMS(s_t − ŝ_t)/RMS(s_t))`` after
the first 2 s, frequency RMSE, convergence time (worst over the scenario's events), voluntary
RMSE, and the cost per sample of ``run``.

Each baseline appears twice: with its defaults (published values where published) and as an
"oracle", the best accuracy over a sweep of its parameters chosen per scenario (an upper bound
no real setting reaches: the fairest comparison we can give them). The EKF has its defaults only.

Speed: the EKF's ``step`` median over a 60 s, 100 Hz signal (each engine), ``run`` on it, and a
cProfile of ``run`` (where the time goes), beside the machine's pace (``sum(range(10**6))``).

Real recording: on the ParaDigMa wrist gyroscope (tests/data/paradigma_ppp), how often each
tracker's median frequency in ParaDigMa's 15 tremor windows is within 0.5 Hz of the window's
Welch peak; beside them, two yardsticks of how far any online estimate can agree with that
reference: the reference's own method run online (:func:`causal_peak_frequency`, the Welch peak
of the last 1, 2 or 4 s) and the reference of the same window moved by 0.5 s or 1 s.

Prints JSON; ``--write-docs`` also updates docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import cProfile
import csv
import itertools
import json
import math
import pstats
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import scipy.signal

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, machine_text, save, timed, write_docs_section
from tremorlab.cli.track import tracked_signal
from tremorlab.recordings import Recording, read_recording
from tremorlab.tracking import TRACKERS, EKFTracker, make_tracker
from tremorlab.tracking.evaluation import (
    WindowAgreement,
    causal_peak_frequency,
    score,
    window_agreement,
    window_peak_hz,
)
from tremorlab.tracking.scenarios import SCENARIOS, Scenario, make_scenario

SEED = 2026
DURATION_S = 30.0
FS_HZ = 100.0
#: scenarios where the issue requires the EKF to beat every baseline on tremor accuracy
MUST_WIN = ("drift", "chirp", "jump", "voluntary")

SWEEPS: dict[str, dict[str, list[Any]]] = {
    "wflc": {
        "front_end_order": [1, 2],
        "mu0": [1e-4, 1e-3, 3e-3],
        "mu1": [1e-3, 1e-2, 3e-2],
    },
    "bmflc": {"front_end_order": [None, 1, 2], "mu": [0.003, 0.01], "df_hz": [0.1, 0.2]},
    "kf-bmflc": {"front_end_order": [None, 1, 2], "q": [1e-5, 1e-4, 1e-3], "r": [0.01, 0.1]},
}


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def evaluate(name: str, sc: Scenario, options: dict[str, Any]) -> dict[str, Any]:
    tracker = make_tracker(name, sc.fs_hz, **options)
    t0 = time.perf_counter()
    est = tracker.run(sc.measured)
    elapsed = time.perf_counter() - t0
    s = score(sc, est)
    return {
        "accuracy_percent": round(s.accuracy_percent, 2),
        "frequency_rmse_hz": round(s.frequency_rmse_hz, 4),
        "convergence_s": _finite(round(s.convergence_s, 2)),
        "voluntary_rmse": round(s.voluntary_rmse, 4),
        "us_per_sample": round(1e6 * elapsed / sc.n_samples, 1),
    }


def oracle(name: str, sc: Scenario) -> dict[str, Any]:
    grid = SWEEPS[name]
    best: dict[str, Any] | None = None
    for combo in itertools.product(*grid.values()):
        options = dict(zip(grid, combo, strict=True))
        r = evaluate(name, sc, options)
        if best is None or r["accuracy_percent"] > best["accuracy_percent"]:
            best = {**r, "options": options}
    assert best is not None
    return best


#: the functions whose cumulative share of the EKF's ``run`` the profile reports
PROFILED = {
    ("EKF.py", "update"): "filterpy update",
    ("EKF.py", "predict"): "filterpy predict",
    ("_basic.py", "inv"): "scipy.linalg.inv (1×1 S)",
    ("copy.py", "deepcopy"): "deepcopy",
    ("ekf.py", "_step_filterpy"): "our filterpy wrapper (incl. filterpy)",
    ("ekf.py", "_step_fast"): "fast engine predict + update",
    ("model.py", "transition"): "model transition",
    ("model.py", "jacobian"): "model Jacobian",
    ("ekf.py", "_check_lock"): "lock checks",
    ("ekf.py", "_watch_movement"): "movement watch",
}


def profile(options: dict[str, Any], x: np.ndarray) -> dict[str, float]:
    """cProfile of ``run`` on ``x`` (an EKF with ``options``): cumulative share (%) of the total
    for each PROFILED function that ran (shares nest: the wrapper includes filterpy's update)."""
    tracker = EKFTracker(FS_HZ, **options)
    prof = cProfile.Profile()
    prof.enable()
    tracker.run(x)
    prof.disable()
    # pstats' table (file, line, function) -> (calls, primitive calls, own s, cumulative s, ...)
    table: dict[tuple[str, int, str], tuple[Any, ...]] = pstats.Stats(prof).stats  # type: ignore[attr-defined]
    total = max(ct for (_f, _l, fn), (_cc, _nc, _tt, ct, _c) in table.items() if fn == "run")
    shares: dict[str, float] = {}
    for (file, _line, fn), (_cc, _nc, _tt, ct, _callers) in table.items():
        label = PROFILED.get((Path(file).name, fn))
        if label is not None:
            shares[label] = round(100.0 * ct / total, 1)
    return dict(sorted(shares.items(), key=lambda kv: -kv[1]))


STEP_PASSES = 5


def speed() -> dict[str, Any]:
    sc = make_scenario("voluntary", fs_hz=FS_HZ, duration_s=60.0, seed=SEED)
    # the machine's own pace, to compare runs across machines (10-15 ms is usual; 30+ is slow)
    out: dict[str, Any] = {
        "python_sum_range_1e6_ms": round(
            1e3 * timed(lambda: sum(range(10**6)), repeat=5)["median_s"], 1
        ),
        "engines": {},
    }
    variants: dict[str, dict[str, Any]] = {
        "fast": {"engine": "fast"},
        "fast, no movement rejection": {"engine": "fast", "reject_movements": False},
        "filterpy": {"engine": "filterpy"},
    }
    for engine, options in variants.items():
        tracker = EKFTracker(FS_HZ, **options)

        def whole_run(tr: EKFTracker = tracker) -> None:
            tr.reset()
            tr.run(sc.measured)

        run = timed(whole_run, repeat=3)
        # the step, timed over STEP_PASSES passes of the recording (this machine's speed
        # drifts by up to 2x within a minute; one pass can fall in a slow spell): the median
        # of all steps, and each pass's median beside it
        steps: list[int] = []
        pass_medians = []
        for _ in range(STEP_PASSES):
            tracker.reset()
            one = []
            for v in sc.measured:
                t0 = time.perf_counter_ns()
                tracker.step(float(v))
                one.append(time.perf_counter_ns() - t0)
            pass_medians.append(round(statistics.median(one) / 1000, 1))
            steps += one
        out["engines"][engine] = {
            "step_median_us": round(statistics.median(steps) / 1000, 1),
            "step_median_per_pass_us": pass_medians,
            "step_p99_us": round(float(np.percentile(steps, 99)) / 1000, 1),
            "step_max_us": round(max(steps) / 1000, 1),
            "run_60s_100hz_s": round(run["median_s"], 3),
            "profile_percent": profile(options, sc.measured),
        }
    return out


PARADIGMA = Path(__file__).resolve().parents[1] / "tests" / "data" / "paradigma_ppp"
WINDOW_S = 4.0


def _agreement_row(label: str, a: WindowAgreement) -> dict[str, Any]:
    return {
        "label": label,
        "agree": a.agree,
        "windows": int(a.start_s.size),
        "median_error_hz": _finite(round(a.median_error_hz, 3)),
        "estimate_hz": [_finite(round(float(v), 2)) for v in a.estimate_hz],
    }


def _zero_padded_peak_hz(x: np.ndarray, fs: float, *, window: str, nperseg: int) -> float:
    """The 3-12 Hz top of a Welch PSD of ``x`` ``(n,)`` or of the sum of its columns ``(n, c)``,
    zero-padded to 0.025 Hz bins, Hz."""
    f, p = scipy.signal.welch(
        x,
        fs,
        window=window,
        nperseg=nperseg,
        noverlap=nperseg // 2,
        nfft=max(nperseg, round(40 * fs)),
        detrend="constant",
        axis=0,
    )
    if p.ndim > 1:
        p = p.sum(axis=1)
    band = (f >= 3.0) & (f <= 12.0)
    return float(f[band][np.argmax(p[band])])


def reference_spread(
    rec: Recording, signal: np.ndarray, ekf: WindowAgreement, freq_peak_hz: list[float]
) -> dict[str, Any]:
    """How well defined each window's "Welch peak" is: the reference (``ekf.reference_hz``)
    beside other reasonable ways of taking the peak of the same window, their span, and the
    EKF's agreement with the reference in the windows where they all agree within 0.3 Hz."""
    fs = rec.fs_hz
    gyro3 = np.column_stack([rec.channel(c.name) for c in rec.of_kind("gyro")])
    n = round(WINDOW_S * fs)
    rows: list[dict[str, Any]] = []
    agrees = ekf.error_hz <= ekf.tolerance_hz
    for k, (start, paradigma_hz) in enumerate(zip(ekf.start_s, freq_peak_hz, strict=True)):
        i0 = round(start * fs)
        x = signal[i0 : i0 + n]
        ways = {
            "reference": ekf.reference_hz[k],
            "zero-padded": _zero_padded_peak_hz(x, fs, window="hamming", nperseg=n),
            "Hann": _zero_padded_peak_hz(x, fs, window="hann", nperseg=n),
            "three axes": _zero_padded_peak_hz(gyro3[i0 : i0 + n], fs, window="hamming", nperseg=n),
            "2 s segments": _zero_padded_peak_hz(x, fs, window="hamming", nperseg=n // 2),
            "0.5 s earlier": window_peak_hz(signal, fs, start - 0.5, window_s=WINDOW_S),
            "0.5 s later": window_peak_hz(signal, fs, start + 0.5, window_s=WINDOW_S),
            "ParaDigMa freq_peak": paradigma_hz,
        }
        values = np.array(list(ways.values()))
        rows.append(
            {
                "start_s": float(start),
                "ways_hz": {k: round(float(v), 2) for k, v in ways.items()},
                "span_hz": round(float(values.max() - values.min()), 2),
                "ekf_hz": round(float(ekf.estimate_hz[k]), 2),
                "ekf_agrees": bool(agrees[k]),
            }
        )
    clear = [r for r in rows if r["span_hz"] <= 0.3]
    return {
        "windows": rows,
        "clear_windows": len(clear),
        "ekf_agrees_in_clear": sum(r["ekf_agrees"] for r in clear),
        "broad_windows": sum(r["span_hz"] > 0.9 for r in rows),
    }


def real_recording() -> dict[str, Any]:
    """Every tracker, and the yardsticks, against the Welch peak of ParaDigMa's tremor windows."""
    rec = read_recording(PARADIGMA / "1.prepared_data" / "imu" / "imu_meta.json")
    with (PARADIGMA / "DERIVED_tremor_windows_decoded.csv").open() as f:
        flagged = [r for r in csv.DictReader(f) if r["pred_tremor_checked"] == "1"]
    starts = [float(r["window_start_s"]) for r in flagged]
    name, signal = tracked_signal(rec, None)
    fs = rec.fs_hz
    gyro = signal[: round((max(starts) + WINDOW_S) * fs)]

    def agree(frequency_hz: np.ndarray) -> WindowAgreement:
        return window_agreement(frequency_hz, gyro, fs, starts, window_s=WINDOW_S)

    rows = []
    agreements = {}
    runs: list[tuple[str, dict[str, Any], str]] = [
        (n, {}, "ekf" if n == "ekf" else f"{n} (defaults)") for n in TRACKERS
    ]
    runs += [
        ("ekf", {"n_harmonics": 1}, "ekf (H = 1)"),
        ("ekf", {"reject_movements": False}, "ekf (no movement rejection)"),
    ]
    for tracker, options, label in runs:
        est = make_tracker(tracker, fs, **options).run(gyro)
        agreements[label] = agree(est.frequency_hz)
        rows.append(_agreement_row(label, agreements[label]))
    # the same EKF switched on later: its course through these windows should not depend on it
    for offset_s in (2.5, 5.0, 7.5):
        k = round(offset_s * fs)
        late_hz = make_tracker("ekf", fs).run(gyro[k:]).frequency_hz
        late_hz = np.concatenate([np.full(k, math.nan), late_hz])
        rows.append(_agreement_row(f"ekf, switched on {offset_s:g} s in", agree(late_hz)))
    yardsticks = []
    for window_s in (1.0, 2.0, 4.0):
        online_hz = causal_peak_frequency(gyro, fs, window_s=window_s, interval_s=0.5)
        label = f"Welch peak of the last {window_s:g} s, online"
        yardsticks.append(_agreement_row(label, agree(online_hz)))
    reference = agreements["ekf"].reference_hz
    for shift_s in (-1.0, -0.5, 0.5, 1.0):
        moved = np.array(
            [window_peak_hz(signal, fs, s + shift_s, window_s=WINDOW_S) for s in starts]
        )
        err = np.abs(moved - reference)
        yardsticks.append(
            {
                "label": f"the reference of the window moved by {shift_s:+g} s",
                "agree": int(np.count_nonzero(err <= 0.5)),
                "windows": len(starts),
                "median_error_hz": _finite(round(float(np.median(err)), 3)),
                "estimate_hz": [_finite(round(float(v), 2)) for v in moved],
            }
        )
    spread = reference_spread(
        rec, signal, agreements["ekf"], [float(r["freq_peak_hz"]) for r in flagged]
    )
    return {
        "recording": "ParaDigMa PPP test recording, wrist gyroscope (" + name + ", rad/s)",
        "window_starts_s": starts,
        "reference_hz": [_finite(round(float(v), 2)) for v in reference],
        "tolerance_hz": 0.5,
        "trackers": rows,
        "yardsticks": yardsticks,
        "reference_spread": spread,
    }


def markdown(result: dict[str, Any]) -> str:
    m = result["machine"]
    lines = [
        "## Tremor tracking (`bench/tracking.py`)",
        "",
        machine_text(m) + " "
        f"Scenarios: 30 s at 100 Hz, seed {SEED}; figures after the first 2 s. Oracle = the "
        "baseline's best setting of a parameter sweep, chosen per scenario (see docs/tracking.md).",
        "",
        "Tremor accuracy % (frequency RMSE Hz):",
        "",
        "| tracker | " + " | ".join(SCENARIOS) + " |",
        "|---|" + "---|" * len(SCENARIOS),
    ]
    for row in result["rows"]:
        cells = []
        for name in SCENARIOS:
            r = row["scenarios"][name]
            cells.append(f"{r['accuracy_percent']:.1f} ({r['frequency_rmse_hz']:.2f})")
        lines.append(f"| {row['label']} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Convergence s / voluntary RMSE / µs per sample:",
        "",
        "| tracker | " + " | ".join(SCENARIOS) + " |",
        "|---|" + "---|" * len(SCENARIOS),
    ]
    for row in result["rows"]:
        cells = []
        for name in SCENARIOS:
            r = row["scenarios"][name]
            conv = "never" if r["convergence_s"] is None else f"{r['convergence_s']:.1f}"
            cells.append(f"{conv} / {r['voluntary_rmse']:.2f} / {r['us_per_sample']:.0f}")
        lines.append(f"| {row['label']} | " + " | ".join(cells) + " |")
    lines += ["", "EKF wins (tremor accuracy above every baseline's):", ""]
    for name in SCENARIOS:
        w = result["ekf_wins"][name]
        must = " (required)" if name in MUST_WIN else ""
        lines.append(
            f"- {name}{must}: vs defaults {'yes' if w['vs_defaults'] else 'NO'}, "
            f"vs oracles {'yes' if w['vs_oracles'] else 'NO'}"
        )
    s = result["speed"]
    lines += [
        "",
        f"| EKF engine | step median ({STEP_PASSES} passes) | each pass's median | step p99 "
        "| step max | run, 60 s at 100 Hz | target |",
        "|---|---|---|---|---|---|---|",
    ]
    for engine, r in s["engines"].items():
        per_pass = ", ".join(f"{v:.0f}" for v in r["step_median_per_pass_us"])
        lines.append(
            f"| {engine} | {r['step_median_us']:.1f} µs | {per_pass} µs | "
            f"{r['step_p99_us']:.0f} µs | {r['step_max_us']:.0f} µs | "
            f"{r['run_60s_100hz_s']:.3f} s | ≤ 100 µs, < 1 s |"
        )
    lines += [
        "",
        "The p99/max steps are the twice-a-second lock checks (two or three 2 s periodograms). "
        "The default engine is `fast`; filterpy's EKF is the reference it is tested against. "
        f"This machine's pace: `sum(range(10**6))` {s['python_sum_range_1e6_ms']} ms "
        "(10-15 ms is usual). cProfile of `run`, cumulative share of the total (shares nest):",
        "",
    ]
    for engine, r in s["engines"].items():
        shares = ", ".join(f"{k} {v} %" for k, v in r["profile_percent"].items())
        lines.append(f"- {engine}: {shares}")
    real = result["real_recording"]
    lines += [
        "",
        f"Real recording: {real['recording']}; in ParaDigMa's {len(real['window_starts_s'])} "
        f"tremor windows (4 s), the median frequency within {real['tolerance_hz']} Hz of the "
        "window's Welch peak (one 4 s Hamming window, 3-12 Hz):",
        "",
        "| estimate | windows within 0.5 Hz | median error |",
        "|---|---|---|",
    ]
    for row in real["trackers"] + real["yardsticks"]:
        lines.append(
            f"| {row['label']} | {row['agree']} of {row['windows']} | "
            + (
                "undefined"
                if row["median_error_hz"] is None
                else f"{row['median_error_hz']:.2f} Hz"
            )
            + " |"
        )
    lines += [
        "",
        "The last rows are yardsticks, not trackers: the reference's own method run online, and "
        "the reference of the same window 0.5 s or 1 s earlier or later.",
    ]
    spread = real["reference_spread"]
    ways = list(spread["windows"][0]["ways_hz"])
    lines += [
        "",
        "How well defined the reference is: the peak of each window taken in other reasonable "
        "ways (zero-padded to 0.025 Hz bins unless it is the reference's own 0.25 Hz grid), Hz. "
        f"{spread['broad_windows']} of {len(spread['windows'])} windows span more than 0.9 Hz; "
        f"in the {spread['clear_windows']} that span at most 0.3 Hz the EKF agrees in "
        f"{spread['ekf_agrees_in_clear']}.",
        "",
        "| window | " + " | ".join(ways) + " | span | EKF |",
        "|---|" + "---|" * (len(ways) + 2),
    ]
    for r in spread["windows"]:
        mark = "" if r["ekf_agrees"] else " (miss)"
        lines.append(
            f"| {r['start_s']:g} s | "
            + " | ".join(f"{r['ways_hz'][w]:.2f}" for w in ways)
            + f" | {r['span_hz']:.2f} | {r['ekf_hz']:.2f}{mark} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--write-docs", action="store_true")
    parser.add_argument("--no-oracle", action="store_true", help="skip the baseline sweeps")
    args = parser.parse_args()
    scenarios = {
        n: make_scenario(n, fs_hz=FS_HZ, duration_s=DURATION_S, seed=SEED) for n in SCENARIOS
    }
    rows: list[dict[str, Any]] = []
    for name in TRACKERS:
        rows.append(
            {
                "tracker": name,
                "label": f"{name} (defaults)" if name != "ekf" else "ekf",
                "scenarios": {n: evaluate(name, sc, {}) for n, sc in scenarios.items()},
            }
        )
        if name == "ekf":
            rows.append(
                {
                    "tracker": name,
                    "label": "ekf (no movement rejection)",
                    "scenarios": {
                        n: evaluate(name, sc, {"reject_movements": False})
                        for n, sc in scenarios.items()
                    },
                }
            )
        if name in SWEEPS and not args.no_oracle:
            rows.append(
                {
                    "tracker": name,
                    "label": f"{name} (oracle)",
                    "scenarios": {n: oracle(name, sc) for n, sc in scenarios.items()},
                }
            )
    ekf = rows[0]["scenarios"]
    wins = {}
    for n in SCENARIOS:
        defaults = [
            r["scenarios"][n]["accuracy_percent"] for r in rows[1:] if "defaults" in r["label"]
        ]
        oracles = [
            r["scenarios"][n]["accuracy_percent"] for r in rows[1:] if "oracle" in r["label"]
        ]
        wins[n] = {
            "vs_defaults": ekf[n]["accuracy_percent"] > max(defaults),
            "vs_oracles": ekf[n]["accuracy_percent"] > max(oracles) if oracles else None,
        }
    result = {
        "machine": machine(),
        "seed": SEED,
        "duration_s": DURATION_S,
        "fs_hz": FS_HZ,
        "rows": rows,
        "ekf_wins": wins,
        "speed": speed(),
        "real_recording": real_recording(),
    }
    print(json.dumps(result, indent=2))
    save("tracking", result)
    if args.write_docs:
        write_docs_section("tracking", markdown(result))


if __name__ == "__main__":
    main()
