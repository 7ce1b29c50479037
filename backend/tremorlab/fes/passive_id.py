"""Passive identification of eq. 5 by the pendulum test (Bó & Poignet, section III-B1).

The relaxed joint is held (hand horizontal, θ = 0) and released; it falls under gravity and
settles. An extended Kalman filter (filterpy) with the paper's state
``[θ̇ θ J B_p K_p K_g]`` (the four parameters as random walks, in units of their starting
values) tracks the measured angle and rate through the dynamics
``J θ̈ = −B_p θ̇ − K_p θ + K_g cos θ``.

What a free pendulum test can and cannot tell: the motion depends only on the ratios
``B_p/J, K_p/J, K_g/J``; scaling all four parameters together changes nothing measurable. From
releases of the bare hand the EKF recovers those ratios, and the absolute values only as well as
the starting value of J is known (:attr:`PassiveIdentification.inertia_observable` is False and
the message says so). A second release with a known mass ``m`` clipped at a known distance ``d``
from the axis (adding ``m d²`` to J and ``m g d`` to K_g) makes the scale observable; with it,
all four parameters are recovered.

The filter starts either from the caller's guess (``start="guess"``, as the paper did with
Lemay & Crago's values) or, by default, from an equation-error least-squares fit
(``J θ̈ + B_p θ̇ + K_p θ − K_g cos θ = 0`` on low-pass filtered data). Convergence is judged
by re-simulating every release with the estimate: the fit is accepted when the RMS angle error
stays within ``tolerance`` times the sensor noise.
"""

import math
import warnings
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
from filterpy.kalman import ExtendedKalmanFilter
from scipy import signal

from tremorlab.errors import AnalysisError
from tremorlab.fes.joint import TABLE_I, WristParams, WristSimulator

__all__ = ["PassiveIdentification", "PendulumTrial", "identify_passive", "simulate_pendulum_test"]

FloatArray = npt.NDArray[np.float64]
G_M_S2 = 9.80665  # standard gravity, as TremorLab's g unit (recordings.units; was 9.81)
NAMES = ("J", "B_p", "K_p", "K_g")


@dataclass(frozen=True, slots=True)
class PendulumTrial:
    """One release of the relaxed joint, sampled at ``fs_hz``.

    Attributes
    ----------
    theta_rad : (n,) array, rad
        Measured angle (0 = hand horizontal, positive = flexion, the way gravity pulls).
    omega_rad_s : (n,) array, rad/s
        Measured angular rate.
    fs_hz : float, Hz
    added_mass_kg, added_mass_distance_m : float
        A known point mass clipped to the hand for this release (0 for the bare hand).
    """

    theta_rad: FloatArray
    omega_rad_s: FloatArray
    fs_hz: float
    added_mass_kg: float = 0.0
    added_mass_distance_m: float = 0.0

    @property
    def added_inertia(self) -> float:
        """``m d²``, kg·m²."""
        return self.added_mass_kg * self.added_mass_distance_m**2

    @property
    def added_gravity_moment(self) -> float:
        """``m g d``, N·m."""
        return self.added_mass_kg * G_M_S2 * self.added_mass_distance_m


@dataclass(frozen=True, slots=True)
class PassiveIdentification:
    """Result of :func:`identify_passive`.

    Attributes
    ----------
    params : WristParams
        The starting parameters with J, B_p, K_p and K_g replaced by the estimates.
    std : dict
        Posterior standard deviation of each estimate (filter's own figure), same units.
    converged : bool
        The re-simulated releases match the measurements within the tolerance.
    inertia_observable : bool
        A release with an added mass was included (otherwise only ratios are identified).
    residual_rms_rad : float, rad
        RMS angle error of the re-simulated releases.
    message : str
        One sentence for the user.
    """

    params: WristParams
    std: dict[str, float]
    converged: bool
    inertia_observable: bool
    residual_rms_rad: float
    message: str


def simulate_pendulum_test(
    params: WristParams = TABLE_I,
    *,
    theta0_rad: float = 0.0,
    duration_s: float = 3.0,
    fs_hz: float = 100.0,
    added_mass_kg: float = 0.0,
    added_mass_distance_m: float = 0.0,
    angle_noise_rad: float = math.radians(0.5),
    rate_noise_rad_s: float = 0.02,
    seed: int = 0,
) -> PendulumTrial:
    """A simulated release of the relaxed joint with white sensor noise (seeded)."""
    m, d = added_mass_kg, added_mass_distance_m
    p = params.with_(J=params.J + m * d * d, K_g=params.K_g + m * G_M_S2 * d, gravity_factor=1.0)
    sim = WristSimulator(p, theta0_rad=theta0_rad)
    n, sub = round(duration_s * fs_hz), 10
    theta, omega = np.empty(n), np.empty(n)
    theta[0], omega[0] = sim.theta, sim.omega
    for i in range(1, n):
        for _ in range(sub):
            sim.step(1.0 / fs_hz / sub)
        theta[i], omega[i] = sim.theta, sim.omega
    rng = np.random.default_rng(seed)
    return PendulumTrial(
        theta + rng.normal(0.0, angle_noise_rad, n),
        omega + rng.normal(0.0, rate_noise_rad_s, n),
        float(fs_hz),
        float(m),
        float(d),
    )


def _rk4(
    th: float, om: float, prm: FloatArray, trial: PendulumTrial, dt: float
) -> tuple[float, float]:
    J, B, K, Kg = (float(v) for v in prm)
    Jt, Kgt = J + trial.added_inertia, Kg + trial.added_gravity_moment

    def acc(t: float, w: float) -> float:
        return (-B * w - K * t + Kgt * math.cos(t)) / Jt

    k1t, k1w = om, acc(th, om)
    k2t, k2w = om + 0.5 * dt * k1w, acc(th + 0.5 * dt * k1t, om + 0.5 * dt * k1w)
    k3t, k3w = om + 0.5 * dt * k2w, acc(th + 0.5 * dt * k2t, om + 0.5 * dt * k2w)
    k4t, k4w = om + dt * k3w, acc(th + dt * k3t, om + dt * k3w)
    return (
        th + dt / 6 * (k1t + 2 * k2t + 2 * k3t + k4t),
        om + dt / 6 * (k1w + 2 * k2w + 2 * k3w + k4w),
    )


class _PendulumEKF(ExtendedKalmanFilter):  # type: ignore[misc]
    """State ``[θ̇, θ, J/J0, B_p/B0, K_p/K0, K_g/Kg0]``; the prediction integrates eq. 5."""

    x: FloatArray

    def __init__(self, scale: FloatArray) -> None:
        super().__init__(dim_x=6, dim_z=2)
        self.scale = scale
        self.trial: PendulumTrial | None = None
        self.dt = 0.01

    def move(self, x: FloatArray) -> FloatArray:
        trial = self.trial
        if trial is None:
            raise AnalysisError("the pendulum filter has no release to follow")
        prm = np.maximum(x[2:], 1e-6) * self.scale
        th, om = _rk4(float(x[1]), float(x[0]), prm, trial, self.dt)
        out = x.copy()
        out[0], out[1] = om, th
        return out

    def predict_x(self, u: object = 0) -> None:
        x = self.x.reshape(-1)
        f0 = self.move(x)
        F = np.empty((6, 6))
        for j in range(6):  # Jacobian of the RK4 step by forward differences
            h = 1e-6 * max(1.0, abs(x[j]))
            xp = x.copy()
            xp[j] += h
            F[:, j] = (self.move(xp) - f0) / h
        self.F = F
        self.x = f0.reshape(self.x.shape)


H = np.array([[0.0, 1.0, 0, 0, 0, 0], [1.0, 0.0, 0, 0, 0, 0]])  # z = [θ, θ̇]


def _equation_error(trials: list[PendulumTrial], j_guess: float) -> FloatArray | None:
    """Least squares on ``J θ̈ + B θ̇ + K θ − K_g cos θ = −ΔJ θ̈ + ΔK_g cos θ``."""
    rows, rhs = [], []
    for tr in trials:
        sos = signal.butter(4, min(8.0, 0.4 * tr.fs_hz), fs=tr.fs_hz, output="sos")
        w = signal.sosfiltfilt(sos, tr.omega_rad_s)
        th = signal.sosfiltfilt(sos, tr.theta_rad)
        a = np.gradient(w, 1.0 / tr.fs_hz)
        rows.append(np.column_stack([a, w, th, -np.cos(th)]))
        rhs.append(-tr.added_inertia * a + tr.added_gravity_moment * np.cos(th))
    A, y = np.vstack(rows), np.concatenate(rhs)
    if not np.any(y):  # homogeneous: only ratios, fix J
        sol = np.linalg.lstsq(A[:, 1:], -j_guess * A[:, 0], rcond=None)[0]
        est = np.concatenate([[j_guess], sol])
    else:
        est = np.linalg.lstsq(A, y, rcond=None)[0]
    return est if np.all(np.isfinite(est)) and np.all(est > 0) else None


def _residual_rms(trials: list[PendulumTrial], prm: FloatArray) -> float:
    sq, n = 0.0, 0
    for tr in trials:
        th, om, dt = float(tr.theta_rad[0]), float(tr.omega_rad_s[0]), 1.0 / tr.fs_hz
        for i in range(1, tr.theta_rad.size):
            for _ in range(4):
                th, om = _rk4(th, om, prm, tr, dt / 4)
            if not math.isfinite(th) or abs(th) > 10:
                return math.inf
            sq += (th - float(tr.theta_rad[i])) ** 2
            n += 1
    return math.sqrt(sq / max(n, 1))


def identify_passive(
    trials: list[PendulumTrial],
    initial_guess: WristParams = TABLE_I,
    *,
    start: Literal["equation_error", "guess"] = "equation_error",
    angle_noise_rad: float = math.radians(0.5),
    rate_noise_rad_s: float = 0.02,
    initial_rel_std: float = 0.5,
    tolerance: float = 2.0,
) -> PassiveIdentification:
    """Estimate J, B_p, K_p, K_g from pendulum releases (see the module docstring).

    Parameters
    ----------
    trials : list of PendulumTrial
        One or more releases; include one with an added mass to make J observable.
    initial_guess : WristParams
        Starting values (and, without an added-mass release, the J that sets the scale).
    start : "equation_error" or "guess"
        Start the filter from a least-squares fit (default) or from ``initial_guess``.
    angle_noise_rad, rate_noise_rad_s : float
        Sensor noise standard deviations (the filter's R; the acceptance scale).
    initial_rel_std : float
        Relative standard deviation of the starting parameters.
    tolerance : float
        Accept when the re-simulated RMS angle error is at most this many noise deviations.

    Raises
    ------
    AnalysisError
        If no trial is given or a trial's arrays differ in length or hold fewer than 50 samples.
    """
    if not trials:
        raise AnalysisError("the pendulum identification needs at least one release")
    for tr in trials:
        if tr.theta_rad.shape != tr.omega_rad_s.shape or tr.theta_rad.size < 50:
            raise AnalysisError(
                "each pendulum release needs matching angle and rate arrays of at least 50 "
                f"samples, not {tr.theta_rad.shape} and {tr.omega_rad_s.shape}"
            )
    observable = any(tr.added_inertia > 0 for tr in trials)
    guess = np.array([getattr(initial_guess, n) for n in NAMES], dtype=np.float64)
    started_from = "your initial guess"
    if start == "equation_error":
        ls = _equation_error(trials, float(guess[0]))
        if ls is not None:
            guess, started_from = ls, "an equation-error fit"
    ekf = _PendulumEKF(guess)
    ekf.x = np.array([0.0, 0.0, 1.0, 1.0, 1.0, 1.0])
    j_std = initial_rel_std if observable else min(initial_rel_std, 0.05)
    ekf.P = np.diag([0.1, 0.01, j_std**2, *([initial_rel_std**2] * 3)])
    ekf.R = np.diag([angle_noise_rad**2, rate_noise_rad_s**2])
    diverged = False
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a diverging filter is reported below, not warned about
        for tr in trials:
            ekf.trial, ekf.dt = tr, 1.0 / tr.fs_hz
            ekf.Q = np.diag([1e-4 * ekf.dt, 1e-8, 1e-9, 1e-9, 1e-9, 1e-9])
            ekf.x[0], ekf.x[1] = tr.omega_rad_s[0], tr.theta_rad[0]  # each release starts afresh
            ekf.P[:2, :] = 0.0
            ekf.P[:, :2] = 0.0
            ekf.P[0, 0], ekf.P[1, 1] = rate_noise_rad_s**2, angle_noise_rad**2
            for k in range(tr.theta_rad.size):
                z = np.array([tr.theta_rad[k], tr.omega_rad_s[k]])
                try:
                    if k > 0:
                        ekf.predict()
                    ekf.update(z, HJacobian=lambda _x: H, Hx=lambda x: H @ x)
                except (ValueError, np.linalg.LinAlgError):
                    diverged = True
                    break
                ekf.x[2:] = np.clip(ekf.x[2:], 1e-3, 1e3)
                if not (np.all(np.isfinite(ekf.x)) and np.all(np.isfinite(ekf.P))):
                    diverged = True
                    break
            if diverged:
                break
    rel = np.asarray(ekf.x[2:], dtype=np.float64)
    est = rel * guess
    std = np.sqrt(np.clip(np.diag(ekf.P)[2:], 0.0, None)) * guess
    rms = math.inf if diverged else _residual_rms(trials, est)
    converged = bool(np.all(np.isfinite(est)) and rms <= tolerance * angle_noise_rad)
    params = initial_guess.with_(**{n: float(v) for n, v in zip(NAMES, est, strict=True)})
    if diverged:
        message = (
            f"the pendulum identification did not converge from {started_from}: the filter "
            "diverged (try the default equation-error start or a closer guess)"
        )
    elif not converged:
        message = (
            f"the pendulum identification did not converge from {started_from}: the "
            f"re-simulated releases miss the measured angle by {math.degrees(rms):.2g}° RMS, "
            f"more than {tolerance:g} × the {math.degrees(angle_noise_rad):.2g}° sensor noise"
        )
    elif observable:
        message = (
            f"pendulum identification converged (from {started_from}; re-simulated RMS error "
            f"{math.degrees(rms):.2g}°)"
        )
    else:
        message = (
            f"pendulum identification converged for the ratios B_p/J, K_p/J, K_g/J "
            f"(re-simulated RMS error {math.degrees(rms):.2g}°); a free release cannot identify J, "
            f"so all four values carry the error of the starting J = {guess[0]:.3g} kg·m² "
            "(add a release with a known mass to identify it)"
        )
    return PassiveIdentification(
        params=params,
        std={n: float(s) for n, s in zip(NAMES, std, strict=True)},
        converged=converged,
        inertia_observable=observable,
        residual_rms_rad=float(rms),
        message=message,
    )
