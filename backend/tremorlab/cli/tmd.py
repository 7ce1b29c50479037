"""``tremorlab tmd``: passive tuned-mass-damper recommendations and the paper's study.

- ``tremorlab tmd recommend [REPORT] --body-mass-kg KG --height-m M [--peak-hz F | --band-hz F1
  F2] [--n N] [--mass-ratio R] [--segment forearm|palm] [--position P] [--json] [--plot PNG]``:
  absorbers for one patient, from a report JSON (``tremorlab report``), a recording, or a peak /
  band given by hand.
- ``tremorlab tmd study [--json] [--report FILE | --damping-ratio Z --peak-hz F]``: Gebai et
  al.'s parametric study beside the paper's numbers, for several joint dampings.
"""

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from tremorlab.cli._common import StageProgress, write_output
from tremorlab.config import get_settings
from tremorlab.errors import AnalysisError, TremorLabError

__all__ = ["plot_response", "register", "run_recommend", "run_study"]


def register(sub: Any) -> None:
    p = sub.add_parser(
        "tmd",
        help="passive tuned-mass-damper recommendations and the paper's study",
        description="Passive tuned mass dampers (TMDs) for upper-limb tremor.",
    )
    tsub = p.add_subparsers(dest="tmd_command", metavar="SUBCOMMAND", required=True)

    r = tsub.add_parser(
        "recommend",
        help="TMDs for a patient, from a report or a tremor frequency",
        description="Optimised TMDs for one patient (text by default, --json for JSON).",
    )
    r.add_argument(
        "report", nargs="?", type=Path, help="report JSON (tremorlab report) or a recording"
    )
    r.add_argument("--peak-hz", type=float, help="tremor peak frequency, Hz (band: ±0.4 Hz)")
    r.add_argument("--band-hz", type=float, nargs=2, metavar=("F1", "F2"), help="band, Hz")
    r.add_argument("--body-mass-kg", type=float, required=True, help="patient's body mass, kg")
    r.add_argument("--height-m", type=float, required=True, help="patient's height, m")
    r.add_argument("--n", type=int, default=3, help="number of TMDs (default 3)")
    r.add_argument(
        "--mass-ratio", type=float, default=0.02, help="total TMD mass / arm mass (default 0.02)"
    )
    r.add_argument("--segment", choices=("forearm", "palm"), default="palm")
    r.add_argument(
        "--position",
        type=float,
        default=0.45,
        help="position along the segment from its proximal joint, fraction (default 0.45)",
    )
    r.add_argument("--model", choices=("arm3", "davidson_charles_7dof"), default="arm3")
    r.add_argument("--table", choices=("winter", "de_leva"), default="winter")
    r.add_argument("--sex", choices=("male", "female"), default="male", help="for de Leva")
    r.add_argument(
        "--joint-stiffness",
        type=float,
        help="passive stiffness per joint, N·m/rad (default eq. 1: 9)",
    )
    r.add_argument(
        "--joint-damping",
        type=float,
        help="passive damping per joint, N·m·s/rad (default eq. 1: 1)",
    )
    r.add_argument("--mass-split", choices=("equal", "optimize"), default="equal")
    r.add_argument("--channel", help="report channel whose PSD shapes the excitation")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--json", action="store_true", help="JSON on stdout")
    r.add_argument("--plot", type=Path, help="write the response curves to this PNG file")
    r.set_defaults(handler=run_recommend)

    s = tsub.add_parser(
        "study",
        help="the paper's parametric study beside its published reductions",
        description="Gebai et al.'s TMD study (Figs. 4-5) for several joint dampings.",
    )
    s.add_argument("--json", action="store_true", help="JSON on stdout")
    s.add_argument(
        "--report", type=Path, help="take the damping ratio and peak from this report/recording"
    )
    s.add_argument(
        "--damping-ratio",
        type=float,
        help="the mode's damping ratio, window-corrected as a report's damping_ratio_corrected "
        "(default 0.0125: the paper's 2.8%% as read, corrected)",
    )
    s.add_argument("--peak-hz", type=float, help="tremor peak, Hz (default 6.6)")
    s.add_argument("--segment", choices=("forearm", "palm"), help="only the cases on this segment")
    s.add_argument(
        "--variants",
        help="comma-separated damping variants to run (eq1,light,recording,mode_in_band)",
    )
    s.add_argument("--seed", type=int, default=0)
    s.set_defaults(handler=run_study)


def _load_report(path: Path) -> dict[str, Any]:
    """A report JSON file, or the report of a recording file."""
    if path.suffix.lower() == ".json" and not path.name.endswith("_meta.json"):
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as err:
            raise TremorLabError(f"{path.name} is not a JSON report: {err}") from None
        if not isinstance(data, dict):
            raise TremorLabError(f"{path.name} is not a JSON report: expected an object")
        return data
    from tremorlab.recordings import marks_gaps, read_recording
    from tremorlab.reports import build_report

    recording = read_recording(path, max_bytes=get_settings().max_recording_bytes)
    return build_report(recording, source={"name": path.name}, gaps=marks_gaps(path))


def run_recommend(args: argparse.Namespace) -> int:
    from tremorlab.biomech.arm3 import PassiveJoint
    from tremorlab.biomech.recommend import recommend, recommend_from_report

    joint = None
    if args.joint_stiffness is not None or args.joint_damping is not None:
        eq1 = PassiveJoint()
        joint = PassiveJoint.from_k_c(
            eq1.stiffness_n_m_per_rad if args.joint_stiffness is None else args.joint_stiffness,
            eq1.damping_n_m_s_per_rad if args.joint_damping is None else args.joint_damping,
        )

    options: dict[str, Any] = {
        "body_mass_kg": args.body_mass_kg,
        "height_m": args.height_m,
        "n": args.n,
        "mass_ratio": args.mass_ratio,
        "segment": args.segment,
        "position": args.position,
        "model": args.model,
        "table": args.table,
        "sex": args.sex,
        "mass_split": args.mass_split,
        "seed": args.seed,
        "joint": joint,
    }
    with StageProgress("tmd recommend") as progress:
        if args.report is not None:
            if args.peak_hz is not None or args.band_hz is not None:
                raise AnalysisError("expected a report or --peak-hz/--band-hz, found both")
            progress("reading")
            report = _load_report(args.report)
            progress("optimising")
            result = recommend_from_report(report, channel=args.channel, **options)
        else:
            if args.peak_hz is None and args.band_hz is None:
                raise AnalysisError("expected a report file, --peak-hz or --band-hz, found none")
            band = tuple(args.band_hz) if args.band_hz is not None else None
            progress("optimising")
            result = recommend(peak_hz=args.peak_hz, band_hz=band, **options)
        progress("done")
    if args.plot is not None:
        _write_png(args.plot, plot_response(result))
        print(f"wrote {args.plot}", file=sys.stderr)
    if args.json:
        sys.stdout.write(json.dumps(result, indent=2, ensure_ascii=False, allow_nan=False) + "\n")
    else:
        for line in _recommend_lines(result):
            print(line)
    return 0


def _recommend_lines(r: dict[str, Any]) -> list[str]:
    f1, f2 = r["band_hz"]
    lines = [
        f"{r['n']} TMD(s) on the {r['segment']}, {r['total_mass_g']:.1f} g in total "
        f"({100 * r['mass_ratio']:.1f}% of the arm), band {f1:.2f}-{f2:.2f} Hz:",
    ]
    for i, t in enumerate(r["tmds"], 1):
        lines.append(
            f"  TMD {i}: {t['mass_g']:.1f} g, k = {t['stiffness_n_per_m']:.1f} N/m, "
            f"c = {t['damping_ns_per_m']:.4f} N·s/m, tuned to {t['frequency_hz']:.2f} Hz, "
            f"damping ratio {t['damping_ratio']:.3f}, {t['position_mm']:.0f} mm from the "
            f"{'wrist' if t['segment'] == 'palm' else 'elbow'}"
        )
    lines.append(
        f"Predicted reduction of the peak wrist response: {r['predicted_reduction_pct']:.1f}%"
    )
    lines.append(r["sensitivity"]["text"])
    lines.append("Assumptions:")
    lines += [f"  - {a}" for a in r["assumptions"]]
    return lines


def plot_response(result: dict[str, Any]) -> bytes:
    """PNG of the wrist response before and after the TMDs, the band shaded."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    resp = result["response"]
    fig, ax = plt.subplots(figsize=(7.5, 3.6), layout="constrained")
    f1, f2 = result["band_hz"]
    ax.axvspan(f1, f2, color="#c2410c", alpha=0.12, lw=0, label="tremor band")
    ax.semilogy(
        resp["frequency_hz"],
        resp["before_rad_per_n_m"],
        color="#1f5fa8",
        lw=1.5,
        label="without TMD",
    )
    ax.semilogy(
        resp["frequency_hz"],
        resp["after_rad_per_n_m"],
        color="#15803d",
        lw=1.5,
        label=f"with {result['n']} TMD(s) on the {result['segment']}",
    )
    ax.set_xlabel("Frequency (Hz)")
    ax.set_ylabel("Wrist angle / wrist torque (rad/N·m)")
    ax.set_title(
        f"Predicted reduction in the band: {result['predicted_reduction_pct']:.1f}%",
        loc="left",
        fontsize=11,
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    return buf.getvalue()


def _write_png(path: Path, data: bytes) -> None:
    write_output(path, data)


def run_study(args: argparse.Namespace) -> int:
    from tremorlab.biomech.study import (
        PAPER_CASES,
        PAPER_DAMPING_RATIO,
        PAPER_PEAK_HZ,
        damping_from_report,
        damping_variants,
        paper_modal_damping_ratio,
        run_study,
    )

    zeta, peak = paper_modal_damping_ratio(), PAPER_PEAK_HZ
    source = (
        f"the paper's ECR ({PAPER_DAMPING_RATIO:.1%} read at {PAPER_PEAK_HZ:g} Hz through its "
        f"256-point Hamming window: a mode's {zeta:.2%})"
    )
    if args.report is not None:
        report = _load_report(args.report)
        try:
            zeta, peak, channel = damping_from_report(report)
            source = f"{args.report.name} ({channel})"
        except AnalysisError:
            # a ratio given wins: the report's peak is still taken (before, a report without a
            # resolvable damping was refused even with --damping-ratio)
            dominant = report.get("dominant") or {}
            if args.damping_ratio is None or dominant.get("peak_frequency_hz") is None:
                raise
            peak = float(dominant["peak_frequency_hz"])
    if args.damping_ratio is not None:
        zeta, source = args.damping_ratio, "given"
    if args.peak_hz is not None:
        peak = args.peak_hz
    if not (math.isfinite(zeta) and 0 < zeta < 1):
        raise AnalysisError(f"expected a damping ratio between 0 and 1, found {zeta!r}")
    if not (math.isfinite(peak) and 1.0 <= peak <= 20.0):
        raise AnalysisError(f"expected a peak frequency of 1-20 Hz, found {peak!r}")
    variants = damping_variants(damping_ratio=zeta, peak_hz=peak)
    if args.variants:
        wanted = [v.strip() for v in args.variants.split(",") if v.strip()]
        known = {v.name: v for v in variants}
        unknown = [w for w in wanted if w not in known]
        if unknown or not wanted:
            raise AnalysisError(
                f"expected damping variants among {', '.join(known)}, found {args.variants!r}"
            )
        variants = [known[w] for w in wanted]
    cases = [c for c in PAPER_CASES if args.segment is None or c.segment == args.segment]
    with StageProgress("tmd study") as progress:
        progress("optimising")
        result = run_study(cases=cases, variants=variants, seed=args.seed)
        result["setup"]["recording_damping"] = {
            "damping_ratio": zeta,
            "peak_hz": peak,
            "source": source,
        }
        progress("done")
    if args.json:
        sys.stdout.write(json.dumps(result, indent=2, ensure_ascii=False, allow_nan=False) + "\n")
    else:
        for line in _study_lines(result):
            print(line)
    return 0


def _study_lines(result: dict[str, Any]) -> list[str]:
    names = [v["name"] for v in result["variants"]]
    head = f"{'segment':8} {'pos':>5} {'n':>2} {'mass':>5} {'paper':>7} " + " ".join(
        f"{n:>13}" for n in names
    )
    lines = ["Reduction of the peak wrist response over the band (%):", head]
    for c in result["cases"]:
        paper = "-" if c["paper_reduction_pct"] is None else f"{c['paper_reduction_pct']:.1f}"
        lines.append(
            f"{c['segment']:8} {c['position']:5.2f} {c['n']:2d} {100 * c['mass_ratio']:4.0f}% "
            f"{paper:>7} " + " ".join(f"{c['by_damping'][n]:13.1f}" for n in names)
        )
    lines.append("Joint damping variants:")
    for v in result["variants"]:
        modes = ", ".join(
            f"{m['frequency_hz']:.2f} Hz (ζ {m['damping_ratio']:.3f})" for m in v["modes"]
        )
        lines.append(f"  {v['name']}: {v['description']}; modes {modes}")
    lines.append("See docs/tmd.md for what agrees with the paper, what cannot, and why.")
    return lines
