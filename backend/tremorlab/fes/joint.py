"""The wrist joint actuated by a pair of FES-driven antagonist muscles (Bó & Poignet, eq. 5).

``J θ̈ = −B_p θ̇ − K_p θ + g K_g cos θ + M_f u_f − M_e u_e − K_a (u_f + u_e) θ``
``       − B_a (u_f + u_e) θ̇ + τ``

- θ (rad) is the flexion angle, θ̇ (rad/s) its rate; u_f, u_e in [0, 1] are the normalised
  stimulation inputs of the flexor and extensor; τ (N·m) is any external torque (a tremor torque).
- ``model="stiffness"`` is eq. 5 as published (``B_a = 0``): co-contraction adds stiffness only.
  ``model="impedance"`` adds the activation-dependent damping ``B_a (u_f + u_e) θ̇`` that Hogan's
  impedance view (the paper's ref. 10) expects co-contraction to bring with it.
- ``g`` (``gravity_factor``) scales the gravity moment: 1 with the joint's plane of motion
  vertical, as eq. 5 is written; 0 with the joint axis parallel to gravity, as in the paper's
  active identification (the moment then vanishes).

Table I (subject A) is the default. SI units throughout: kg·m², N·m·s/rad, N·m/rad, N·m.
"""

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
import numpy.typing as npt

__all__ = [
    "TABLE_I",
    "JointModel",
    "WristParams",
    "WristSimulator",
    "equilibrium_angle_rad",
    "frequency_response",
    "linear_stiffness",
    "natural_frequency_hz",
]

JointModel = Literal["stiffness", "impedance"]
FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class WristParams:
    """Parameters of eq. 5 (Table I of Bó & Poignet by default, subject A).

    Attributes
    ----------
    J : kg·m², inertia about the flexion axis
    B_p : N·m·s/rad, passive damping
    K_p : N·m/rad, passive stiffness
    K_g : N·m, maximum gravity moment
    M_f, M_e : N·m, maximum flexor / extensor moments
    K_a : N·m/rad per unit of (u_f + u_e), active (co-contraction) stiffness
    B_a : N·m·s/rad per unit of (u_f + u_e), active damping (``model="impedance"`` only)
    model : "stiffness" (eq. 5 as published) or "impedance" (with ``B_a``)
    gravity_factor : scale of the gravity moment, 0 (axis parallel to gravity) to 1
    """

    J: float = 0.0022
    B_p: float = 0.020
    K_p: float = 0.107
    K_g: float = 0.238
    M_f: float = 0.282
    M_e: float = 0.101
    K_a: float = 0.357
    B_a: float = 0.0
    model: JointModel = "stiffness"
    gravity_factor: float = 1.0

    @property
    def active_damping(self) -> float:
        """``B_a`` where the model uses it, else 0 (N·m·s/rad per unit activation)."""
        return self.B_a if self.model == "impedance" else 0.0

    def with_(self, **changes: float | str) -> "WristParams":
        return replace(self, **changes)  # type: ignore[arg-type]


TABLE_I = WristParams()


def acceleration(
    p: WristParams, theta: float, omega: float, u_f: float, u_e: float, torque: float = 0.0
) -> float:
    """θ̈ (rad/s²) of eq. 5 at angle ``theta`` (rad), rate ``omega`` (rad/s)."""
    activation = u_f + u_e
    moment = (
        -p.B_p * omega
        - p.K_p * theta
        + p.gravity_factor * p.K_g * math.cos(theta)
        + p.M_f * u_f
        - p.M_e * u_e
        - p.K_a * activation * theta
        - p.active_damping * activation * omega
        + torque
    )
    return moment / p.J


def equilibrium_angle_rad(p: WristParams, u_f: float = 0.0, u_e: float = 0.0) -> float:
    """The static angle: ``−(K_p + K_a a) θ + g K_g cos θ + M_f u_f − M_e u_e = 0``, a = u_f + u_e.

    Solved with Brent's method on [−π/2, π/2]. Without gravity, or with net moments that keep
    the root in (0, π/2] (where the moment strictly decreases), the root is unique; a strong
    extensor against gravity can give several, and one of them is returned.
    """
    k = p.K_p + p.K_a * (u_f + u_e)
    net = p.M_f * u_f - p.M_e * u_e

    def moment(theta: float) -> float:
        return -k * theta + p.gravity_factor * p.K_g * math.cos(theta) + net

    lo, hi = -math.pi / 2, math.pi / 2
    if moment(lo) * moment(hi) > 0:
        return lo if moment(lo) < 0 else hi
    from scipy import optimize  # here: the controller and the virtual wrist import this module

    return float(optimize.brentq(moment, lo, hi, xtol=1e-12))


def linear_stiffness(p: WristParams, activation: float = 0.0, theta0_rad: float = 0.0) -> float:
    """Stiffness (N·m/rad) of eq. 5 linearised at ``theta0_rad``: ``K_p + K_a a + g K_g sin θ0``."""
    return p.K_p + p.K_a * activation + p.gravity_factor * p.K_g * math.sin(theta0_rad)


def natural_frequency_hz(p: WristParams, activation: float = 0.0, theta0_rad: float = 0.0) -> float:
    """Undamped natural frequency ``sqrt(K / J) / 2π`` of the linearised joint, Hz.

    With Table I and no gravity moment: 1.11 Hz relaxed; 2.6 Hz at full co-contraction
    (``u_f = 0.358``, ``u_e = (M_f / M_e) u_f = 1``, a = 1.358).
    """
    k = linear_stiffness(p, activation, theta0_rad)
    return math.sqrt(max(k, 0.0) / p.J) / (2 * math.pi)


def frequency_response(
    p: WristParams,
    frequency_hz: npt.ArrayLike,
    activation: float = 0.0,
    theta0_rad: float = 0.0,
) -> npt.NDArray[np.complex128]:
    """θ/τ (rad/N·m) of the linearised joint: ``1 / (K − J ω² + j ω (B_p + B_a a))``, vectorised."""
    w = 2 * np.pi * np.asarray(frequency_hz, dtype=np.float64)
    k = linear_stiffness(p, activation, theta0_rad)
    b = p.B_p + p.active_damping * activation
    return np.asarray(1.0 / (k - p.J * w**2 + 1j * w * b), dtype=np.complex128)


class WristSimulator:
    """Integrates eq. 5 with fixed-step fourth-order Runge-Kutta.

    Inputs are held constant over a step (zero-order hold, as a stimulator updates them). With
    Table I the stiffest joint (K ≈ 0.59 N·m/rad) has a period of 0.38 s, so steps up to a few ms
    are accurate; the virtual patient steps at its sensor rate.

    Parameters
    ----------
    params : WristParams
    theta0_rad : float, optional
        Initial angle; default the relaxed equilibrium.
    """

    def __init__(self, params: WristParams = TABLE_I, *, theta0_rad: float | None = None) -> None:
        self.params = params
        self.theta = equilibrium_angle_rad(params) if theta0_rad is None else float(theta0_rad)
        self.omega = 0.0
        self.alpha = 0.0  # last angular acceleration, rad/s²

    def step(self, dt_s: float, u_f: float = 0.0, u_e: float = 0.0, torque: float = 0.0) -> None:
        """Advance by ``dt_s`` seconds with inputs held over the step."""
        p = self.params
        th, om = self.theta, self.omega
        k1t, k1o = om, acceleration(p, th, om, u_f, u_e, torque)
        k2t, k2o = (
            om + 0.5 * dt_s * k1o,
            acceleration(p, th + 0.5 * dt_s * k1t, om + 0.5 * dt_s * k1o, u_f, u_e, torque),
        )
        k3t, k3o = (
            om + 0.5 * dt_s * k2o,
            acceleration(p, th + 0.5 * dt_s * k2t, om + 0.5 * dt_s * k2o, u_f, u_e, torque),
        )
        k4t, k4o = (
            om + dt_s * k3o,
            acceleration(p, th + dt_s * k3t, om + dt_s * k3o, u_f, u_e, torque),
        )
        self.theta = th + dt_s / 6.0 * (k1t + 2 * k2t + 2 * k3t + k4t)
        self.omega = om + dt_s / 6.0 * (k1o + 2 * k2o + 2 * k3o + k4o)
        self.alpha = acceleration(p, self.theta, self.omega, u_f, u_e, torque)

    def run(
        self,
        dt_s: float,
        torque: npt.ArrayLike,
        u_f: npt.ArrayLike | float = 0.0,
        u_e: npt.ArrayLike | float = 0.0,
    ) -> tuple[FloatArray, FloatArray]:
        """Simulate a whole input sequence: ``(theta (n,), omega (n,))`` after each step."""
        tau = np.asarray(torque, dtype=np.float64).reshape(-1)
        n = tau.size
        uf = np.broadcast_to(np.asarray(u_f, dtype=np.float64), (n,))
        ue = np.broadcast_to(np.asarray(u_e, dtype=np.float64), (n,))
        theta = np.empty(n)
        omega = np.empty(n)
        for i in range(n):
            self.step(dt_s, float(uf[i]), float(ue[i]), float(tau[i]))
            theta[i], omega[i] = self.theta, self.omega
        return theta, omega
