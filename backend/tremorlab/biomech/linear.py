"""A linear arm model given as named degrees of freedom with M, C, K matrices.

``M q̈ + C q̇ + K q = τ`` with ``q`` the DOF (rad or m), ``τ`` the generalised forces (N·m or N).
The 3-DOF arm's linearisation (:meth:`tremorlab.biomech.arm3.Arm3.linearize`) is one; the 7-DOF
upper-limb model of Davidson & Charles (:func:`davidson_charles_7dof`) is another, so a TMD
recommendation can be compared across models. A TMD's attachment is given to any of them as the
point's displacement per unit of each DOF (:class:`tremorlab.biomech.tmd.Attachment`).
"""

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from tremorlab.errors import AnalysisError

__all__ = [
    "DAVIDSON_CHARLES_DOFS",
    "Attachment",
    "FloatArray",
    "LinearModel",
    "Mode",
    "davidson_charles_7dof",
    "davidson_charles_attachment",
]

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]


@dataclass(frozen=True, slots=True)
class Attachment:
    """Where a TMD sits on a linear model: its lever arms.

    Attributes
    ----------
    normal_m_per_rad : tuple of float, (n,)
        Displacement of the attachment point along the TMD's direction of travel per unit of
        each DOF (m/rad for a rotation, m/m for a translation).
    carried_m_per_rad : tuple of (n,) tuples
        The same for each direction orthogonal to the travel in which the TMD's mass simply moves
        with the host (its rigid-body "carry": along the segment for the 3-DOF arm). May be empty.
    segment : str, "forearm" or "palm"
    position_m : float, m, from the segment's proximal joint
    """

    normal_m_per_rad: tuple[float, ...]
    carried_m_per_rad: tuple[tuple[float, ...], ...] = ()
    segment: str = "palm"
    position_m: float = 0.0

    def __post_init__(self) -> None:
        n = len(self.normal_m_per_rad)
        vectors = (self.normal_m_per_rad, *self.carried_m_per_rad)
        if n == 0 or any(len(v) != n for v in vectors):
            raise AnalysisError(
                f"expected lever-arm vectors of one length, found lengths "
                f"{[len(v) for v in vectors]}"
            )
        if not all(math.isfinite(x) for v in vectors for x in v):
            raise AnalysisError("expected finite lever arms, found NaN or inf")
        if not any(abs(x) > 0 for x in self.normal_m_per_rad):
            raise AnalysisError("expected a TMD attachment that moves, found zero lever arms")

    @property
    def normal(self) -> FloatArray:
        return np.asarray(self.normal_m_per_rad, dtype=np.float64)

    @property
    def carried(self) -> FloatArray:
        """(n_carried, n) lever arms of the carried directions."""
        n = len(self.normal_m_per_rad)
        return np.asarray(self.carried_m_per_rad, dtype=np.float64).reshape(-1, n)


@dataclass(frozen=True, slots=True)
class Mode:
    """A damped mode: natural frequency ``|λ| / 2π`` (Hz) and damping ratio ``−Re λ / |λ|``."""

    frequency_hz: float
    damping_ratio: float


@dataclass(frozen=True)
class LinearModel:
    """``M q̈ + C q̇ + K q = τ`` with named DOF.

    Attributes
    ----------
    dof_names : tuple of str, (n,)
    mass, damping, stiffness : (n, n) arrays (kg·m², N·m·s/rad, N·m/rad for rotations)
    input_dof, output_dof : str
        Where the tremor torque acts and which DOF's response is minimised (the wrist).
    description : str
        Where the numbers come from, with any caveat.
    """

    dof_names: tuple[str, ...]
    mass: FloatArray
    damping: FloatArray
    stiffness: FloatArray
    input_dof: str
    output_dof: str
    description: str = ""

    def __post_init__(self) -> None:
        n = len(self.dof_names)
        if n == 0 or len(set(self.dof_names)) != n:
            raise AnalysisError(f"expected distinct DOF names, found {self.dof_names!r}")
        for label in ("mass", "damping", "stiffness"):
            value = np.array(getattr(self, label), dtype=np.float64)
            if value.shape != (n, n):
                raise AnalysisError(
                    f"expected a {label} matrix of shape ({n}, {n}) for {n} DOF, "
                    f"found {value.shape}"
                )
            if not np.all(np.isfinite(value)):
                raise AnalysisError(f"expected a finite {label} matrix, found NaN or inf")
            value.setflags(write=False)
            object.__setattr__(self, label, value)
        if not np.allclose(self.mass, self.mass.T, rtol=1e-9, atol=1e-12):
            raise AnalysisError("expected a symmetric mass matrix, found an asymmetric one")
        if np.linalg.eigvalsh(self.mass).min() <= 0:
            raise AnalysisError("expected a positive definite mass matrix, found one that is not")
        for label in ("input_dof", "output_dof"):
            if getattr(self, label) not in self.dof_names:
                raise AnalysisError(
                    f"expected {label} among {list(self.dof_names)}, found {getattr(self, label)!r}"
                )

    @property
    def n_dof(self) -> int:
        return len(self.dof_names)

    def index(self, name: str) -> int:
        """Position of DOF ``name``."""
        try:
            return self.dof_names.index(name)
        except ValueError:
            raise AnalysisError(
                f"expected a DOF among {list(self.dof_names)}, found {name!r}"
            ) from None

    def held(self, names: Sequence[str]) -> "LinearModel":
        """The model with the DOF ``names`` held fixed (their rows and columns removed)."""
        drop = {self.index(n) for n in names}
        keep = [i for i in range(self.n_dof) if i not in drop]
        if not keep:
            raise AnalysisError("expected at least one DOF left free, found none")
        ix = np.ix_(keep, keep)
        return LinearModel(
            tuple(self.dof_names[i] for i in keep),
            self.mass[ix],
            self.damping[ix],
            self.stiffness[ix],
            self.input_dof,
            self.output_dof,
            f"{self.description}, with {', '.join(names)} held",
        )

    def unit_input(self, dof: str | None = None) -> FloatArray:
        """A unit generalised force (1 N·m) at ``dof`` (default: the model's input)."""
        f = np.zeros(self.n_dof)
        f[self.index(dof or self.input_dof)] = 1.0
        return f

    def dynamic_stiffness(self, frequency_hz: npt.ArrayLike) -> ComplexArray:
        """``D(ω) = K − ω² M + jω C`` on a (n_f,) grid: (n_f, n, n) complex."""
        w = 2.0 * np.pi * np.asarray(frequency_hz, dtype=np.float64).reshape(-1)
        return np.asarray(
            self.stiffness[None]
            - (w**2)[:, None, None] * self.mass[None]
            + 1j * w[:, None, None] * self.damping[None],
            dtype=np.complex128,
        )

    def response(
        self, frequency_hz: npt.ArrayLike, force: npt.ArrayLike | None = None
    ) -> ComplexArray:
        """Steady harmonic response ``Q = D(ω)⁻¹ F`` (eq. 8 without the static terms), (n_f, n).

        One batched ``np.linalg.solve`` over all frequencies. ``force`` is (n,) or (n_f, n);
        default a unit torque at the input DOF.
        """
        d = self.dynamic_stiffness(frequency_hz)
        f = self.unit_input() if force is None else np.asarray(force, dtype=np.complex128)
        f = np.broadcast_to(f, d.shape[:2]).astype(np.complex128)
        try:
            return np.asarray(np.linalg.solve(d, f[..., None])[..., 0], dtype=np.complex128)
        except np.linalg.LinAlgError:
            # Exactly on an undamped resonance: the response there is unbounded (inf).
            out = np.empty(d.shape[:2], dtype=np.complex128)
            for i in range(d.shape[0]):
                try:
                    out[i] = np.linalg.solve(d[i], f[i])
                except np.linalg.LinAlgError:
                    out[i] = np.inf
            return out

    def transfer(self, frequency_hz: npt.ArrayLike) -> ComplexArray:
        """Output DOF per unit input torque (rad/N·m), (n_f,) complex."""
        return self.response(frequency_hz)[:, self.index(self.output_dof)]

    def undamped_frequencies_hz(self) -> FloatArray:
        """Natural frequencies of ``K − ω² M`` (Hz), ascending (NaN for negative stiffness)."""
        from scipy import linalg  # here: the server imports this package

        lam = linalg.eigh(self.stiffness, self.mass, eigvals_only=True)
        with np.errstate(invalid="ignore"):
            return np.asarray(np.sqrt(np.where(lam >= 0, lam, np.nan)) / (2 * np.pi))

    def modes(self) -> list[Mode]:
        """Oscillatory damped modes of the first-order system, by frequency.

        Overdamped modes (real eigenvalues) do not oscillate and are left out; compare
        :meth:`undamped_frequencies_hz` to see which.
        """
        n = self.n_dof
        minv = np.linalg.inv(self.mass)
        a = np.block(
            [[np.zeros((n, n)), np.eye(n)], [-minv @ self.stiffness, -minv @ self.damping]]
        )
        lam = np.linalg.eigvals(a)
        out = []
        for v in lam:
            mag = abs(v)
            if v.imag <= 1e-9 * max(mag, 1.0):
                continue  # one of each conjugate pair; real roots are overdamped
            out.append(Mode(mag / (2 * math.pi), float(-v.real / mag)))
        return sorted(out, key=lambda m: m.frequency_hz)


DAVIDSON_CHARLES_DOFS = (
    "shoulder_flexion",
    "shoulder_abduction",
    "shoulder_internal_rotation",
    "elbow_flexion",
    "forearm_pronation",
    "wrist",
    "wrist_radial_deviation",
)

_DC_I = [
    [0.269, 0, 0, 0.076, 0, 0, -0.014],
    [0, 0.196, 0.083, 0, -0.002, 0.009, 0],
    [0, 0.083, 0.079, 0, 0, 0.011, 0],
    [0.076, 0, 0, 0.076, 0, 0, -0.012],
    [0, -0.002, 0, 0, 0.002, 0, 0],
    [0, 0.009, 0.011, 0, 0, 0.003, 0],
    [-0.014, 0, 0, -0.012, 0, 0, 0.003],
]
_DC_D = [
    [0.756, 0.184, 0.020, 0.187, 0, 0, 0],
    [0.184, 0.383, 0.267, 0, 0, 0, 0],
    [0.020, 0.267, 0.524, 0, 0, 0, 0],
    [0.187, 0, 0, 0.607, 0, 0, 0],
    [0, 0, 0, 0, 0.021, 0.001, 0.008],
    [0, 0, 0, 0, 0.001, 0.028, -0.003],
    [0, 0, 0, 0, 0.008, -0.003, 0.082],
]
_DC_K = [
    [10.80, 2.626, 0.279, 2.670, 0, 0, 0],
    [2.626, 5.468, 3.821, 0, 0, 0, 0],
    [0.279, 3.821, 7.486, 0, 0, 0, 0],
    [2.670, 0, 0, 8.670, 0, 0, 0],
    [0, 0, 0, 0, 0.756, 0.018, 0.291],
    [0, 0, 0, 0, 0.018, 0.992, -0.099],
    [0, 0, 0, 0, 0.291, -0.099, 2.920],
]


def davidson_charles_7dof() -> LinearModel:
    """The 7-DOF linear upper-limb model of the Charles lab, as a comparison preset.

    DOF: shoulder flexion, abduction, internal rotation, elbow flexion, forearm pronation, wrist
    flexion (named ``"wrist"``, the input and output), wrist radial deviation; posture probably
    the arm at the side with the elbow at 90°.

    Provenance caveat: Davidson & Charles, "Fundamental principles of tremor propagation in the
    upper limb", Ann. Biomed. Eng. 45:1133 (2017) describe the model; these matrices come from
    public code that reuses it (Endrei et al., Front. Robot. AI 2025), which states no units (by
    magnitude kg·m², N·m·s/rad, N·m/rad). They have not been checked against the 2017 paper and
    must not be called published values.
    """
    return LinearModel(
        dof_names=DAVIDSON_CHARLES_DOFS,
        mass=np.array(_DC_I, dtype=np.float64),
        damping=np.array(_DC_D, dtype=np.float64),
        stiffness=np.array(_DC_K, dtype=np.float64),
        input_dof="wrist",
        output_dof="wrist",
        description=(
            "7-DOF upper-limb model of Davidson & Charles (Ann Biomed Eng 45:1133, 2017), matrices "
            "as reused by Endrei et al. (Front Robot AI 2025), units not stated there and not "
            "checked against the 2017 paper"
        ),
    )


def davidson_charles_attachment(
    segment: str,
    position_m: float,
    *,
    upper_arm_length_m: float,
    forearm_length_m: float,
) -> Attachment:
    """Lever arms of a TMD on :func:`davidson_charles_7dof`, for an assumed posture.

    Assumed geometry (not given with the matrices): upper arm hanging vertically, elbow at 90°,
    forearm horizontal and forward in neutral rotation (thumb up), so that wrist flexion moves
    the hand medially; the TMD travels medially. ``position_m`` is measured from the segment's
    proximal joint (elbow for "forearm", wrist for "palm"). Per unit angle, a point ``x`` ahead
    of the humeral axis and ``l_u`` below the shoulder moves medially by ``−l_u`` (abduction),
    ``x`` (internal rotation) and ``d`` (wrist flexion, palm points only); it is carried
    vertically by ``x`` (shoulder and elbow flexion) and ``d`` (radial deviation), and forwards
    by ``l_u`` (shoulder flexion). The signs follow the usual clinical conventions, which the
    matrices' source does not state.
    """
    if segment not in ("forearm", "palm"):
        raise AnalysisError(f"expected segment forearm or palm, found {segment!r}")
    if not (math.isfinite(position_m) and position_m >= 0):
        raise AnalysisError(f"expected a position >= 0 m, found {position_m!r}")
    on_palm = segment == "palm"
    x = (forearm_length_m if on_palm else 0.0) + position_m  # ahead of the humeral axis
    d = position_m if on_palm else 0.0
    lu = upper_arm_length_m
    return Attachment(
        normal_m_per_rad=(0.0, -lu, x, 0.0, 0.0, d, 0.0),
        carried_m_per_rad=((x, 0.0, 0.0, x, 0.0, 0.0, d), (lu, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
        segment=segment,
        position_m=position_m,
    )
