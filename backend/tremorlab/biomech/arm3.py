"""The 3-DOF link arm in the vertical plane (Gebai et al., section 3, eqs. 1-8).

Upper arm, forearm and palm (with fingers) as rigid segments with their mass at the centroid and
their own inertia, joined by 1-DOF flexion/extension joints at the shoulder, elbow and wrist.
``θ₁`` is the upper arm's angle above the horizontal, ``θ₂`` and ``θ₃`` the elbow and wrist angles
relative to the segment before (eq. 4's ``sin θ₁``, ``sin(θ₁+θ₂)``, ``sin(θ₁+θ₂+θ₃)``); the
absolute angles are ``φ = S θ`` with ``S`` lower-triangular ones.

Notes
-----
With ``a_ij`` the lever of segment ``j`` in the position of centroid ``i`` (``l_j`` for ``j < i``,
``r_i`` for ``j = i``, 0 after), ``A_jk = Σ_i m_i a_ij a_ik`` and ``b_j = Σ_i m_i a_ij``, the
kinetic and potential energies (eqs. 3-4) are

``T = ½ Σ_jk A_jk cos(φ_j − φ_k) φ̇_j φ̇_k + ½ Σ_j I_j φ̇_j²``,
``U = g Σ_j b_j sin φ_j + ½ Σ_i k_i (θ_i − θ_rest,i)²``,

and Lagrange's equations (eq. 2, Rayleigh function eq. 5) give eq. 6:

``Sᵀ [M_φ(φ) S θ̈ + h(φ, φ̇)] = G(θ) + τ_a − τ_p``, with
``M_φ,jk = A_jk cos(φ_j − φ_k) + δ_jk I_j``, ``h_j = Σ_k A_jk sin(φ_j − φ_k) φ̇_k²``,
``G(θ) = −Sᵀ (g b ∘ cos φ)`` (``G_c V_θ₀`` of eq. 7 at θ₀) and the passive torque of eq. 1
``τ_p,i = ψ (e (θ_i − θ_rest,i) + v θ̇_i)`` (``e = 0.9``, ``v = 0.1`` s, ψ = 10 N·m/rad).

Linearised about a static posture θ₀ (eq. 7): ``M(θ₀) δθ̈ + C δθ̇ + (K + G_k) δθ = δτ`` with the
gravity stiffness ``G_k = −∂G/∂θ = Sᵀ diag(−g b ∘ sin φ₀) S``; the velocity terms are quadratic
and drop out. Eq. 8 is then the frequency response ``(−ω² M + jω C + K + G_k)⁻¹``. A posture
other than the passive equilibrium is held by a constant muscle torque
(:meth:`Arm3.holding_torque`), which the linearisation leaves as a constant.

References
----------
Gebai S., Cumunel G., Hammoud M., Foret G., passive absorber for upper-limb tremor, sections 3-4.
"""

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from tremorlab.biomech.anthropometry import PAPER_ARM, ArmSegments
from tremorlab.biomech.linear import Attachment, FloatArray, LinearModel
from tremorlab.errors import AnalysisError

__all__ = [
    "DOF_NAMES",
    "Arm3",
    "ArmTrajectory",
    "PassiveJoint",
]

DOF_NAMES = ("shoulder", "elbow", "wrist")
GRAVITY_M_S2 = 9.80665
_S = np.tril(np.ones((3, 3)))  # φ = S θ


@dataclass(frozen=True, slots=True)
class PassiveJoint:
    """The passive muscle torque of eq. 1: ``τ_p = ψ (e θ + v θ̇)``.

    Attributes
    ----------
    psi_n_m_per_rad : float, N·m/rad, ψ (10 in the paper, "to neglect the frictional effect")
    elastic_fraction : float, e (0.9): stiffness ``k = ψ e`` (N·m/rad)
    viscous_fraction : float, s, v (0.1): damping ``c = ψ v`` (N·m·s/rad)
    """

    psi_n_m_per_rad: float = 10.0
    elastic_fraction: float = 0.9
    viscous_fraction: float = 0.1

    def __post_init__(self) -> None:
        for label, value in (
            ("psi_n_m_per_rad", self.psi_n_m_per_rad),
            ("elastic_fraction", self.elastic_fraction),
            ("viscous_fraction", self.viscous_fraction),
        ):
            if not (math.isfinite(value) and value >= 0):
                raise AnalysisError(f"passive joint: expected {label} >= 0, found {value!r}")

    @property
    def stiffness_n_m_per_rad(self) -> float:
        return self.psi_n_m_per_rad * self.elastic_fraction

    @property
    def damping_n_m_s_per_rad(self) -> float:
        return self.psi_n_m_per_rad * self.viscous_fraction

    @classmethod
    def from_k_c(cls, stiffness_n_m_per_rad: float, damping_n_m_s_per_rad: float) -> "PassiveJoint":
        """A joint with this stiffness (N·m/rad) and damping (N·m·s/rad), as ψ = k + c."""
        for label, value in (
            ("stiffness", stiffness_n_m_per_rad),
            ("damping", damping_n_m_s_per_rad),
        ):
            if not (math.isfinite(value) and value >= 0):
                raise AnalysisError(f"expected a joint {label} >= 0, found {value!r}")
        psi = stiffness_n_m_per_rad + damping_n_m_s_per_rad
        if psi <= 0:
            return cls(0.0, 0.9, 0.1)
        return cls(psi, stiffness_n_m_per_rad / psi, damping_n_m_s_per_rad / psi)


@dataclass(frozen=True, slots=True)
class ArmTrajectory:
    """A simulated motion: ``t_s`` (n,), ``theta_rad`` (n, 3), ``omega_rad_s`` (n, 3)."""

    t_s: FloatArray
    theta_rad: FloatArray
    omega_rad_s: FloatArray


TorqueFunction = Callable[[float], npt.ArrayLike]


@dataclass(frozen=True)
class Arm3:
    """The 3-DOF arm of Gebai et al. (eqs. 1-8).

    Attributes
    ----------
    segments : ArmSegments
        Winter's tables for 75.4 kg, 1.75 m by default (the paper's 3.77 kg).
    joints : tuple of 3 PassiveJoint
        Eq. 1 at shoulder, elbow, wrist (the same ψ = 10 N·m/rad, 0.9 / 0.1 at each by default).
    rest_angles_rad : (3,) angles where the passive springs are relaxed (eq. 4: 0)
    gravity_m_s2 : float, m/s²
    """

    segments: ArmSegments = PAPER_ARM
    joints: tuple[PassiveJoint, PassiveJoint, PassiveJoint] = (
        PassiveJoint(),
        PassiveJoint(),
        PassiveJoint(),
    )
    rest_angles_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gravity_m_s2: float = GRAVITY_M_S2
    _A: FloatArray = field(init=False, repr=False, compare=False)
    _b: FloatArray = field(init=False, repr=False, compare=False)
    _I: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        segs = self.segments.segments
        m = np.array([s.mass_kg for s in segs])
        lengths = np.array([s.length_m for s in segs])
        a = np.zeros((3, 3))
        for i, s in enumerate(segs):
            a[i, :i] = lengths[:i]
            a[i, i] = s.com_m
        object.__setattr__(self, "_A", np.einsum("i,ij,ik->jk", m, a, a))
        object.__setattr__(self, "_b", m @ a)
        object.__setattr__(self, "_I", np.array([s.inertia_com_kg_m2 for s in segs]))

    @classmethod
    def with_joint(cls, joint: PassiveJoint, segments: ArmSegments = PAPER_ARM) -> "Arm3":
        """The arm with the same passive joint at shoulder, elbow and wrist."""
        return cls(segments=segments, joints=(joint, joint, joint))

    @property
    def stiffness_matrix(self) -> FloatArray:
        """K of eq. 7, N·m/rad (diagonal: ``ψ e`` per joint)."""
        return np.diag([j.stiffness_n_m_per_rad for j in self.joints])

    @property
    def damping_matrix(self) -> FloatArray:
        """C of eq. 7, N·m·s/rad (diagonal: ``ψ v`` per joint)."""
        return np.diag([j.damping_n_m_s_per_rad for j in self.joints])

    # -- the nonlinear model (eq. 6) ----------------------------------------------------------

    def mass_matrix(self, theta_rad: npt.ArrayLike) -> FloatArray:
        """M(θ) of eq. 6, kg·m², (3, 3): ``Sᵀ M_φ(φ) S``."""
        phi = _S @ _vec3(theta_rad, "theta_rad")
        m_phi = self._A * np.cos(phi[:, None] - phi[None, :]) + np.diag(self._I)
        return np.asarray(_S.T @ m_phi @ _S, dtype=np.float64)

    def velocity_torque(self, theta_rad: npt.ArrayLike, omega_rad_s: npt.ArrayLike) -> FloatArray:
        """The centripetal and Coriolis terms ``Sᵀ h`` (N·m), moved to the left of eq. 6."""
        phi = _S @ _vec3(theta_rad, "theta_rad")
        dphi = _S @ _vec3(omega_rad_s, "omega_rad_s")
        h = (self._A * np.sin(phi[:, None] - phi[None, :])) @ dphi**2
        return np.asarray(_S.T @ h, dtype=np.float64)

    def gravity_torque(self, theta_rad: npt.ArrayLike) -> FloatArray:
        """G(θ) of eq. 6, N·m: ``−Sᵀ (g b ∘ cos φ)`` (the generalised weight)."""
        phi = _S @ _vec3(theta_rad, "theta_rad")
        return np.asarray(-_S.T @ (self.gravity_m_s2 * self._b * np.cos(phi)), dtype=np.float64)

    def gravity_stiffness(self, theta_rad: npt.ArrayLike) -> FloatArray:
        """G_k of eq. 7, N·m/rad: ``−∂G/∂θ = Sᵀ diag(−g b ∘ sin φ) S`` (0 with the arm level)."""
        phi = _S @ _vec3(theta_rad, "theta_rad")
        return np.asarray(
            _S.T @ np.diag(-self.gravity_m_s2 * self._b * np.sin(phi)) @ _S, dtype=np.float64
        )

    def passive_torque(self, theta_rad: npt.ArrayLike, omega_rad_s: npt.ArrayLike) -> FloatArray:
        """τ_p of eq. 1, N·m: ``K (θ − θ_rest) + C θ̇``."""
        theta = _vec3(theta_rad, "theta_rad") - np.asarray(self.rest_angles_rad)
        return np.asarray(
            self.stiffness_matrix @ theta + self.damping_matrix @ _vec3(omega_rad_s, "omega"),
            dtype=np.float64,
        )

    def acceleration(
        self,
        theta_rad: npt.ArrayLike,
        omega_rad_s: npt.ArrayLike,
        torque_n_m: npt.ArrayLike = (0.0, 0.0, 0.0),
    ) -> FloatArray:
        """θ̈ (rad/s²) from eq. 6: ``M θ̈ = G + τ_a − τ_p − Sᵀ h``."""
        rhs = (
            self.gravity_torque(theta_rad)
            + _vec3(torque_n_m, "torque_n_m")
            - self.passive_torque(theta_rad, omega_rad_s)
            - self.velocity_torque(theta_rad, omega_rad_s)
        )
        return np.asarray(np.linalg.solve(self.mass_matrix(theta_rad), rhs), dtype=np.float64)

    def energy_j(self, theta_rad: npt.ArrayLike, omega_rad_s: npt.ArrayLike) -> float:
        """Kinetic + gravitational + spring energy, J (conserved without damping or input)."""
        theta = _vec3(theta_rad, "theta_rad")
        omega = _vec3(omega_rad_s, "omega_rad_s")
        phi = _S @ theta
        kinetic = 0.5 * omega @ self.mass_matrix(theta) @ omega
        gravity = self.gravity_m_s2 * float(self._b @ np.sin(phi))
        stretch = theta - np.asarray(self.rest_angles_rad)
        spring = 0.5 * stretch @ self.stiffness_matrix @ stretch
        return float(kinetic + gravity + spring)

    def simulate(
        self,
        t_s: npt.ArrayLike,
        theta0_rad: npt.ArrayLike,
        omega0_rad_s: npt.ArrayLike = (0.0, 0.0, 0.0),
        torque_n_m: TorqueFunction | None = None,
        *,
        rtol: float = 1e-9,
        atol: float = 1e-11,
    ) -> ArmTrajectory:
        """Integrate eq. 6 with ``solve_ivp`` (DOP853), reporting at the times ``t_s`` (s).

        ``torque_n_m(t)`` gives the active joint torques (3,) in N·m; None means none.
        """
        t = np.asarray(t_s, dtype=np.float64)
        if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
            raise AnalysisError(f"expected increasing times t_s (n >= 2), found shape {t.shape}")
        zero = np.zeros(3)

        def rhs(time: float, y: FloatArray) -> FloatArray:
            tau = zero if torque_n_m is None else torque_n_m(time)
            return np.concatenate([y[3:], self.acceleration(y[:3], y[3:], tau)])

        y0 = np.concatenate([_vec3(theta0_rad, "theta0_rad"), _vec3(omega0_rad_s, "omega0")])
        from scipy import integrate  # here: the server imports this package

        sol = integrate.solve_ivp(
            rhs, (float(t[0]), float(t[-1])), y0, method="DOP853", t_eval=t, rtol=rtol, atol=atol
        )
        if not sol.success:
            raise AnalysisError(f"the arm simulation failed: {sol.message}")
        return ArmTrajectory(t, sol.y[:3].T.copy(), sol.y[3:].T.copy())

    # -- statics and the linearisation (eq. 7) ------------------------------------------------

    def holding_torque(self, theta0_rad: npt.ArrayLike) -> FloatArray:
        """The constant muscle torque (N·m) that holds posture θ₀: ``K (θ₀ − θ_rest) − G(θ₀)``."""
        return self.passive_torque(theta0_rad, np.zeros(3)) - self.gravity_torque(theta0_rad)

    def static_equilibrium(
        self,
        torque_n_m: npt.ArrayLike = (0.0, 0.0, 0.0),
        *,
        guess_rad: npt.ArrayLike | None = None,
    ) -> FloatArray:
        """The posture θ₀ (rad) where ``K (θ₀ − θ_rest) = G(θ₀) + τ`` (passive: the arm sags).

        Newton's method on the static balance with the exact Jacobian ``K + G_k``.
        """
        tau = _vec3(torque_n_m, "torque_n_m")
        x0 = np.asarray(self.rest_angles_rad) if guess_rad is None else _vec3(guess_rad, "guess")
        from scipy import optimize  # here: the server imports this package

        sol = optimize.root(
            lambda th: self.gravity_torque(th) + tau - self.passive_torque(th, np.zeros(3)),
            x0,
            jac=lambda th: -(self.stiffness_matrix + self.gravity_stiffness(th)),
            method="hybr",
            tol=1e-13,
        )
        if not sol.success:
            raise AnalysisError(f"no static equilibrium found: {sol.message}")
        return np.asarray(sol.x, dtype=np.float64)

    def linearize(
        self,
        theta0_rad: npt.ArrayLike = (0.0, 0.0, 0.0),
        *,
        description: str | None = None,
    ) -> LinearModel:
        """Eq. 7 about posture θ₀: M(θ₀), C, K + G_k(θ₀) (any θ₀ held by its holding torque).

        The model's input and output are the wrist (torque in N·m, angle in rad).
        """
        theta0 = _vec3(theta0_rad, "theta0_rad")
        deg = ", ".join(f"{math.degrees(v):.1f}" for v in theta0)
        return LinearModel(
            dof_names=DOF_NAMES,
            mass=self.mass_matrix(theta0),
            damping=self.damping_matrix,
            stiffness=self.stiffness_matrix + self.gravity_stiffness(theta0),
            input_dof="wrist",
            output_dof="wrist",
            description=description
            or (
                f"3-DOF vertical-plane arm (Gebai et al. eq. 7), {self.segments.source}, "
                f"linearised at θ₀ = ({deg})°"
            ),
        )

    # -- where a TMD sits ---------------------------------------------------------------------

    def attachment(self, theta0_rad: npt.ArrayLike, segment: str, position_m: float) -> Attachment:
        """Lever arms (m/rad) of a point ``position_m`` from the proximal joint of ``segment``.

        ``normal[j]`` is the point's displacement perpendicular to its segment (in the vertical
        plane, the TMD's direction of travel) per radian of joint ``j``; ``tangential[j]`` along
        the segment. With ``φ`` the absolute angles and ``a_k`` the levers (``l_k`` before the
        host segment, ``position_m`` on it): ``normal_j = Σ_{k=j..s} a_k cos(φ_s − φ_k)``,
        ``tangential_j = Σ_{k=j..s} a_k sin(φ_s − φ_k)``.
        """
        names = {"upper_arm": 0, "forearm": 1, "palm": 2, "hand": 2}
        if segment not in names:
            raise AnalysisError(f"expected segment forearm or palm, found {segment!r}")
        s = names[segment]
        length = self.segments.segments[s].length_m
        if not (math.isfinite(position_m) and 0.0 <= position_m <= length):
            raise AnalysisError(
                f"expected a position on the {segment} between 0 and {length:.3f} m, "
                f"found {position_m!r}"
            )
        phi = _S @ _vec3(theta0_rad, "theta0_rad")
        levers = np.array([seg.length_m for seg in self.segments.segments])
        levers[s] = position_m
        levers[s + 1 :] = 0.0
        per_phi_n = levers * np.cos(phi[s] - phi)  # displacement per unit absolute angle
        per_phi_t = levers * np.sin(phi[s] - phi)
        return Attachment(
            normal_m_per_rad=tuple(float(v) for v in per_phi_n @ _S),
            carried_m_per_rad=(tuple(float(v) for v in per_phi_t @ _S),),
            segment="palm" if s == 2 else segment,
            position_m=position_m,
        )


def _vec3(x: npt.ArrayLike | Sequence[float], name: str) -> FloatArray:
    v = np.asarray(x, dtype=np.float64)
    if v.shape != (3,):
        raise AnalysisError(f"expected {name} of shape (3,), found {v.shape}")
    return v
