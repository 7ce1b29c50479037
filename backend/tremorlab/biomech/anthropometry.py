"""Segment masses, lengths, centroids and inertias of the upper arm, forearm and hand.

Two cited standard tables, scaled to a person's body mass and height, or segments given
directly:

- Winter (2009), *Biomechanics and Motor Control of Human Movement*, 4th ed., Table 4.1
  (Dempster's cadaver data): mass as a fraction of body mass, centre of mass from the proximal
  joint and radius of gyration about the centre of mass as fractions of segment length, length
  as a fraction of height. The hand runs from the wrist axis to the second knuckle of the middle
  finger. The whole arm is 0.050 of body mass, so the paper's 3.77 kg arm is a 75.4 kg person
  (:data:`PAPER_ARM`, with 1.75 m).
- de Leva (1996), J. Biomech. 29:1223, Table 4 (Zatsiorsky-Seluyanov's gamma-ray scans of young
  adults, referred to joint centres): sex-specific fractions and mean segment lengths of the
  sample (male stature 1.741 m, female 1.735 m), scaled here by height. The hand is the second
  definition of the table, wrist joint centre to the tip of the middle finger, because the
  paper's palm segment includes the finger. The radius of gyration is the "transverse" column
  (about the medio-lateral axis, for flexion/extension in the sagittal plane); the "sagittal"
  column differs by a few percent for these segments.

All quantities in SI: kg, m, kg·m².
"""

import math
from dataclasses import dataclass
from typing import Literal

from tremorlab.errors import AnalysisError

__all__ = [
    "BODY_MASS_RANGE_KG",
    "DE_LEVA_1996",
    "HEIGHT_RANGE_M",
    "PAPER_ARM",
    "WINTER_2009",
    "ArmSegments",
    "Segment",
    "SegmentFractions",
    "Sex",
    "arm_from_table",
    "de_leva_1996",
    "winter_2009",
]

Sex = Literal["male", "female"]
SEGMENT_NAMES = ("upper_arm", "forearm", "hand")


@dataclass(frozen=True, slots=True)
class Segment:
    """One rigid segment, rotating about its proximal joint.

    Attributes
    ----------
    name : str
    mass_kg : float, kg
    length_m : float, m, proximal joint to distal joint (or segment end)
    com_m : float, m, centre of mass from the proximal joint, along the segment
    inertia_com_kg_m2 : float, kg·m², about the centre of mass, flexion/extension axis
    """

    name: str
    mass_kg: float
    length_m: float
    com_m: float
    inertia_com_kg_m2: float

    def __post_init__(self) -> None:
        for label, value in (
            ("mass_kg", self.mass_kg),
            ("length_m", self.length_m),
            ("com_m", self.com_m),
            ("inertia_com_kg_m2", self.inertia_com_kg_m2),
        ):
            if not (math.isfinite(value) and value >= 0.0):
                raise AnalysisError(
                    f"segment {self.name!r}: expected a finite {label} >= 0, found {value!r}"
                )
        if self.length_m <= 0 or self.mass_kg <= 0:
            raise AnalysisError(
                f"segment {self.name!r}: expected a positive mass and length, found "
                f"{self.mass_kg!r} kg and {self.length_m!r} m"
            )

    @property
    def inertia_proximal_kg_m2(self) -> float:
        """Inertia about the proximal joint, kg·m² (parallel axes: ``I_c + m r²``)."""
        return self.inertia_com_kg_m2 + self.mass_kg * self.com_m**2


@dataclass(frozen=True, slots=True)
class ArmSegments:
    """Upper arm, forearm and hand (the paper's palm with fingers), and where they came from."""

    upper_arm: Segment
    forearm: Segment
    hand: Segment
    source: str

    @property
    def segments(self) -> tuple[Segment, Segment, Segment]:
        return (self.upper_arm, self.forearm, self.hand)

    @property
    def total_mass_kg(self) -> float:
        return sum(s.mass_kg for s in self.segments)

    def segment(self, name: str) -> Segment:
        """The segment called ``name`` ("upper_arm", "forearm", "hand"; "palm" means hand)."""
        key = "hand" if name == "palm" else name
        for s in self.segments:
            if s.name == key:
                return s
        raise AnalysisError(f"expected a segment upper_arm, forearm or palm, found {name!r}")

    def to_dict(self) -> dict[str, object]:
        """JSON-safe description (kg, m, kg·m²)."""
        return {
            "source": self.source,
            "total_mass_kg": self.total_mass_kg,
            "segments": [
                {
                    "name": s.name,
                    "mass_kg": s.mass_kg,
                    "length_m": s.length_m,
                    "com_m": s.com_m,
                    "inertia_com_kg_m2": s.inertia_com_kg_m2,
                }
                for s in self.segments
            ],
        }


@dataclass(frozen=True, slots=True)
class SegmentFractions:
    """A table row: mass / body mass, CoM / length, radius of gyration / length, length.

    ``length`` is a fraction of height when ``reference_height_m`` is None in the table, else an
    absolute mean length (m) of the table's sample, scaled by ``height / reference_height_m``.
    """

    mass: float
    com: float
    gyration: float
    length: float


# Winter 2009, Table 4.1 (length as a fraction of height).
WINTER_2009: dict[str, SegmentFractions] = {
    "upper_arm": SegmentFractions(0.028, 0.436, 0.322, 0.186),
    "forearm": SegmentFractions(0.016, 0.430, 0.303, 0.146),
    "hand": SegmentFractions(0.006, 0.506, 0.297, 0.108),
}

# de Leva 1996, Table 4: mass, CoM from the proximal joint centre, transverse radius of gyration,
# mean length (m). Upper arm SJC-EJC, forearm EJC-WJC, hand WJC-DAC3 (tip of the middle finger).
DE_LEVA_1996: dict[Sex, dict[str, SegmentFractions]] = {
    "male": {
        "upper_arm": SegmentFractions(0.0271, 0.5772, 0.269, 0.2817),
        "forearm": SegmentFractions(0.0162, 0.4574, 0.265, 0.2689),
        "hand": SegmentFractions(0.0061, 0.3624, 0.235, 0.1879),
    },
    "female": {
        "upper_arm": SegmentFractions(0.0255, 0.5754, 0.260, 0.2751),
        "forearm": SegmentFractions(0.0138, 0.4559, 0.257, 0.2643),
        "hand": SegmentFractions(0.0056, 0.3427, 0.208, 0.1701),
    },
}
DE_LEVA_STATURE_M: dict[Sex, float] = {"male": 1.741, "female": 1.735}


BODY_MASS_RANGE_KG = (20.0, 300.0)
"""The body masses the segment tables are scaled to (the API and the CLI accept these)."""
HEIGHT_RANGE_M = (1.0, 2.5)
"""The heights the segment tables are scaled to."""


def _check_person(body_mass_kg: float, height_m: float) -> None:
    (m_lo, m_hi), (h_lo, h_hi) = BODY_MASS_RANGE_KG, HEIGHT_RANGE_M
    if not (math.isfinite(body_mass_kg) and m_lo <= body_mass_kg <= m_hi):
        raise AnalysisError(f"expected a body mass of {m_lo:g}-{m_hi:g} kg, found {body_mass_kg!r}")
    if not (math.isfinite(height_m) and h_lo <= height_m <= h_hi):
        raise AnalysisError(f"expected a height of {h_lo:.1f}-{h_hi:.1f} m, found {height_m!r}")


def arm_from_table(
    table: dict[str, SegmentFractions],
    body_mass_kg: float,
    height_m: float,
    *,
    source: str,
    length_scale: float | None = None,
) -> ArmSegments:
    """Scale a table's fractions to a person.

    ``length_scale`` None: the table's ``length`` is a fraction of height (Winter). Otherwise
    lengths are the table's absolute lengths (m) times ``length_scale`` (de Leva: H / H_ref).
    """
    _check_person(body_mass_kg, height_m)
    segs = []
    for name in SEGMENT_NAMES:
        row = table[name]
        length = row.length * (height_m if length_scale is None else length_scale)
        mass = row.mass * body_mass_kg
        # I_c = m (ρ L)², ρ the radius of gyration about the centre of mass as a fraction of L.
        segs.append(
            Segment(name, mass, length, row.com * length, mass * (row.gyration * length) ** 2)
        )
    return ArmSegments(segs[0], segs[1], segs[2], source=source)


def winter_2009(body_mass_kg: float = 75.4, height_m: float = 1.75) -> ArmSegments:
    """Arm segments from Winter (2009) Table 4.1 for a person of this mass (kg) and height (m)."""
    return arm_from_table(
        WINTER_2009,
        body_mass_kg,
        height_m,
        source=f"Winter 2009 Table 4.1, {body_mass_kg:g} kg, {height_m:g} m",
    )


def de_leva_1996(
    body_mass_kg: float = 73.0, height_m: float = 1.741, sex: Sex = "male"
) -> ArmSegments:
    """Arm segments from de Leva (1996) Table 4, lengths scaled by height (m) / table stature."""
    if sex not in DE_LEVA_1996:
        raise AnalysisError(f"expected sex 'male' or 'female', found {sex!r}")
    return arm_from_table(
        DE_LEVA_1996[sex],
        body_mass_kg,
        height_m,
        source=f"de Leva 1996 Table 4 ({sex}), {body_mass_kg:g} kg, {height_m:g} m",
        length_scale=height_m / DE_LEVA_STATURE_M[sex],
    )


# The paper's upper limb: 3.77 kg "obtained using [22]" (Winter): a 75.4 kg, 1.75 m person.
PAPER_ARM = winter_2009(75.4, 1.75)
