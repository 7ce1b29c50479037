"""Stimulation commands and the mapping between pulse width and normalised input (eq. 8).

A stimulator is driven channel by channel: each active channel delivers biphasic pulses of a
current (mA) and a pulse width per phase (µs) at the stimulation frequency. The controller thinks
in normalised inputs ``u`` in [0, 1]; Bó & Poignet map them to pulse width with the current fixed
per muscle (eq. 8):

``PW = (PW_max − PW_min) u + PW_min``, 0 < u ≤ 1,

where ``PW_min`` and ``PW_max`` are the patient's motor threshold and comfort limit. ``u = 0``
means *no stimulation* (the channel is off), not ``PW_min``: eq. 8 is only used for u > 0.

The inverse (:meth:`MuscleChannel.activation`) is what a virtual patient needs to turn the
pulses it receives back into the ``u`` of eq. 5; a current below the channel's nominal current
(during the start ramp) scales the activation down in proportion, a simple documented assumption
of the simulation, not a physiological claim.

Charge per phase (µC) = current (mA) × pulse width (µs) / 1000: 25 mA for 500 µs is 12.5 µC.
"""

import math
from collections.abc import Callable
from dataclasses import dataclass

__all__ = [
    "OFF",
    "ActivationMapping",
    "ChannelCommand",
    "DeviceLimits",
    "MuscleChannel",
    "StimulationCommand",
    "charge_per_phase_uc",
    "pulse_width_us",
]


def charge_per_phase_uc(current_ma: float, pulse_width_us: float) -> float:
    """Charge delivered in one phase of a pulse, µC: ``mA × µs / 1000``."""
    return current_ma * pulse_width_us / 1000.0


def pulse_width_us(u: float, pw_min_us: float, pw_max_us: float) -> float:
    """Eq. 8: ``PW = (PW_max − PW_min) u + PW_min`` for u in (0, 1]; 0 µs (off) for u ≤ 0.

    ``u`` above 1 is clipped to 1; NaN means off.
    """
    if not u > 0.0:  # also catches NaN
        return 0.0
    return (pw_max_us - pw_min_us) * min(u, 1.0) + pw_min_us


@dataclass(frozen=True, slots=True)
class ChannelCommand:
    """What one stimulator channel should deliver.

    Attributes
    ----------
    channel : int
        Channel number as printed on the device (1-8 on a RehaStim 2).
    current_ma : float, mA
    pulse_width_us : float, µs per phase
    """

    channel: int
    current_ma: float = 0.0
    pulse_width_us: float = 0.0

    @property
    def active(self) -> bool:
        """True when the channel delivers pulses (current and pulse width both above zero)."""
        return self.current_ma > 0.0 and self.pulse_width_us > 0.0

    @property
    def charge_per_phase_uc(self) -> float:
        """µC per phase; 0 for an inactive channel."""
        return charge_per_phase_uc(self.current_ma, self.pulse_width_us) if self.active else 0.0

    def off(self) -> "ChannelCommand":
        return ChannelCommand(self.channel, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class StimulationCommand:
    """One command for all channels of a stimulator (channels in ascending order)."""

    channels: tuple[ChannelCommand, ...] = ()

    @property
    def active(self) -> bool:
        return any(c.active for c in self.channels)

    def for_channel(self, channel: int) -> ChannelCommand:
        """The command of ``channel`` (an inactive one when it is not listed)."""
        for c in self.channels:
            if c.channel == channel:
                return c
        return ChannelCommand(channel)

    def off(self) -> "StimulationCommand":
        return StimulationCommand(tuple(c.off() for c in self.channels))


OFF = StimulationCommand()


@dataclass(frozen=True, slots=True)
class DeviceLimits:
    """What a stimulator can deliver at all (its own hard limits).

    Attributes
    ----------
    channels : tuple of int
        Channel numbers the device has.
    max_current_ma : float, mA
    min_pulse_width_us, max_pulse_width_us : float, µs
        Range of the pulse width of an active channel.
    current_step_ma, pulse_width_step_us : float
        Resolution; drivers round *down* to it, so a command never exceeds what was asked.
    min_frequency_hz, max_frequency_hz : float, Hz
        Range of the stimulation frequency (the device's own grid within it:
        :meth:`~tremorlab.fes.stimulators.base.Stimulator.delivered_frequency_hz`).
    """

    channels: tuple[int, ...]
    max_current_ma: float
    min_pulse_width_us: float
    max_pulse_width_us: float
    current_step_ma: float = 1.0
    pulse_width_step_us: float = 1.0
    min_frequency_hz: float = 1.0
    max_frequency_hz: float = 100.0

    def quantise(self, command: "StimulationCommand") -> "StimulationCommand":
        """Round every channel down to the device's resolution (off stays off)."""
        out = []
        for c in command.channels:
            if not (math.isfinite(c.current_ma) and math.isfinite(c.pulse_width_us)):
                out.append(c.off())
                continue
            cur = math.floor(c.current_ma / self.current_step_ma) * self.current_step_ma
            pw = math.floor(c.pulse_width_us / self.pulse_width_step_us) * self.pulse_width_step_us
            ok = cur > 0 and pw >= self.min_pulse_width_us
            out.append(ChannelCommand(c.channel, cur, pw) if ok else c.off())
        return StimulationCommand(tuple(out))


@dataclass(frozen=True, slots=True)
class MuscleChannel:
    """A stimulated muscle: its channel, fixed current and eq. 8 pulse-width range.

    Attributes
    ----------
    channel : int
    current_ma : float, mA
        The fixed amplitude chosen in the initialisation procedure (15-25 mA typical).
    pw_min_us, pw_max_us : float, µs
        Motor threshold and comfort limit of eq. 8.
    """

    channel: int
    current_ma: float
    pw_min_us: float
    pw_max_us: float

    def command(self, u: float) -> ChannelCommand:
        """Eq. 8 for input ``u``; the channel is off for u ≤ 0."""
        pw = pulse_width_us(u, self.pw_min_us, self.pw_max_us)
        if pw <= 0.0:
            return ChannelCommand(self.channel)
        return ChannelCommand(self.channel, self.current_ma, pw)

    def activation(self, command: ChannelCommand) -> float:
        """Inverse of eq. 8: the ``u`` in [0, 1] that ``command`` corresponds to.

        ``u = clip((PW − PW_min) / (PW_max − PW_min), 0, 1) × min(1, I / I_nominal)``; an
        inactive channel gives 0. A pulse exactly at ``PW_min`` gives u = 0 (the motor
        threshold), which keeps the mapping continuous at switch-on.
        """
        if not command.active or self.pw_max_us <= self.pw_min_us:
            return 0.0
        u = (command.pulse_width_us - self.pw_min_us) / (self.pw_max_us - self.pw_min_us)
        u = min(max(u, 0.0), 1.0)
        if self.current_ma > 0:
            u *= min(1.0, command.current_ma / self.current_ma)
        return u if math.isfinite(u) else 0.0


@dataclass(frozen=True, slots=True)
class ActivationMapping:
    """Flexor and extensor channels of one joint: ``(u_f, u_e)`` <-> a stimulation command."""

    flexor: MuscleChannel
    extensor: MuscleChannel

    def command(self, u_f: float, u_e: float) -> StimulationCommand:
        """Eq. 8 on both muscles, channels in ascending order."""
        cmds = sorted(
            (self.flexor.command(u_f), self.extensor.command(u_e)), key=lambda c: c.channel
        )
        return StimulationCommand(tuple(cmds))

    def activation(self, command: StimulationCommand) -> tuple[float, float]:
        """Inverse of eq. 8 on both muscles: ``(u_f, u_e)``."""
        return (
            self.flexor.activation(command.for_channel(self.flexor.channel)),
            self.extensor.activation(command.for_channel(self.extensor.channel)),
        )

    def sink(
        self, set_stimulation: Callable[[float, float], None]
    ) -> Callable[[StimulationCommand], None]:
        """A stimulation sink that feeds ``set_stimulation(u_f, u_e)`` through :meth:`activation`.

        This is the one line that couples the ScienceMode2 emulator to a virtual patient.
        """

        def apply(command: StimulationCommand) -> None:
            set_stimulation(*self.activation(command))

        return apply
