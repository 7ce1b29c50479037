"""The paper's parametric study (Gebai et al., section 4, Figs. 4-5), reproduced.

Setup as published where published: the 3-DOF arm, a 3.77 kg upper limb (Winter's tables for a
75.4 kg person; the height, 1.75 m, is not given and is assumed), eq. 1 with ψ = 10 N·m/rad,
TMDs optimised to minimise the peak wrist response over 6.2-7.0 Hz at a total mass ratio of 2%
(and 3%, 4%). Not published, and chosen here: the posture (everything level, the postural task),
the excitation (a torque at the wrist, flat over the band: the patient's ECR PSD is not
available) and the absorbers' direction (perpendicular to their segment).

Each case is run for several joint-damping variants (:func:`damping_variants`): eq. 1 as
printed (c = 1 N·m·s/rad), lighter (c = 0.1), the damping a recording's half-power band implies
(stiffness-proportional, so that a mode at the tremor peak would have the measured damping
ratio; the paper's ECR: 2.8% at 6.6 Hz), and a what-if that is not the paper's model: the
wrist stiffness lowered (within the paper's 0.1-10 N·m/rad) so the arm has a mode at the tremor
peak, damped as the recording. None of them is tuned to the paper's numbers.
"""

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from tremorlab.biomech.anthropometry import PAPER_ARM, ArmSegments
from tremorlab.biomech.arm3 import Arm3, PassiveJoint
from tremorlab.biomech.excitation import PAPER_BAND_HZ, Excitation, flat_band
from tremorlab.biomech.optimize import SearchSettings, optimize_tmds
from tremorlab.errors import AnalysisError

__all__ = [
    "PAPER_CASES",
    "PAPER_DAMPING_RATIO",
    "PAPER_PEAK_HZ",
    "DampingVariant",
    "StudyCase",
    "damping_from_report",
    "damping_variants",
    "paper_modal_damping_ratio",
    "run_study",
]

PAPER_PEAK_HZ = 6.6
PAPER_DAMPING_RATIO = 0.028
"""The half-power damping of the ECR PSD at 6.6 Hz as the paper read it (section 2), its PSD's
window included; :func:`paper_modal_damping_ratio` is the mode's own."""
_K = 9.0  # N·m/rad, eq. 1: ψ e = 10 · 0.9


@dataclass(frozen=True, slots=True)
class StudyCase:
    """One configuration of Figs. 4-5: ``position`` is a fraction of the segment's length."""

    segment: str
    position: float
    n: int
    mass_ratio: float
    paper_reduction_pct: float | None = None


PAPER_CASES: tuple[StudyCase, ...] = (
    # Fig. 4a: forearm at 0.75 l2, 3/4/5 TMDs, 2%; "about 37.6%" with 5.
    StudyCase("forearm", 0.75, 3, 0.02),
    StudyCase("forearm", 0.75, 4, 0.02),
    StudyCase("forearm", 0.75, 5, 0.02, 37.6),
    # Fig. 4b: forearm, 3 TMDs, 3% and 4% (2% above).
    StudyCase("forearm", 0.75, 3, 0.03),
    StudyCase("forearm", 0.75, 3, 0.04),
    # Fig. 5a: palm at 0.35 / 0.45 / 0.50 of its length, 3 TMDs, 2%; Fig. 5b: 3/4/5 at 0.45.
    StudyCase("palm", 0.35, 3, 0.02),
    StudyCase("palm", 0.45, 3, 0.02, 47.2),
    StudyCase("palm", 0.50, 3, 0.02),
    StudyCase("palm", 0.45, 4, 0.02, 48.6),
    StudyCase("palm", 0.45, 5, 0.02, 51.8),
)


@dataclass(frozen=True, slots=True)
class DampingVariant:
    """Passive joints for one run of the study."""

    name: str
    description: str
    joints: tuple[PassiveJoint, PassiveJoint, PassiveJoint]


def _wrist_stiffness_for_mode(
    segments: ArmSegments, frequency_hz: float, k_other: float = _K
) -> float:
    """Wrist stiffness (N·m/rad) giving the arm an undamped mode at ``frequency_hz`` (Hz)."""

    def gap(k3: float) -> float:
        other = PassiveJoint.from_k_c(k_other, 0.0)
        arm = Arm3(segments, (other, other, PassiveJoint.from_k_c(k3, 0.0)))
        return float(arm.linearize().undamped_frequencies_hz()[-1]) - frequency_hz

    from scipy import optimize as sp_optimize  # here: the server imports this package

    return float(sp_optimize.brentq(gap, 0.1, 10.0, xtol=1e-10))


def paper_modal_damping_ratio() -> float:
    """The damping ratio of a mode at 6.6 Hz that reads as the paper's 2.8% through its
    processing (50 Hz, 256-point Hamming Welch; about 1.25%): the window widens every half-power
    band, and a report's ``damping_ratio_corrected`` undoes it the same way."""
    from tremorlab.signals.synthetic import paper_true_damping

    return paper_true_damping(PAPER_PEAK_HZ)[0]


def damping_variants(
    *,
    damping_ratio: float | None = None,
    peak_hz: float = PAPER_PEAK_HZ,
    segments: ArmSegments = PAPER_ARM,
) -> list[DampingVariant]:
    """Eq. 1 as printed, lighter damping, the recording's damping, and the mode-in-band what-if.

    "recording": ``c = β k`` with ``β = 2 ζ / (2π f₀)``: Rayleigh (stiffness-proportional)
    damping under which a mode at the tremor peak ``f₀`` has the recording's ratio ζ, a mode's
    own (window-corrected; default :func:`paper_modal_damping_ratio`).
    """
    if damping_ratio is None:
        damping_ratio = paper_modal_damping_ratio()
    beta = 2.0 * damping_ratio / (2.0 * math.pi * peak_hz)
    eq1 = PassiveJoint()
    light = PassiveJoint.from_k_c(_K, 0.1)
    rec = PassiveJoint.from_k_c(_K, beta * _K)
    k3 = _wrist_stiffness_for_mode(segments, peak_hz)
    mode = (rec, rec, PassiveJoint.from_k_c(k3, beta * k3))
    return [
        DampingVariant("eq1", "eq. 1 as printed: k = 9 N·m/rad, c = 1 N·m·s/rad", (eq1, eq1, eq1)),
        DampingVariant("light", "lighter: k = 9, c = 0.1 N·m·s/rad", (light, light, light)),
        DampingVariant(
            "recording",
            f"from the recording: c = {beta * _K:.4f} N·m·s/rad (a mode at {peak_hz:g} Hz "
            f"would have ζ = {damping_ratio:.3f})",
            (rec, rec, rec),
        ),
        DampingVariant(
            "mode_in_band",
            f"what-if, not the paper's model: wrist k = {k3:.2f} N·m/rad (a mode at "
            f"{peak_hz:g} Hz), damped as the recording (ζ = {damping_ratio:.3f})",
            mode,
        ),
    ]


def damping_from_report(report: Mapping[str, Any]) -> tuple[float, float, str]:
    """(damping ratio, peak Hz, channel) from a report's half-power band (docs/api.md).

    As the paper: an EMG channel named like the ECR first, then any EMG channel, then the
    dominant channel; the window-corrected ratio (the mode's own, as the variants take it). A
    channel whose band is no wider than the window's own (no corrected ratio: the damping
    cannot be resolved) is passed over, rather than its reading taken as a mode's damping.
    """
    kinds = {c.get("name"): c.get("kind") for c in report.get("recording", {}).get("channels", [])}
    entries = [c for c in report.get("channels", []) if isinstance(c, Mapping)]
    emg = [c for c in entries if kinds.get(c.get("name")) == "emg"]
    ecr = [c for c in emg if "ecr" in str(c.get("name", "")).lower()]
    dominant = report.get("dominant")
    candidates = [*ecr, *emg, *([dominant] if isinstance(dominant, Mapping) else [])]
    for c in candidates:
        zeta = c.get("damping_ratio_corrected")
        peak = c.get("peak_frequency_hz")
        if zeta is not None and peak is not None and 0 < zeta < 1:
            return float(zeta), float(peak), str(c.get("name") or c.get("channel"))
    raise AnalysisError(
        "expected a window-corrected half-power damping ratio in the report, found none (a "
        "band no wider than the window's own cannot be resolved): give --damping-ratio"
    )


def run_study(
    *,
    cases: Sequence[StudyCase] = PAPER_CASES,
    variants: Sequence[DampingVariant] | None = None,
    excitation: Excitation | None = None,
    segments: ArmSegments = PAPER_ARM,
    seed: int = 0,
    settings: SearchSettings | None = None,
) -> dict[str, Any]:
    """Run ``cases`` for each damping variant; a JSON-safe dict.

    ``cases[i].reduction_pct`` is the first variant's (eq. 1 as printed by default); every
    variant's is in ``cases[i].by_damping``.
    """
    variants = list(variants) if variants is not None else damping_variants(segments=segments)
    excitation = excitation or flat_band(PAPER_BAND_HZ)
    models = {}
    for v in variants:
        arm = Arm3(segments, v.joints)
        models[v.name] = (arm, arm.linearize((0.0, 0.0, 0.0)))
    out_cases = []
    for case in cases:
        by_damping: dict[str, float] = {}
        designs: dict[str, list[dict[str, float]]] = {}
        for v in variants:
            arm, model = models[v.name]
            length = segments.segment(case.segment).length_m
            att = arm.attachment((0.0, 0.0, 0.0), case.segment, case.position * length)
            res = optimize_tmds(
                model,
                [att] * case.n,
                excitation,
                total_mass_kg=case.mass_ratio * segments.total_mass_kg,
                seed=seed,
                settings=settings,
            )
            by_damping[v.name] = res.reduction_pct
            designs[v.name] = [
                {"frequency_hz": t.frequency_hz, "damping_ratio": t.damping_ratio} for t in res.tmds
            ]
        out_cases.append(
            {
                "segment": case.segment,
                "position": case.position,
                "n": case.n,
                "mass_ratio": case.mass_ratio,
                "reduction_pct": by_damping[variants[0].name],
                "paper_reduction_pct": case.paper_reduction_pct,
                "by_damping": by_damping,
                "designs": designs,
            }
        )
    return {
        "cases": out_cases,
        "variants": [
            {
                "name": v.name,
                "description": v.description,
                "modes": [
                    {"frequency_hz": m.frequency_hz, "damping_ratio": m.damping_ratio}
                    for m in models[v.name][1].modes()
                ],
            }
            for v in variants
        ],
        "setup": {
            "anthropometry": segments.to_dict(),
            "posture": "upper arm, forearm and hand level (θ₀ = 0), held against gravity",
            "excitation": excitation.description,
            "band_hz": list(excitation.band_hz),
            "input": "torque at the wrist",
            "output": "wrist angle, peak over the band",
            "seed": seed,
        },
    }
