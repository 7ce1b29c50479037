"""FES stiffness control: the wrist joint model (eq. 5 of Bó & Poignet), identification, the PI
controller, the safety layer, and the stimulators (``fes.stimulators``, the only subpackage here
that touches serial ports).

- :mod:`~tremorlab.fes.joint` eq. 5, Table I, the simulator; :mod:`~tremorlab.fes.attenuation`
  closed forms of attenuation by co-contraction
- :mod:`~tremorlab.fes.passive_id` pendulum test (EKF), :mod:`~tremorlab.fes.active_id`
  steady-state identification (alternating Gauss-Newton)
- :mod:`~tremorlab.fes.stimulation` commands and eq. 8, :mod:`~tremorlab.fes.controller` the
  PI controller, :mod:`~tremorlab.fes.safety` the safety layer
- :mod:`~tremorlab.fes.closed_loop` the closed-loop simulation of ``tremorlab fes simulate``,
  :mod:`~tremorlab.fes.bandpower` a band-power tracker, a reference beside the EKF it runs on
  by default (``--tracker bandpower``)
"""

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from tremorlab.fes.active_id import (
        ActiveIdentification,
        ActiveTrial,
        identify_active,
        simulate_active_test,
    )
    from tremorlab.fes.attenuation import (
        active_damping_for_attenuation,
        attenuation_pct,
        full_cocontraction,
    )
    from tremorlab.fes.controller import (
        ControllerEvent,
        ControlOutput,
        PatientConfig,
        StiffnessController,
    )
    from tremorlab.fes.joint import (
        TABLE_I,
        JointModel,
        WristParams,
        WristSimulator,
        equilibrium_angle_rad,
        frequency_response,
        linear_stiffness,
        natural_frequency_hz,
    )
    from tremorlab.fes.passive_id import (
        PassiveIdentification,
        PendulumTrial,
        identify_passive,
        simulate_pendulum_test,
    )
    from tremorlab.fes.safety import (
        ChannelLimits,
        InterlockError,
        SafetyConfig,
        SafetyLayer,
        SafetyRecord,
        SafetyState,
        SiteLimitError,
        SiteLimits,
    )
    from tremorlab.fes.stimulation import (
        ActivationMapping,
        ChannelCommand,
        DeviceLimits,
        MuscleChannel,
        StimulationCommand,
        charge_per_phase_uc,
        pulse_width_us,
    )

__all__ = [
    "TABLE_I",
    "ActivationMapping",
    "ActiveIdentification",
    "ActiveTrial",
    "ChannelCommand",
    "ChannelLimits",
    "ControlOutput",
    "ControllerEvent",
    "DeviceLimits",
    "InterlockError",
    "JointModel",
    "MuscleChannel",
    "PassiveIdentification",
    "PatientConfig",
    "PendulumTrial",
    "SafetyConfig",
    "SafetyLayer",
    "SafetyRecord",
    "SafetyState",
    "SiteLimitError",
    "SiteLimits",
    "StiffnessController",
    "StimulationCommand",
    "WristParams",
    "WristSimulator",
    "active_damping_for_attenuation",
    "attenuation_pct",
    "charge_per_phase_uc",
    "equilibrium_angle_rad",
    "frequency_response",
    "full_cocontraction",
    "identify_active",
    "identify_passive",
    "linear_stiffness",
    "natural_frequency_hz",
    "pulse_width_us",
    "simulate_active_test",
    "simulate_pendulum_test",
]

# Each public name is imported from its module on first use, so that importing one module of this
# package (the server imports the controller and the safety layer) does not import them all and
# the scipy and filterpy behind them.
_SUBMODULES = {
    **dict.fromkeys(
        ("ActiveIdentification", "ActiveTrial", "identify_active", "simulate_active_test"),
        "active_id",
    ),
    **dict.fromkeys(
        ("active_damping_for_attenuation", "attenuation_pct", "full_cocontraction"),
        "attenuation",
    ),
    **dict.fromkeys(
        ("ControllerEvent", "ControlOutput", "PatientConfig", "StiffnessController"),
        "controller",
    ),
    **dict.fromkeys(
        (
            "TABLE_I",
            "JointModel",
            "WristParams",
            "WristSimulator",
            "equilibrium_angle_rad",
            "frequency_response",
            "linear_stiffness",
            "natural_frequency_hz",
        ),
        "joint",
    ),
    **dict.fromkeys(
        ("PassiveIdentification", "PendulumTrial", "identify_passive", "simulate_pendulum_test"),
        "passive_id",
    ),
    **dict.fromkeys(
        (
            "ChannelLimits",
            "InterlockError",
            "SafetyConfig",
            "SafetyLayer",
            "SafetyRecord",
            "SafetyState",
            "SiteLimitError",
            "SiteLimits",
        ),
        "safety",
    ),
    **dict.fromkeys(
        (
            "ActivationMapping",
            "ChannelCommand",
            "DeviceLimits",
            "MuscleChannel",
            "StimulationCommand",
            "charge_per_phase_uc",
            "pulse_width_us",
        ),
        "stimulation",
    ),
}


def __getattr__(name: str) -> Any:
    submodule = _SUBMODULES.get(name)
    if submodule is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(__import__(f"{__name__}.{submodule}", fromlist=[name]), name)
    globals()[name] = value  # imported once
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
