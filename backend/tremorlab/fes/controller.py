"""The co-contraction stiffness controller of Bó & Poignet (section IV), per patient.

A PI regulator whose error is the tracker's tremor power P itself (normalised by a reference
power, so the gains are dimensionless), with anti-windup by integrator clamping (the actuator
saturates at physiological and comfort limits). The controlled input is the flexor's ``u_f``;
the extensor follows eq. 7, ``u_e = (M_f / M_e) u_f``, for zero net torque. Both stay in [0, 1],
so ``u_f`` saturates at ``min(1, M_e / M_f)``: with Table I (M_f > M_e) the extensor reaches 1
when the flexor is at 0.358, and that is where the flexor input saturates. Pulse widths follow
eq. 8 with the current fixed per channel, at the patient's fixed frequency (30 Hz by default,
as in the paper).

Two rules complete the regulator:

- Suspension (paper): P is never negative, so a plain PI would keep stimulating after the
  tremor stops. Stimulation is suspended while P stays below ``off_threshold`` for
  ``suspend_after_s``, and resumes above ``on_threshold`` (hysteresis).
- Back-off (ours): eq. 5 says stiffness alone can *raise* a tremor above the joint's natural
  frequency. The controller therefore compares the mean P over the last ``eval_s`` of each
  stimulation episode (after ``settle_s``) with the mean P over the ``baseline_s`` before it;
  if stimulation made the tremor worse by more than ``worsen_margin``, it stops, holds off for
  ``hold_s``, and retries with its ceiling scaled by ``backoff_factor``; after ``max_retries``
  retries it locks out for the session. Every such decision is in :attr:`events`.
"""

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

from tremorlab.errors import ConfigError
from tremorlab.fes.joint import TABLE_I
from tremorlab.fes.stimulation import ActivationMapping, MuscleChannel, StimulationCommand

__all__ = [
    "ControlOutput",
    "ControllerEvent",
    "ControllerState",
    "PatientConfig",
    "StiffnessController",
]

ControllerState = Literal["suspended", "stimulating", "holding", "locked_out"]


@dataclass(frozen=True, slots=True)
class PatientConfig:
    """Everything the controller needs for one patient (all configurable).

    Attributes
    ----------
    flexor, extensor : MuscleChannel
        Channel, fixed current (mA) and eq. 8 pulse-width range (µs) of each muscle.
    M_f, M_e : float, N·m
        Maximum moments from the active identification (eq. 7 uses their ratio).
    frequency_hz : float, Hz
        Stimulation frequency (30 Hz in the paper).
    power_ref : float, signal unit²
        Tremor power that normalises the PI error ``e = P / power_ref``.
    kp, ki : float
        Proportional gain (per unit e) and integral gain (per unit e per second).
    u_ceiling : float in (0, 1]
        Fraction of the largest zero-torque co-contraction the controller may use.
    on_threshold, off_threshold : float, signal unit²
        Stimulation starts when P exceeds ``on_threshold``; it is suspended after P stayed
        below ``off_threshold`` for ``suspend_after_s`` seconds.
    settle_s, baseline_s, eval_s : float, s
        Tracker settling time after a change of stimulation, length of the pre-stimulation
        baseline of P, and length of the window compared with it.
    worsen_margin : float
        Relative rise of P with stimulation that counts as "worse" (0.1 = 10%).
    hold_s, backoff_factor, max_retries
        Back-off: time without stimulation, ceiling scaling per retry, retries before lock-out.
    """

    flexor: MuscleChannel = field(default_factory=lambda: MuscleChannel(1, 20.0, 100.0, 400.0))
    extensor: MuscleChannel = field(default_factory=lambda: MuscleChannel(2, 20.0, 100.0, 400.0))
    M_f: float = TABLE_I.M_f
    M_e: float = TABLE_I.M_e
    frequency_hz: float = 30.0
    power_ref: float = 0.1
    kp: float = 0.05
    ki: float = 0.5
    u_ceiling: float = 1.0
    on_threshold: float = 0.02
    off_threshold: float = 0.01
    suspend_after_s: float = 0.5
    settle_s: float = 2.0
    baseline_s: float = 3.0
    eval_s: float = 3.0
    worsen_margin: float = 0.10
    hold_s: float = 5.0
    backoff_factor: float = 0.5
    max_retries: int = 1

    def __post_init__(self) -> None:
        if not (self.M_f > 0 and self.M_e > 0):
            raise ConfigError(f"M_f and M_e must be positive, not {self.M_f} and {self.M_e}")
        if not 0 < self.u_ceiling <= 1:
            raise ConfigError(f"u_ceiling must be in (0, 1], not {self.u_ceiling}")
        if self.off_threshold > self.on_threshold:
            raise ConfigError(
                f"off_threshold ({self.off_threshold}) must not exceed on_threshold "
                f"({self.on_threshold})"
            )
        if self.power_ref <= 0:
            raise ConfigError(f"power_ref must be positive, not {self.power_ref}")
        if self.flexor.channel == self.extensor.channel:
            raise ConfigError(f"flexor and extensor share channel {self.flexor.channel}")

    @property
    def antagonist_ratio(self) -> float:
        """Eq. 7: ``u_e / u_f = M_f / M_e``."""
        return self.M_f / self.M_e

    @property
    def u_f_max(self) -> float:
        """The largest ``u_f`` with ``u_e = (M_f / M_e) u_f ≤ 1``: ``min(1, M_e / M_f)``."""
        return min(1.0, self.M_e / self.M_f)

    @property
    def mapping(self) -> ActivationMapping:
        return ActivationMapping(self.flexor, self.extensor)


@dataclass(frozen=True, slots=True)
class ControllerEvent:
    time_s: float
    kind: str  # "start", "suspend", "back_off", "lock_out", "retry", "invalid_power"
    message: str


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """The controller's decision for one loop step."""

    u_f: float
    u_e: float
    command: StimulationCommand
    state: ControllerState


class StiffnessController:
    """PI co-contraction controller with suspension and back-off (see the module docstring).

    Call :meth:`step` once per loop iteration with the tracker's tremor power and the time.
    """

    def __init__(self, config: PatientConfig) -> None:
        self.config = config
        self.events: list[ControllerEvent] = []
        self.reset()

    def reset(self) -> None:
        """Back to the initial state: suspended, no history, full ceiling, no retries used."""
        self.state: ControllerState = "suspended"
        self.integral = 0.0
        self.ceiling = self.config.u_ceiling
        self.retries = 0
        self._since = math.nan  # time the current state began
        self._below_since = math.nan
        self._history: deque[tuple[float, float]] = deque()
        self._baseline = math.nan
        self._last_t = math.nan

    # -- helpers -----------------------------------------------------------------------------
    def _enter(self, state: ControllerState, t: float) -> None:
        self.state = state
        self._since = t
        self._history.clear()
        self._below_since = math.nan
        self.integral = 0.0

    def _mean_since(self, t0: float) -> float:
        vals = [p for (t, p) in self._history if t >= t0]
        return sum(vals) / len(vals) if vals else math.nan

    def _output(self, u_f: float) -> ControlOutput:
        u_f = min(max(u_f, 0.0), self.config.u_f_max)
        u_e = min(self.config.antagonist_ratio * u_f, 1.0)  # eq. 7
        return ControlOutput(u_f, u_e, self.config.mapping.command(u_f, u_e), self.state)

    # -- the loop ----------------------------------------------------------------------------
    def step(self, tremor_power: float, time_s: float) -> ControlOutput:
        """One loop iteration: tremor power P (signal unit²) at ``time_s`` (s) -> inputs."""
        c = self.config
        t = float(time_s)
        dt = 0.0 if math.isnan(self._last_t) else max(t - self._last_t, 0.0)
        self._last_t = t
        if math.isnan(self._since):
            self._since = t
        p = float(tremor_power)
        if not math.isfinite(p) or p < 0:
            if self.state == "stimulating":
                self.events.append(ControllerEvent(t, "invalid_power", f"P = {p}: suspended"))
                self._enter("suspended", t)
            return self._output(0.0)
        self._history.append((t, p))
        horizon = c.settle_s + max(c.baseline_s, c.eval_s) + 1.0
        while self._history and self._history[0][0] < t - horizon:
            self._history.popleft()

        if self.state == "locked_out":
            return self._output(0.0)
        if self.state == "holding":
            if t - self._since >= c.hold_s:
                self._enter("suspended", t)
            return self._output(0.0)
        if self.state == "suspended":
            ready = t - self._since >= c.settle_s + c.baseline_s
            if ready and p > c.on_threshold:
                self._baseline = self._mean_since(t - c.baseline_s)
                self._enter("stimulating", t)
                self._history.append((t, p))
                self.events.append(
                    ControllerEvent(t, "start", f"P = {p:.3g} above {c.on_threshold:.3g}")
                )
            else:
                return self._output(0.0)

        # stimulating: the suspension rule of the paper
        if p < c.off_threshold:
            if math.isnan(self._below_since):
                self._below_since = t
            if t - self._below_since >= c.suspend_after_s:
                self.events.append(ControllerEvent(t, "suspend", f"P below {c.off_threshold:.3g}"))
                self._enter("suspended", t)
                return self._output(0.0)
        else:
            self._below_since = math.nan

        # the back-off rule: did stimulation make the tremor worse than its baseline?
        if t - self._since >= c.settle_s + c.eval_s and self._baseline > 0:
            ratio = self._mean_since(t - c.eval_s) / self._baseline
            if ratio > 1.0 + c.worsen_margin:
                if self.retries >= c.max_retries:
                    self.events.append(
                        ControllerEvent(
                            t, "lock_out", f"P {ratio:.2f}x its baseline with stimulation again"
                        )
                    )
                    self._enter("locked_out", t)
                else:
                    self.retries += 1
                    self.ceiling *= c.backoff_factor
                    self.events.append(
                        ControllerEvent(
                            t,
                            "back_off",
                            f"P {ratio:.2f}x its baseline with stimulation: off for "
                            f"{c.hold_s:g} s, ceiling now {self.ceiling:.2f}",
                        )
                    )
                    self._enter("holding", t)
                return self._output(0.0)

        # PI on e = P / P_ref with integrator clamping (anti-windup)
        u_max = c.u_f_max * self.ceiling
        e = p / c.power_ref
        self.integral = min(max(self.integral + c.ki * e * dt, 0.0), u_max)
        return self._output(min(c.kp * e + self.integral, u_max))
