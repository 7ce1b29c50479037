"""Closed-loop FES simulation: a virtual wrist with a 4 Hz tremor, a tracker, the controller, the
safety layer and a simulated stimulator, in the paper's protocol (section V).

Per sample (the loop rate, 50 Hz as in the paper):

1. the wrist of eq. 5 (:class:`~tremorlab.fes.joint.WristSimulator`, ``physics_substeps`` RK4
   steps per sample) moves under the tremor torque ``A sin(2π f t)`` (f = 4 Hz, the paper's
   induced tremor), a light voluntary torque (sines at 0.3 and 0.5 Hz) and the stimulation
   inputs currently applied;
2. a gyroscope measures θ̇ with white noise;
3. the tracker (any :class:`~tremorlab.tracking.base.Tracker`, built by ``tracker_factory``)
   updates the tremor power P;
4. the controller turns P into a command, the safety layer (clocked by simulation time) limits
   it, and the :class:`~tremorlab.fes.stimulators.simulated.SimulatedStimulator` quantises it
   and maps it back to ``(u_f, u_e)`` by the inverse of eq. 8 for the next interval.

Each case is run twice with the same seed, without and with stimulation, and compared over the
same window: attenuation of the tracker's mean P, attenuation of the PSD power of the measured
rate within ±1 Hz of the tremor frequency (the spectral method of Elble et al. 1996, which the
paper adapted; at one frequency the ratio is the same for rate and acceleration), and the shift
of the mean joint angle (the residual torque of imperfect co-contraction). The tremor torque has
zero mean: the paper induced tremor through flexors only, whose mean torque a stiffer joint would
also hold back, which would hide the residual-torque shift this measure is about.

The gravity moment is off by default (``gravity_factor = 0``, the axis parallel to gravity as in
the paper's identification): eq. 5's co-contraction stiffness acts about θ = 0, so with gravity a
stiffer joint sits at a different angle even at zero net muscle torque (tens of degrees with
Table I), which is not residual torque either.
"""

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
import numpy.typing as npt

from tremorlab.errors import AnalysisError
from tremorlab.fes.active_id import identify_active, simulate_active_test
from tremorlab.fes.controller import ControllerEvent, PatientConfig, StiffnessController
from tremorlab.fes.joint import TABLE_I, WristParams, WristSimulator
from tremorlab.fes.safety import SafetyConfig, SafetyLayer
from tremorlab.fes.stimulators.simulated import SimulatedStimulator
from tremorlab.signals import band_power, welch_psd
from tremorlab.tracking.base import Tracker

__all__ = [
    "PAPER_TABLE_II",
    "CaseResult",
    "TrialResult",
    "TrialSetup",
    "run_cases",
    "run_trial",
    "simulate_case",
]

FloatArray = npt.NDArray[np.float64]
TrackerFactory = Callable[[float], Tracker]

#: Bó & Poignet, Table II: attenuation (%) by the tracker's P [6] and the spectral method [14]
PAPER_TABLE_II = {"high": (85.79, 70.87), "low": (49.75, 73.86)}
#: tremor torque amplitudes of the two cases, N·m (ours: about 4.2° and 1.3° of tremor at 4 Hz)
AMPLITUDES_N_M = {"high": 0.10, "low": 0.03}


@dataclass(frozen=True, slots=True)
class TrialSetup:
    """The virtual patient and the trial protocol (SI units)."""

    params: WristParams = field(default_factory=lambda: TABLE_I.with_(gravity_factor=0.0))
    tremor_frequency_hz: float = 4.0
    tremor_torque_n_m: float = AMPLITUDES_N_M["high"]
    voluntary_torque_n_m: float = 0.004
    duration_s: float = 40.0
    window_start_s: float = 10.0
    fs_hz: float = 50.0
    physics_substeps: int = 10
    rate_noise_rad_s: float = 0.02
    seed: int = 0


@dataclass(frozen=True, slots=True)
class TrialResult:
    """One trial's time series (``(n,)`` arrays at ``fs_hz``) and what the loop decided."""

    time_s: FloatArray
    theta_rad: FloatArray
    omega_measured_rad_s: FloatArray
    tremor_power: FloatArray
    u_f: FloatArray
    u_e: FloatArray
    fs_hz: float
    controller_events: tuple[ControllerEvent, ...] = ()
    safety_state: str = ""
    safety_stop_reason: str = ""


class _Patient:
    """The virtual wrist's stimulation input (what the SimulatedStimulator drives)."""

    def __init__(self) -> None:
        self.u_f = 0.0
        self.u_e = 0.0

    def set_stimulation(self, u_f: float, u_e: float) -> None:
        self.u_f, self.u_e = float(u_f), float(u_e)


def run_trial(
    setup: TrialSetup,
    tracker_factory: TrackerFactory,
    patient: PatientConfig | None = None,
    *,
    safety_options: dict[str, float] | None = None,
) -> TrialResult:
    """Run one trial; without ``patient`` there is no stimulation."""
    fs, n = setup.fs_hz, round(setup.duration_s * setup.fs_hz)
    dt = 1.0 / fs
    sim = WristSimulator(setup.params, theta0_rad=0.0)
    tracker = tracker_factory(fs)
    rng = np.random.default_rng(setup.seed)
    phase = rng.uniform(0, 2 * math.pi, 3)
    now = [0.0]
    target = _Patient()
    controller = safety = None
    if patient is not None:
        controller = StiffnessController(patient)
        stim = SimulatedStimulator(target, patient.mapping, clock=lambda: now[0])
        safety = SafetyLayer(
            stim,
            SafetyConfig.for_patient(patient, site=None, **(safety_options or {})),
            clock=lambda: now[0],
        )
        safety.arm(reason="simulated trial")
    w = 2 * math.pi * setup.tremor_frequency_hz
    out = {k: np.empty(n) for k in ("theta", "omega", "p", "uf", "ue")}
    for k in range(n):
        for j in range(setup.physics_substeps):
            t = (k + j / setup.physics_substeps) * dt
            tau = setup.tremor_torque_n_m * math.sin(
                w * t + phase[0]
            ) + setup.voluntary_torque_n_m * (
                math.sin(2 * math.pi * 0.3 * t + phase[1])
                + math.sin(2 * math.pi * 0.5 * t + phase[2])
            )
            sim.step(dt / setup.physics_substeps, target.u_f, target.u_e, tau)
        now[0] = (k + 1) * dt
        omega = sim.omega + float(rng.normal(0.0, setup.rate_noise_rad_s))
        est = tracker.step(omega)
        if controller is not None and safety is not None:
            decision = controller.step(est.tremor_power, now[0])
            safety.step(decision.command, sensor_time_s=now[0])
        out["theta"][k], out["omega"][k], out["p"][k] = sim.theta, omega, est.tremor_power
        out["uf"][k], out["ue"][k] = target.u_f, target.u_e
    return TrialResult(
        time_s=(np.arange(n, dtype=np.float64) + 1.0) * dt,
        theta_rad=out["theta"],
        omega_measured_rad_s=out["omega"],
        tremor_power=out["p"],
        u_f=out["uf"],
        u_e=out["ue"],
        fs_hz=fs,
        controller_events=tuple(controller.events) if controller else (),
        safety_state=safety.state.value if safety else "",
        safety_stop_reason=safety.stop_reason if safety else "",
    )


@dataclass(frozen=True, slots=True)
class CaseResult:
    """One row of the closed-loop table (the ``fes simulate`` JSON keys, plus details)."""

    name: Literal["high", "low"]
    model: Literal["stiffness", "impedance"]
    active_damping: float
    attenuation_power_pct: float
    attenuation_spectral_pct: float
    mean_angle_shift_deg: float
    mean_activation: float = 0.0
    controller_action: str = ""
    identified_ratio: float = math.nan

    def as_json(self) -> dict[str, object]:
        """Exactly the keys of the issue's JSON."""
        return {
            "name": self.name,
            "model": self.model,
            "active_damping": self.active_damping,
            "attenuation_power_pct": self.attenuation_power_pct,
            "attenuation_spectral_pct": self.attenuation_spectral_pct,
            "mean_angle_shift_deg": self.mean_angle_shift_deg,
        }


def _window(r: TrialResult, start_s: float) -> npt.NDArray[np.bool_]:
    return np.asarray(r.time_s >= start_s)


def _spectral_power(r: TrialResult, sel: npt.NDArray[np.bool_], f0: float) -> float:
    spec = welch_psd(r.omega_measured_rad_s[sel], r.fs_hz)
    return band_power(spec.frequency_hz, spec.column(0), (f0 - 1.0, f0 + 1.0))


def _action(events: Sequence[ControllerEvent], duration_s: float) -> str:
    kinds = [e.kind for e in events]
    if "lock_out" in kinds:
        t = next(e.time_s for e in events if e.kind == "lock_out")
        n = kinds.count("back_off")
        return f"backed off {n}x, locked out at {t:.0f} s (stimulation raised P)"
    if "back_off" in kinds:
        last = max(e.time_s for e in events if e.kind == "back_off")
        again = any(e.kind == "start" and e.time_s > last for e in events)
        tail = ", then stimulated at a lower ceiling" if again else ""
        return f"backed off {kinds.count('back_off')}x (stimulation raised P){tail}"
    if "start" in kinds:
        n = kinds.count("suspend")
        return f"stimulated, suspended {n}x (P below the threshold)" if n else "stimulated"
    return f"never stimulated in {duration_s:g} s"


def simulate_case(
    name: Literal["high", "low"],
    model: Literal["stiffness", "impedance"],
    active_damping: float,
    tracker_factory: TrackerFactory,
    *,
    setup: TrialSetup | None = None,
    patient: PatientConfig | None = None,
    baseline: TrialResult | None = None,
    identify: bool = True,
) -> tuple[CaseResult, TrialResult, TrialResult]:
    """Run one case (without and with stimulation) and measure it.

    With ``identify`` (default), the controller's M_f and M_e come from an active identification
    run on the virtual patient (:func:`~tremorlab.fes.active_id.simulate_active_test`, same
    seed), as in the paper; otherwise from ``patient`` (default: Table I).
    """
    base = setup or TrialSetup()
    params = base.params.with_(model=model, B_a=active_damping if model == "impedance" else 0.0)
    s = replace(base, params=params, tremor_torque_n_m=AMPLITUDES_N_M[name])
    pc = patient or PatientConfig()
    ratio = math.nan
    if identify:
        ident = identify_active(simulate_active_test(params, seed=s.seed), params.K_p)
        if not ident.converged:
            raise AnalysisError(ident.message)
        pc = replace(pc, M_f=ident.M_f, M_e=ident.M_e)
        ratio = ident.M_f / ident.M_e
    off = baseline or run_trial(s, tracker_factory, None)
    on = run_trial(s, tracker_factory, pc)
    sel = _window(on, s.window_start_s)
    p_off, p_on = float(np.mean(off.tremor_power[sel])), float(np.mean(on.tremor_power[sel]))
    sp_off = _spectral_power(off, sel, s.tremor_frequency_hz)
    sp_on = _spectral_power(on, sel, s.tremor_frequency_hz)
    shift = math.degrees(float(np.mean(on.theta_rad[sel]) - np.mean(off.theta_rad[sel])))
    result = CaseResult(
        name=name,
        model=model,
        active_damping=float(params.active_damping),
        attenuation_power_pct=100.0 * (1.0 - p_on / p_off),
        attenuation_spectral_pct=100.0 * (1.0 - sp_on / sp_off),
        mean_angle_shift_deg=shift,
        mean_activation=float(np.mean(on.u_f[sel] + on.u_e[sel])),
        controller_action=_action(on.controller_events, s.duration_s),
        identified_ratio=ratio,
    )
    return result, off, on


def run_cases(
    tracker_factory: TrackerFactory,
    *,
    active_damping: Sequence[float] = (0.02, 0.05, 0.09),
    names: Sequence[Literal["high", "low"]] = ("high", "low"),
    setup: TrialSetup | None = None,
    identify: bool = True,
) -> list[CaseResult]:
    """Every case: each amplitude with the stiffness model and the impedance model at each B_a.

    The trial without stimulation does not depend on the joint model (B_a only acts with
    activation), so it is run once per amplitude and shared.
    """
    rows: list[CaseResult] = []
    for name in names:
        baseline: TrialResult | None = None
        models: list[tuple[Literal["stiffness", "impedance"], float]] = [("stiffness", 0.0)]
        models += [("impedance", float(b)) for b in active_damping]
        for model, b_a in models:
            row, off, _ = simulate_case(
                name, model, b_a, tracker_factory, setup=setup, baseline=baseline, identify=identify
            )
            baseline = off
            rows.append(row)
    return rows
