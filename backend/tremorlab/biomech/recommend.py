"""Passive TMD recommendations for a patient: a JSON-safe dict (CLI and REST API share it).

:func:`recommend` takes the tremor (a peak frequency and band, or an :class:`Excitation`), the
patient's body mass and height, and the absorber layout (number, total mass ratio, segment,
position); it builds the arm model, optimises the absorbers
(:func:`~tremorlab.biomech.optimize.optimize_tmds`), and returns per TMD mass (g), stiffness
(N/m), damping (N·s/m), tuned frequency (Hz), damping ratio and position (mm from the joint), the
predicted reduction of the peak wrist response in the band, the response curves before and after,
a sensitivity line (the reduction if the tremor is 0.5 Hz lower or higher) and the assumptions.
:func:`recommend_from_report` does the same from a stored report (docs/api.md).
"""

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from tremorlab.biomech.anthropometry import ArmSegments, Sex, de_leva_1996, winter_2009
from tremorlab.biomech.arm3 import Arm3, PassiveJoint
from tremorlab.biomech.excitation import (
    Excitation,
    Weighting,
    band_around_peak,
    flat_band,
    from_report,
)
from tremorlab.biomech.linear import (
    Attachment,
    LinearModel,
    davidson_charles_7dof,
    davidson_charles_attachment,
)
from tremorlab.biomech.optimize import MassSplit, SearchSettings, optimize_tmds, peak_response
from tremorlab.biomech.tmd import couple
from tremorlab.errors import AnalysisError

__all__ = [
    "MAX_MASS_RATIO",
    "MAX_TMDS",
    "SENSITIVITY_OFFSET_HZ",
    "ArmModelName",
    "Segment",
    "TableName",
    "build_arm",
    "recommend",
    "recommend_from_report",
]

ArmModelName = Literal["arm3", "davidson_charles_7dof"]
Segment = Literal["forearm", "palm"]
TableName = Literal["winter", "de_leva"]
SENSITIVITY_OFFSET_HZ = 0.5
MAX_TMDS = 10
MAX_MASS_RATIO = 0.2
"""The largest total TMD mass as a share of the arm's (the API and the CLI accept up to it)."""


@dataclass(frozen=True)
class BuiltArm:
    """A linear arm model, how to attach a TMD to it, and the segments it was built from."""

    model: LinearModel
    segments: ArmSegments
    name: ArmModelName

    def attachment(self, segment: Segment, position_fraction: float) -> Attachment:
        length = self.segments.segment(segment).length_m
        position_m = position_fraction * length
        if self.name == "arm3":
            return Arm3(self.segments).attachment((0.0, 0.0, 0.0), segment, position_m)
        return davidson_charles_attachment(
            segment,
            position_m,
            upper_arm_length_m=self.segments.upper_arm.length_m,
            forearm_length_m=self.segments.forearm.length_m,
        )


def build_arm(
    *,
    body_mass_kg: float,
    height_m: float,
    model: ArmModelName = "arm3",
    table: TableName = "winter",
    sex: Sex = "male",
    joint: PassiveJoint | None = None,
) -> BuiltArm:
    """The patient's arm: segments from a table, linearised with the arm held level.

    The 3-DOF model (eq. 7) is linearised at θ₀ = 0 (upper arm, forearm and hand horizontal,
    the paper's postural task, held against gravity by a constant muscle torque); ``joint`` is
    eq. 1 (ψ = 10 N·m/rad, 0.9 / 0.1) by default.
    """
    if table == "winter":
        segments = winter_2009(body_mass_kg, height_m)
    elif table == "de_leva":
        segments = de_leva_1996(body_mass_kg, height_m, sex)
    else:
        raise AnalysisError(f"expected table 'winter' or 'de_leva', found {table!r}")
    if model == "arm3":
        arm = Arm3.with_joint(joint or PassiveJoint(), segments)
        return BuiltArm(arm.linearize((0.0, 0.0, 0.0)), segments, model)
    if model == "davidson_charles_7dof":
        return BuiltArm(davidson_charles_7dof(), segments, model)
    raise AnalysisError(f"expected model 'arm3' or 'davidson_charles_7dof', found {model!r}")


def _check_layout(n: int, mass_ratio: float, segment: str, position: float) -> None:
    if not (isinstance(n, int) and 1 <= n <= MAX_TMDS):
        raise AnalysisError(f"expected 1-{MAX_TMDS} TMDs, found {n!r}")
    if not (math.isfinite(mass_ratio) and 0 < mass_ratio <= MAX_MASS_RATIO):
        raise AnalysisError(
            f"expected a total mass ratio in (0, {MAX_MASS_RATIO:g}], found {mass_ratio!r}"
        )
    if segment not in ("forearm", "palm"):
        raise AnalysisError(f"expected segment 'forearm' or 'palm', found {segment!r}")
    if not (math.isfinite(position) and 0 < position <= 1):
        raise AnalysisError(
            f"expected a position in (0, 1] of the segment's length, found {position!r}"
        )


def _reduction(model: LinearModel, excitation: Excitation, tmds: Any) -> float:
    before = peak_response(model, excitation)
    after = peak_response(model, excitation, tmds)
    return 100.0 * (1.0 - after / before)


def recommend(
    *,
    body_mass_kg: float,
    height_m: float,
    peak_hz: float | None = None,
    band_hz: tuple[float, float] | None = None,
    excitation: Excitation | None = None,
    n: int = 3,
    mass_ratio: float = 0.02,
    segment: Segment = "palm",
    position: float = 0.45,
    model: ArmModelName = "arm3",
    table: TableName = "winter",
    sex: Sex = "male",
    joint: PassiveJoint | None = None,
    mass_split: MassSplit = "equal",
    seed: int = 0,
    settings: SearchSettings | None = None,
    notes: tuple[str, ...] = (),
) -> dict[str, Any]:
    """The recommendation dict (JSON-safe); see the module notes and docs/tmd.md.

    Give ``excitation``, or ``band_hz``, or ``peak_hz`` (band: ±0.4 Hz around it). ``position``
    is a fraction of the segment's length from its proximal joint (elbow for the forearm, wrist
    for the palm); ``mass_ratio`` is the total TMD mass over the arm's mass.
    """
    _check_layout(n, mass_ratio, segment, position)
    if excitation is None:
        if band_hz is None:
            if peak_hz is None:
                raise AnalysisError("expected a peak frequency, a band or a report, found none")
            band_hz = band_around_peak(peak_hz)
        excitation = flat_band(band_hz)
    band = excitation.band_hz
    if peak_hz is None:
        peak_hz = 0.5 * (band[0] + band[1])
    arm = build_arm(
        body_mass_kg=body_mass_kg,
        height_m=height_m,
        model=model,
        table=table,
        sex=sex,
        joint=joint,
    )
    total_mass_kg = mass_ratio * arm.segments.total_mass_kg
    attachment = arm.attachment(segment, position)
    result = optimize_tmds(
        arm.model,
        [attachment] * n,
        excitation,
        total_mass_kg=total_mass_kg,
        mass_split=mass_split,
        seed=seed,
        settings=settings,
    )
    sensitivity: dict[str, float | None] = {}
    for label, offset in (("lower", -SENSITIVITY_OFFSET_HZ), ("higher", SENSITIVITY_OFFSET_HZ)):
        try:
            sensitivity[label] = _reduction(arm.model, excitation.shifted(offset), result.tmds)
        except AnalysisError:
            sensitivity[label] = None
    f_lo, f_hi = max(0.5, 0.5 * band[0]), min(2.0 * band[1], 25.0)
    curve_f = np.linspace(f_lo, f_hi, round((f_hi - f_lo) / 0.025) + 1)
    before = np.abs(arm.model.transfer(curve_f))
    after = np.abs(couple(arm.model, result.tmds).transfer(curve_f))
    modes = [
        {"frequency_hz": m.frequency_hz, "damping_ratio": m.damping_ratio}
        for m in arm.model.modes()
    ]
    undamped = [float(v) for v in arm.model.undamped_frequencies_hz() if math.isfinite(v)]
    sens_text = (
        f"If the tremor is {SENSITIVITY_OFFSET_HZ:g} Hz lower, the predicted reduction is "
        f"{_pct(sensitivity['lower'])}; {SENSITIVITY_OFFSET_HZ:g} Hz higher, "
        f"{_pct(sensitivity['higher'])} (designed: {result.reduction_pct:.1f}%)."
    )
    return {
        "tmds": [
            {
                "mass_g": 1000.0 * t.mass_kg,
                "stiffness_n_per_m": t.stiffness_n_per_m,
                "damping_ns_per_m": t.damping_ns_per_m,
                "frequency_hz": t.frequency_hz,
                "damping_ratio": t.damping_ratio,
                "segment": segment,
                "position_mm": 1000.0 * t.attachment.position_m,
            }
            for t in result.tmds
        ],
        "predicted_reduction_pct": result.reduction_pct,
        "peak_frequency_hz": peak_hz,
        "band_hz": [band[0], band[1]],
        "mass_ratio": mass_ratio,
        "total_mass_g": 1000.0 * total_mass_kg,
        "n": n,
        "segment": segment,
        "position_fraction": position,
        "peak_before": result.peak_before,
        "peak_after": result.peak_after,
        "sensitivity": {
            "frequency_offset_hz": SENSITIVITY_OFFSET_HZ,
            "reduction_pct_if_lower": sensitivity["lower"],
            "reduction_pct_if_higher": sensitivity["higher"],
            "text": sens_text,
        },
        "response": {
            "frequency_hz": curve_f.tolist(),
            "before_rad_per_n_m": before.tolist(),
            "after_rad_per_n_m": after.tolist(),
            "output": "wrist flexion/extension angle per unit wrist torque",
        },
        "model": {
            "name": model,
            "description": arm.model.description,
            "dof_names": list(arm.model.dof_names),
            "modes": modes,
            "undamped_frequencies_hz": undamped,
            "joint": None if model != "arm3" else _joint_dict(joint or PassiveJoint()),
        },
        "anthropometry": arm.segments.to_dict(),
        "excitation": {"description": excitation.description},
        "optimizer": {
            "method": "differential evolution (seeded) + Nelder-Mead polish, peak over the band",
            "seed": seed,
            "mass_split": mass_split,
            "n_evaluations": result.n_evaluations,
        },
        "assumptions": [*_assumptions(model, arm, excitation, segment, joint), *notes],
    }


def _pct(value: float | None) -> str:
    return "not computable" if value is None else f"{value:.1f}%"


def _joint_dict(joint: PassiveJoint) -> dict[str, float]:
    return {
        "psi_n_m_per_rad": joint.psi_n_m_per_rad,
        "stiffness_n_m_per_rad": joint.stiffness_n_m_per_rad,
        "damping_n_m_s_per_rad": joint.damping_n_m_s_per_rad,
    }


def _assumptions(
    model: ArmModelName,
    arm: BuiltArm,
    excitation: Excitation,
    segment: str,
    joint: PassiveJoint | None,
) -> list[str]:
    out = [f"Segments from {arm.segments.source}; the TMD mass ratio is of the whole arm's mass."]
    if model == "arm3":
        j = joint or PassiveJoint()
        out += [
            "Arm model: 3 segments in the vertical plane (Gebai et al. eq. 7), held level "
            "(upper arm, forearm and hand horizontal) against gravity.",
            f"Passive joints (eq. 1): k = {j.stiffness_n_m_per_rad:g} N·m/rad and "
            f"c = {j.damping_n_m_s_per_rad:g} N·m·s/rad at each joint"
            + (
                "; with these the wrist is heavily overdamped, which limits what any absorber "
                "can do (docs/tmd.md)."
                if j == PassiveJoint()
                else "."
            ),
            f"Each TMD travels perpendicular to the {segment} in the plane of motion and is "
            "otherwise carried rigidly; its weight's effect on the posture is neglected.",
        ]
    else:
        out += [
            "Arm model: the 7-DOF Davidson & Charles matrices as reused by Endrei et al.; "
            "their units and values are not checked against the 2017 paper.",
            "Posture assumed for the TMD lever arms: upper arm hanging, elbow at 90°, forearm "
            "in neutral rotation; the TMD travels medially.",
        ]
    out += [
        f"Tremor excitation: {excitation.description}, as a torque at the wrist; the wrist "
        "angle's peak over the band is what is minimised.",
        "Absorber damping ratios are searched between 1% and 100%.",
        "A model prediction, not a measurement: the reduction depends on the joint damping "
        "and stiffness, which are not measured for this patient.",
    ]
    return out


def recommend_from_report(
    report: Mapping[str, Any],
    *,
    body_mass_kg: float,
    height_m: float,
    n: int = 3,
    mass_ratio: float = 0.02,
    segment: Segment = "palm",
    position: float = 0.45,
    channel: str | None = None,
    weighting: Weighting = "asd",
    **options: Any,
) -> dict[str, Any]:
    """:func:`recommend` for a stored report (the dict of docs/api.md).

    The band is ±0.4 Hz around the report's dominant peak (widened to its half-power band where
    that is wider); the excitation has the shape of the report's PSD (an EMG channel named like
    the ECR first, as the paper; else any EMG; else the dominant channel) when the report has
    its spectra, else it is flat over the band.
    """
    dominant = report.get("dominant") if isinstance(report, Mapping) else None
    if not isinstance(dominant, Mapping) or dominant.get("peak_frequency_hz") is None:
        raise AnalysisError(
            "expected a report with a dominant tremor peak, found none (is it a TremorLab "
            "report of a recording with tremor?)"
        )
    peak_hz = float(dominant["peak_frequency_hz"])
    hp = dominant.get("half_power_band_hz") or (None, None)
    band = band_around_peak(peak_hz, (hp[0], hp[1]))
    notes: list[str] = []
    if not dominant.get("tremor_detected", True):
        notes.append("The report did not detect tremor in its dominant channel.")
    if report.get("spectra"):
        excitation = from_report(report, band, channel=channel, weighting=weighting)
    else:
        excitation = flat_band(band)
        notes.append("The report has no spectra (compact): the excitation is flat over the band.")
    return recommend(
        body_mass_kg=body_mass_kg,
        height_m=height_m,
        peak_hz=peak_hz,
        excitation=excitation,
        n=n,
        mass_ratio=mass_ratio,
        segment=segment,
        position=position,
        notes=tuple(notes),
        **options,
    )
