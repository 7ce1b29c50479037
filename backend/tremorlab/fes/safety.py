"""The safety layer between the controller and every stimulator: it owns the stop.

A small state machine::

    DISARMED --arm--> ARMED --(any stop condition)--> STOPPED --arm (explicit, logged)--> ARMED
        \\                 \\--estop--> ESTOPPED --reset_estop (explicit, logged)--> STOPPED
         \\---------------------------------------------^ (shutdown: STOPPED for good)

Stop conditions, each latched (nothing but an explicit, logged :meth:`SafetyLayer.arm` can
stimulate again; an e-stop needs :meth:`SafetyLayer.reset_estop` first): stale sensor data (the
newest sample older than ``stale_after_s``, 150 ms by default), a sensor timestamp ahead of the
clock, a device error or acknowledgement timeout (any exception from the stimulator), a fault
the device reports on its own, the session's stimulation time reaching ``max_stimulation_s`` (40
min by default; terminal), the session's length reaching ``max_session_s`` (SCIENCE.md's
"maximum session length", 40 min by default, counted from the first arm whatever the output did
since: on and off cycles do not stretch it; terminal), SIGTERM or process exit
(:mod:`tremorlab.fes.stimulators.guard`; terminal), an explicit :meth:`~SafetyLayer.stop`. After
a stop the device did not acknowledge, it is sent once more at once, and again at every later
stop or e-stop until one is confirmed; until then arming is refused until the device's own
watchdog (``device_watchdog_s``) must have acted.

While ARMED, every command passes through, in order: hard clamps per channel (current, pulse
width within the configured limits, which must lie inside the device's; charge per phase: the
pulse is shortened, and where even the shortest allowed pulse would exceed the cap the current
is lowered to what the cap allows at that pulse),
a slew limit on increases (current from 0 to its limit in ``ramp_s``, so every switch-on and the
start are ramps; pulse width at ``max_pulse_width_slew_us_per_s``), the device's resolution.
Decreases and stops are never slowed: an e-stop goes straight to zero.

Packets reach the device only from :meth:`~SafetyLayer.step`, and only when it brings a sensor
sample newer than the last one: an update when the output changes, otherwise a keep-alive every
``keepalive_interval_s``. If the control loop hangs, nothing is sent, so the device's own
watchdog (1.2 s on a RehaStim 2) stops it even if this process can no longer act; a monitor
calling :meth:`~SafetyLayer.check` stops it after ``stale_after_s``. After a stop the device did
not acknowledge, nothing but stops is sent (a stop can only end the output).

Every command and decision is logged (:attr:`SafetyLayer.log`) with the charge per phase of each
channel (µC = mA × µs / 1000). Time comes from an injectable monotonic clock (seconds).
"""

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import Any

from tremorlab.errors import ConfigError, TremorLabError
from tremorlab.fes.controller import PatientConfig
from tremorlab.fes.stimulation import ChannelCommand, StimulationCommand
from tremorlab.fes.stimulators.base import Stimulator

__all__ = [
    "ChannelLimits",
    "InterlockError",
    "SafetyConfig",
    "SafetyLayer",
    "SafetyRecord",
    "SafetyState",
    "SiteLimitError",
    "SiteLimits",
]

log = logging.getLogger("tremorlab.fes.safety")

_STOP_ATTEMPTS = 2  # a stop the device does not confirm is sent once more at once


class InterlockError(TremorLabError, RuntimeError):
    """The safety layer refuses to arm (latched e-stop, or a stop that ends the session)."""


class SafetyState(StrEnum):
    DISARMED = "disarmed"
    ARMED = "armed"
    STOPPED = "stopped"
    ESTOPPED = "estopped"


@dataclass(frozen=True, slots=True)
class ChannelLimits:
    """Hard limits of one channel (inside the device's own).

    Attributes
    ----------
    channel : int
    max_current_ma : float, mA
    max_pulse_width_us : float, µs
    min_pulse_width_us : float, µs
        Shortest pulse of an active channel (the device's minimum by default).
    max_charge_per_phase_uc : float or None, µC
        Optional cap on ``mA × µs / 1000``; the pulse width is shortened to respect it.
    """

    channel: int
    max_current_ma: float
    max_pulse_width_us: float
    min_pulse_width_us: float = 20.0
    max_charge_per_phase_uc: float | None = None


class SiteLimitError(ConfigError):
    """A patient configuration above a site's ceiling; :attr:`ceiling` names which (a field of
    :class:`SiteLimits`)."""

    def __init__(self, message: str, ceiling: str) -> None:
        super().__init__(message)
        self.ceiling = ceiling

    def __reduce__(self) -> tuple[Any, ...]:  # across a process boundary intact
        return (type(self), (str(self), self.ceiling))


@dataclass(frozen=True, slots=True)
class SiteLimits:
    """A site's own ceilings on stimulation, below the device's: a clinical policy (None: the
    device's own limits only). :meth:`apply` fits a patient configuration under them (or refuses
    it); the charge ceiling also caps every pulse in the safety layer (its width is shortened to
    respect it, as :class:`ChannelLimits` ``max_charge_per_phase_uc``).

    Attributes
    ----------
    max_current_ma : float or None, mA
    max_charge_per_phase_uc : float or None, µC (mA × µs / 1000)
    max_frequency_hz : float or None, Hz
        On the frequency asked (:meth:`apply`) and on the one the stimulator gives for it (its
        period grid can put it above the asked one: a RehaStim 2 gives 45.45 Hz for 45), which
        the safety layer checks (:class:`SafetyConfig` ``max_frequency_hz``).
    """

    max_current_ma: float | None = None
    max_charge_per_phase_uc: float | None = None
    max_frequency_hz: float | None = None

    def __post_init__(self) -> None:
        for name, unit in (
            ("max_current_ma", "mA"),
            ("max_charge_per_phase_uc", "µC"),
            ("max_frequency_hz", "Hz"),
        ):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ConfigError(f"the site's {name} must be a positive number of {unit}")

    def apply(self, patient: PatientConfig) -> PatientConfig:
        """``patient`` under these ceilings, by the controller's own ceiling ``u_ceiling``.

        Each muscle's longest pulse under the charge ceiling (whole µs at its current) is an
        activation ``a`` of its eq. 8 range; the flexor's input is bounded so that both muscles
        stay within theirs, ``u_f ≤ a_f`` and ``u_e = (M_f / M_e) u_f ≤ a_e``. The eq. 8
        ranges and M_f, M_e are the patient's, as identified: the co-contraction stays the
        zero-torque one of eq. 7 (shortening PW_max instead would change what an activation
        means for one muscle and not the other, and so the balance; capping only the pulses
        in the safety layer, which stays as the backstop, would too). The same result twice.

        Raises
        ------
        SiteLimitError
            A muscle's current is above the current ceiling, the charge ceiling leaves it no
            pulse longer than its shortest comfortable one (``pw_min_us``), or the frequency
            is above the frequency ceiling.
        """
        top_hz = self.max_frequency_hz
        if top_hz is not None and patient.frequency_hz > top_hz:
            raise SiteLimitError(
                f"a stimulation frequency of {patient.frequency_hz:g} Hz is above this site's "
                f"ceiling of {top_hz:g} Hz",
                "max_frequency_hz",
            )
        cap = self.max_charge_per_phase_uc
        share: list[float] = []  # each muscle's activation at its longest allowed pulse
        for m in (patient.flexor, patient.extensor):
            if self.max_current_ma is not None and m.current_ma > self.max_current_ma:
                raise SiteLimitError(
                    f"channel {m.channel}: {m.current_ma:g} mA is above this site's ceiling of "
                    f"{self.max_current_ma:g} mA",
                    "max_current_ma",
                )
            if cap is not None:
                longest_us = math.floor(cap * 1000.0 / m.current_ma + 1e-9)
                if longest_us <= m.pw_min_us:
                    raise SiteLimitError(
                        f"channel {m.channel}: this site's ceiling of {cap:g} µC per phase "
                        f"allows pulses up to {longest_us:g} µs at {m.current_ma:g} mA, no "
                        f"longer than the shortest comfortable one ({m.pw_min_us:g} µs)",
                        "max_charge_per_phase_uc",
                    )
                span = m.pw_max_us - m.pw_min_us
                share.append(min(1.0, (longest_us - m.pw_min_us) / span) if span > 0 else 1.0)
        if not share:
            return patient
        u_f_allowed = min(share[0], share[1] / patient.antagonist_ratio)
        ceiling = min(patient.u_ceiling, u_f_allowed / patient.u_f_max)
        return replace(patient, u_ceiling=ceiling)

    def as_dict(self) -> dict[str, float | None]:
        return {
            "max_current_ma": self.max_current_ma,
            "max_charge_per_phase_uc": self.max_charge_per_phase_uc,
            "max_frequency_hz": self.max_frequency_hz,
        }


@dataclass(frozen=True, slots=True)
class SafetyConfig:
    """Limits and timings of the safety layer (seconds, mA, µs, Hz). ``max_frequency_hz``: a
    site's ceiling on the frequency the stimulator gives for ``frequency_hz`` (None: the
    device's range only)."""

    channels: tuple[ChannelLimits, ...]
    frequency_hz: float = 30.0
    max_frequency_hz: float | None = None
    stale_after_s: float = 0.150
    keepalive_interval_s: float = 0.5
    max_stimulation_s: float = 40 * 60.0
    max_session_s: float = 40 * 60.0
    ramp_s: float = 1.0
    max_pulse_width_slew_us_per_s: float = 1000.0
    future_tolerance_s: float = 0.050
    device_watchdog_s: float = 1.2
    log_size: int = 200_000

    @classmethod
    def for_patient(
        cls, patient: PatientConfig, *, site: SiteLimits | None, **options: float
    ) -> "SafetyConfig":
        """Limits at the patient's own currents and comfort pulse widths (eq. 8's PW_max),
        under the ``site``'s ceilings (:meth:`SiteLimits.apply`; None: the device's only,
        said explicitly by the caller).

        Raises
        ------
        SiteLimitError
            The patient configuration is above the site's ceilings.
        """
        site = site or SiteLimits()
        site.apply(patient)  # refuses a patient above the ceilings (the fit is LiveConfig's)
        cap = site.max_charge_per_phase_uc
        limits = tuple(
            sorted(
                (
                    ChannelLimits(m.channel, m.current_ma, m.pw_max_us, max_charge_per_phase_uc=cap)
                    for m in (patient.flexor, patient.extensor)
                ),
                key=lambda c: c.channel,
            )
        )
        return cls(
            channels=limits,
            frequency_hz=patient.frequency_hz,
            max_frequency_hz=site.max_frequency_hz,
            **options,  # type: ignore[arg-type]
        )


@dataclass(frozen=True, slots=True)
class SafetyRecord:
    """One logged command or decision.

    ``kind``: "arm", "update", "keepalive", "stop", "estop", "reset", "fault", "refused".
    ``charge_per_phase_uc`` lists each channel's charge of ``channels`` (0 when inactive).
    """

    time_s: float
    kind: str
    state: SafetyState
    channels: tuple[ChannelCommand, ...] = ()
    charge_per_phase_uc: tuple[float, ...] = ()
    message: str = ""


@dataclass
class _Latch:
    reason: str = ""
    terminal: bool = False
    requested: bool = False  # asked for by a person (a clinician's disable), not a fault
    time_s: float = math.nan  # when the first reason latched (this layer's clock)
    delay_clause: str = ""  # the part of a stale-data reason that puts the delay on this computer
    delay_from_s: float = math.nan  # since when that clause holds this computer responsible


@dataclass
class _Status:
    state: SafetyState = SafetyState.DISARMED
    latch: _Latch = field(default_factory=_Latch)
    device_started: bool = False
    stop_unconfirmed: bool = False
    unconfirmed_at_s: float = -math.inf
    stopped_at_s: float | None = None


class SafetyLayer:
    """Sits between the controller and ``stimulator``; see the module docstring.

    Parameters
    ----------
    stimulator : Stimulator
    config : SafetyConfig
    clock : callable returning monotonic seconds, optional
    on_record : callable, optional
        Called with every :class:`SafetyRecord` (for the session's recording or audit trail).

    Raises
    ------
    ConfigError
        If a channel's limits are outside the device's, or a timing is not positive; a
        :class:`SiteLimitError` if the frequency the stimulator gives is above the site's
        ceiling.
    """

    def __init__(
        self,
        stimulator: Stimulator,
        config: SafetyConfig,
        *,
        clock: Callable[[], float] = time.monotonic,
        on_record: Callable[[SafetyRecord], None] | None = None,
    ) -> None:
        _validate(config, stimulator)
        self.stimulator = stimulator
        self.config = config
        self.clock = clock
        self.on_record = on_record
        self.log: deque[SafetyRecord] = deque(maxlen=config.log_size)
        self._s = _Status()
        self._estop_requested = False
        # stops latched so far: an arm tells one that came during its start (a signal handler
        # on this thread re-enters the stimulator's RLock)
        self._stops = 0
        # e-stops asked and not yet latched: a reset leaves their flag up (RLock: a signal
        # handler's e-stop may run on a thread that holds it)
        self._estop_waiting = 0
        self._flag_lock = threading.RLock()
        self._off = StimulationCommand(tuple(ChannelCommand(c.channel) for c in config.channels))
        self._applied = self._off
        self._last_sensor_s = -math.inf
        self._last_send_s = -math.inf
        self._last_limit_s = -math.inf
        self._ramp_ma: dict[int, float] = {}  # each channel's ramp level, unrounded, mA
        self._last_account_s = math.nan
        self._stimulation_s = 0.0
        self._first_armed_s = math.nan  # the session's stimulation began (its length from here)

    # -- read-only views ---------------------------------------------------------------------
    @property
    def state(self) -> SafetyState:
        return self._s.state

    @property
    def stop_reason(self) -> str:
        """Why the layer last stopped ('' if it never did)."""
        return self._s.latch.reason

    @property
    def stop_latched_at_s(self) -> float:
        """When (this layer's clock, s) the reason :attr:`stop_reason` begins with latched (NaN
        if it never stopped): what the reason says is of that moment."""
        return self._s.latch.time_s

    @property
    def stop_delay_clause(self) -> str:
        """The part of a stale-data :attr:`stop_reason` that puts the delay on this computer
        (see :meth:`check`), '' if it has none. A caller that knows frames without a valid
        value kept coming meanwhile (the computer was reading them: the sensor's data were at
        fault) drops it from the reason (see :attr:`stop_delay_from_s`)."""
        return self._s.latch.delay_clause

    @property
    def stop_delay_from_s(self) -> float:
        """Since when (this layer's clock) :attr:`stop_delay_clause` holds this computer
        responsible (NaN without a clause): when the late check was due, or when the step's
        sample was received. Frames without a valid value received after it show this computer
        was reading meanwhile; frames before it (one before a pause, the rest of the sample's
        own read) do not."""
        return self._s.latch.delay_from_s

    @property
    def stop_requested(self) -> bool:
        """True when the last stop was one a person asked for through :meth:`stop` with
        ``requested=True`` (a clinician's disable) and the device confirmed it; False for a
        fault, a check of this layer, an e-stop, a stop that ends the session, and while the
        device has not confirmed the stop (it may still be stimulating until its watchdog
        acts). A fault that latched first keeps it False: a disable after a fault does not
        hide the fault."""
        return self._s.latch.requested and not self._s.stop_unconfirmed

    @property
    def applied(self) -> StimulationCommand:
        """What the device was last told to deliver (off after a stop)."""
        return self._applied

    @property
    def stimulation_time_s(self) -> float:
        """Seconds of this session with an active output so far."""
        return self._stimulation_s

    @property
    def stopped_at_s(self) -> float | None:
        """When (this layer's clock, s) the last stop or e-stop of a running device began: the
        moment it held the device's lock to send the stop command. A stop while the device was
        already stopped changes nothing here. None before any."""
        return self._s.stopped_at_s

    @property
    def estop_requested(self) -> bool:
        """True from the moment an e-stop is asked (it may still wait for the device's lock,
        behind an arm, say) until :meth:`reset_estop`."""
        return self._estop_requested

    @property
    def stop_confirmed(self) -> bool:
        """False when the device did not acknowledge the last stop (its watchdog must act)."""
        return not self._s.stop_unconfirmed

    # -- transitions -------------------------------------------------------------------------
    def arm(self, *, reason: str) -> None:
        """Allow stimulation (explicit and logged); starts the device with the output off.

        Raises
        ------
        InterlockError
            While an e-stop is latched, after a stop that ends the session, or once for a fault
            the device reported while stimulation was off (the next arm may start it).
        DeviceError
            If the device cannot be started (the layer stays stopped).
        """
        with self.stimulator.lock:
            now = self.clock()
            s = self._s
            if s.state == SafetyState.ARMED:
                return
            if s.state == SafetyState.ESTOPPED or self._estop_requested:
                self._record(now, "refused", message=f"arm refused, e-stop latched: {reason}")
                raise InterlockError("the e-stop is latched: reset it before arming again")
            if s.latch.terminal:
                self._record(now, "refused", message=f"arm refused: {reason}")
                raise InterlockError(
                    f"stimulation cannot restart in this session ({s.latch.reason})"
                )
            if now - self._first_armed_s >= self.config.max_session_s:  # (NaN: never armed)
                why = self._session_length_reached()
                self._record(now, "refused", message=f"arm refused, {why}: {reason}")
                raise InterlockError(f"stimulation cannot restart in this session ({why})")
            wait = s.unconfirmed_at_s + self.config.device_watchdog_s - now
            if s.stop_unconfirmed and wait > 0:
                self._record(now, "refused", message=f"arm refused, stop unconfirmed: {reason}")
                raise InterlockError(
                    "the device did not confirm the last stop: wait "
                    f"{wait:.1f} s for its own watchdog before arming again"
                )
            fault = self._pending_fault()
            if fault:  # reported while stimulation was off: say it now, not at the first step
                self._record(now, "refused", message=f"arm refused, device fault: {fault}")
                raise InterlockError(
                    f"the stimulator reported a fault while stimulation was off ({fault}): "
                    "check it, then enable again"
                )
            channels = [c.channel for c in self.config.channels]
            stops = self._stops
            try:
                self.stimulator.start(channels, self.config.frequency_hz)
            except Exception as err:  # why it is stopped now, after an earlier stop too
                self._latch(now, self._device_failure("device error at start", err), fresh=True)
                raise
            if self._stops != stops or self._estop_requested:
                # a stop came during the start: on this thread (a SIGTERM handler re-enters
                # the lock), so the device was started after it, or an e-stop waiting for the
                # lock. The device is stopped again at once, and nothing is armed.
                self._send_stop(now)
                why = (
                    "an e-stop came while arming: reset it before arming again"
                    if self._estop_requested
                    else f"stimulation was stopped while arming ({s.latch.reason})"
                )
                self._record(now, "refused", message=f"arm undone: {why}")
                raise InterlockError(why)
            s.device_started = True
            s.stop_unconfirmed = False
            s.state = SafetyState.ARMED
            self._applied = self._off
            # data must arrive within stale_after_s of the device's start (output off): counted
            # from before it, a start that took 130 ms stopped at the first check after it. The
            # ramp's credit too: from before it, the first update after a slow start jumped 3 mA
            started = max(now, self._stop_time("after the stimulator's start"))
            self._last_sensor_s = started
            self._last_send_s = started
            self._last_limit_s = started
            self._ramp_ma.clear()
            self._last_account_s = now
            if math.isnan(self._first_armed_s):
                self._first_armed_s = now
            self._record(now, "arm", message=reason)

    def _stop_time(self, where: str = "on a stop path") -> float:
        """The clock, where a failed read must not get in the way (a stop path, whose stop
        must be sent; the end of an arm): it then takes the newest time this layer has seen."""
        try:
            return self.clock()
        except Exception:
            log.exception("the clock could not be read %s", where)
            seen = [self._last_limit_s, self._last_sensor_s, self._last_send_s]
            return max((t for t in seen if math.isfinite(t)), default=0.0)

    def stop(self, reason: str, *, requested: bool = False) -> None:
        """Latched stop (any thread): the output goes to zero now. ``requested``: a person
        asked for it (see :attr:`stop_requested`)."""
        with self.stimulator.lock:
            self._latch(self._stop_time(), reason, requested=requested)

    def shutdown(self, reason: str, *, orderly: bool = False) -> None:
        """Latched stop that ends the session: :meth:`arm` is refused afterwards.

        ``orderly``: the session's ordinary end (its stop). It keeps a person's stop before it
        a request (a clinician's disable, then "Stop and save", is no fault); a shutdown that
        stops the output itself, or any other (a signal, a failure), is never one.
        """
        with self.stimulator.lock:
            self._latch(self._stop_time(), reason, terminal=True, keeps_request=orderly)

    def estop(self, reason: str = "e-stop") -> None:
        """Emergency stop (any thread): straight to zero, latched until :meth:`reset_estop`."""
        with self._flag_lock:
            self._estop_waiting += 1
            self._estop_requested = True  # seen by a step already waiting for the lock
        try:
            with self.stimulator.lock:
                now = self._stop_time()
                # a second press after a stop the device did not confirm sends the stop again
                # (_latch decides whether it still can matter)
                if self._s.state != SafetyState.ESTOPPED or self._s.stop_unconfirmed:
                    self._latch(now, reason, kind="estop")
        finally:
            with self._flag_lock:
                self._estop_waiting -= 1

    def reset_estop(self, *, reason: str) -> None:
        """Release a latched e-stop (explicit and logged); the layer is then STOPPED. An e-stop
        pressed meanwhile, still waiting for the stimulator, keeps the latch (before, the
        reset cleared its flag, and an arm could start the device ahead of it)."""
        with self.stimulator.lock:
            now = self.clock()
            with self._flag_lock:
                if self._s.state != SafetyState.ESTOPPED or self._estop_waiting:
                    return
                self._s.state = SafetyState.STOPPED
                self._estop_requested = False
            self._record(now, "reset", message=reason)

    # -- the loop ----------------------------------------------------------------------------
    def step(self, command: StimulationCommand, *, sensor_time_s: float) -> StimulationCommand:
        """Pass one controller command, made from the sample this computer received at
        ``sensor_time_s`` (this layer's clock: the time it was read, not a device's time).

        Returns what the device now delivers. Never raises for device trouble: a failure stops
        the layer (see :attr:`state` and :attr:`stop_reason`). A step whose own sample is the
        newest and older than the limit stops, and says the delay was this computer's: the
        sample was received in time.
        """
        called = self.clock()
        with self.stimulator.lock:
            now = self.clock()
            self._account(now)
            s = self._s
            if s.state != SafetyState.ARMED or self._estop_requested:
                return self._applied
            if not self._healthy(now, sensor_time_s, called_s=called):
                return self._applied
            if sensor_time_s <= self._last_sensor_s:
                return self._applied  # no new sample: nothing may be sent
            self._last_sensor_s = sensor_time_s
            target, notes = self._limit(command, now)
            # an e-stop that arrived while this step computed, or a stop made on this thread
            # meanwhile (a signal handler re-enters the lock): nothing more is sent
            if self._estop_requested or s.state != SafetyState.ARMED:
                return self._applied
            try:
                if target != self._applied:
                    self.stimulator.update(target)
                    if s.state != SafetyState.ARMED:  # a stop came during the send, on this
                        self._send_stop(now)  # thread: the update went out after it
                        return self._applied
                    self._applied = target
                    self._last_send_s = now
                    self._record(now, "update", target, message=notes)
                elif now - self._last_send_s >= self.config.keepalive_interval_s:
                    self.stimulator.keepalive()
                    self._last_send_s = now
                    self._record(now, "keepalive", target)
            except Exception as err:
                if s.state != SafetyState.ARMED:  # stopped during the failed send: again
                    self._send_stop(now)
                    return self._applied
                self._latch(now, self._device_failure("device error", err))
            return self._applied

    def check(self, *, due_s: float | None = None) -> SafetyState:
        """Stop if the sensor data went stale, the device reported a fault or time is up.

        Safe from any thread (a monitor calls it every few tens of ms); never sends anything
        but a stop.

        Parameters
        ----------
        due_s : float, s, optional
            When this check was due (this layer's clock, which must then be the caller's real
            time), for a caller on a period (the monitor, :func:`guarded`). A stale-data stop
            that only this check's lateness explains says so: when the check was due, the
            newest sample was at most a third of the limit old (50 ms of 150), so the check
            came at least two thirds of the limit late, held up on this computer (its load, a
            pause of the process, or a wait for the stimulator's lock), and the reading of the
            sensor with it. The stop is the same.
        """
        called = self.clock()
        with self.stimulator.lock:
            now = self.clock()
            self._account(now)
            if self._s.state == SafetyState.ARMED:
                self._healthy(now, None, due_s=due_s, called_s=called)
            return self._s.state

    # -- internals (called with the lock held) -------------------------------------------------
    def _pending_fault(self) -> str | None:
        """The fault the device reported since the last call, read once (then it is cleared)."""
        try:
            return self.stimulator.fault()
        except Exception as err:
            return f"fault query failed: {err}"

    def _device_failure(self, what: str, err: Exception) -> str:
        """The stop reason for a command that failed: the device's own fault report first.

        A device that reports a fault (an electrode error, say) refuses the commands that follow
        it ("wrong mode"); when a command was already on its way, its refusal is what fails here,
        and the report that explains it is pending. The reason names both, cause first.
        """
        fault = self._pending_fault()
        if fault:
            return f"device fault: {fault}; then {what}: {err}"
        return f"{what}: {err}"

    def _healthy(
        self,
        now: float,
        sensor_time_s: float | None,
        *,
        due_s: float | None = None,
        called_s: float = math.nan,
    ) -> bool:
        """``due_s``: a check's (:meth:`check`); ``called_s``: when the caller asked for the
        lock (its wait for it is ``now - called_s``)."""
        c = self.config
        fault = self._pending_fault()
        if fault:
            self._latch(now, f"device fault: {fault}")
            return False
        if sensor_time_s is not None:
            if not math.isfinite(sensor_time_s):
                self._latch(now, f"invalid sensor timestamp {sensor_time_s}")
                return False
            if sensor_time_s > now + c.future_tolerance_s:
                self._latch(now, "sensor timestamp ahead of the clock")
                return False
            newest = max(sensor_time_s, self._last_sensor_s)
        else:
            newest = self._last_sensor_s
        age = now - newest
        if age > c.stale_after_s:
            try:  # the words must never keep the stop from latching
                delay = self._delay_clause(now, age, sensor_time_s, due_s, called_s)
            except Exception:
                log.exception("the stale-data stop's wording failed; stopping without it")
                delay = None
            self._latch(
                now,
                f"stale sensor data: newest valid sample {age * 1000:.0f} ms old "
                f"(limit {c.stale_after_s * 1000:.0f} ms){delay[0] if delay else ''}",
                delay=delay,
            )
            return False
        return True

    def _delay_clause(
        self,
        now: float,
        age_s: float,
        sensor_time_s: float | None,
        due_s: float | None,
        called_s: float,
    ) -> tuple[str, float] | None:
        """What a stale-data stop adds when this computer, not the sensor, explains the delay,
        and since when it holds it responsible (None otherwise). A stalled computer reads
        nothing either: the stop is right, and "stale sensor data" alone had sent a clinician
        to a sensor that was sending.

        - A step whose own sample is newer than any before: it was received ``age_s`` ago and
          waited on this computer since (``now - called_s`` of it for the stimulator's lock).
          (A sample seen before is not news of the sensor: no clause.)
        - A check on a period, due when the newest sample was at most a third of the limit
          old: what the check's lateness (at least the other two thirds) explains.
        """
        waited_s = now - float(called_s)  # (NaN when unknown: the comparisons are False)
        if sensor_time_s is not None:
            if not sensor_time_s > self._last_sensor_s:
                return None  # the newest is an earlier sample, or this one again: it is stale
            of_it = (
                f" ({waited_s * 1000:.0f} ms of the delay waiting for the stimulator)"
                if waited_s >= age_s / 2
                else ""
            )
            clause = (
                f"; this computer had received it in time but processed it late{of_it}, so "
                "the delay was not the sensor's"
            )
            return clause, sensor_time_s
        if due_s is None:
            return None
        due = float(due_s)
        late_s = now - due
        if not age_s - late_s <= self.config.stale_after_s / 3:  # (NaN: no clause)
            return None
        if waited_s >= late_s / 2:
            said = f"the safety monitor waited {waited_s * 1000:.0f} ms for the stimulator"
        else:
            said = (
                f"the safety monitor ran {late_s * 1000:.0f} ms late (this computer was "
                "overloaded or paused)"
            )
        return f"; {said}, so the sensor may not be at fault", due

    def _account(self, now: float) -> None:
        if self._s.state == SafetyState.ARMED and not math.isnan(self._last_account_s):
            if self._applied.active:
                self._stimulation_s += max(now - self._last_account_s, 0.0)
            self._last_account_s = now
            if self._stimulation_s >= self.config.max_stimulation_s:
                self._latch(
                    now,
                    f"maximum stimulation time of {self.config.max_stimulation_s / 60:g} min "
                    "reached",
                    terminal=True,
                )
            elif now - self._first_armed_s >= self.config.max_session_s:
                self._latch(now, self._session_length_reached(), terminal=True)

    def _session_length_reached(self) -> str:
        return (
            f"maximum session length of {self.config.max_session_s / 60:g} min reached "
            "(counted from the first arm)"
        )

    def _limit(self, command: StimulationCommand, now: float) -> tuple[StimulationCommand, str]:
        """Clamps, charge cap, slew limits and device resolution (see the module docstring)."""
        c = self.config
        dev = self.stimulator.limits
        # the current's ramp runs on its own unrounded level (time since the last step): rounded
        # down to the device's 1 mA step after each 20 ms step, a level kept in applied values
        # gained 0.4 mA and lost it again, and stayed at 1 mA whenever the pulse width changed
        ramp_dt = min(max(now - self._last_limit_s, 0.0), c.stale_after_s)
        self._last_limit_s = max(self._last_limit_s, now)  # a clock read back adds no ramp
        notes: list[str] = []
        known = {lim.channel for lim in c.channels}
        notes += [
            f"ignored channel {r.channel}" for r in command.channels if r.channel not in known
        ]
        out: list[ChannelCommand] = []
        for lim in c.channels:
            req = command.for_channel(lim.channel)
            prev = self._applied.for_channel(lim.channel)
            cur, pw = float(req.current_ma), float(req.pulse_width_us)
            if not (math.isfinite(cur) and math.isfinite(pw)) or cur <= 0 or pw <= 0:
                self._ramp_ma[lim.channel] = 0.0
                out.append(ChannelCommand(lim.channel))
                continue
            if cur > lim.max_current_ma or pw > lim.max_pulse_width_us:
                notes.append(f"clamped channel {lim.channel} ({cur:g} mA, {pw:g} µs)")
            cur = min(cur, lim.max_current_ma)
            pw = min(max(pw, lim.min_pulse_width_us), lim.max_pulse_width_us)
            # slew limits on increases only (from 0 for a channel that was off)
            ramp = lim.max_current_ma / c.ramp_s if c.ramp_s > 0 else math.inf
            cur = min(cur, self._ramp_ma.get(lim.channel, 0.0) + ramp * ramp_dt)
            self._ramp_ma[lim.channel] = cur
            pw_prev = prev.pulse_width_us if prev.active else lim.min_pulse_width_us
            # the slew over the time since the last step, as the current's ramp (it counted the
            # time since the last packet sent: after a steady output, with keep-alives only,
            # one 20 ms step could widen the pulse by 150 µs where 1000 µs/s allows 20)
            pw = min(pw, pw_prev + c.max_pulse_width_slew_us_per_s * ramp_dt)
            if lim.max_charge_per_phase_uc is not None and cur > 0:
                cap_pw = lim.max_charge_per_phase_uc * 1000.0 / cur
                if cap_pw < lim.min_pulse_width_us:
                    # the cap leaves this current no pulse as long as the shortest allowed:
                    # the current is held at what the cap allows at that pulse (before, the
                    # channel went off, ramped from zero, went off again: on and off about once
                    # a second; SafetyConfig.for_patient refuses such limits, hand-built ones
                    # can hold them)
                    cur = lim.max_charge_per_phase_uc * 1000.0 / lim.min_pulse_width_us
                    self._ramp_ma[lim.channel] = cur
                    notes.append(f"charge cap holds channel {lim.channel} at {cur:g} mA")
                pw = min(pw, max(cap_pw, lim.min_pulse_width_us))
            # the device's resolution, rounding down so nothing exceeds what was allowed
            cur = math.floor(cur / dev.current_step_ma) * dev.current_step_ma
            pw = math.floor(pw / dev.pulse_width_step_us) * dev.pulse_width_step_us
            if pw < lim.min_pulse_width_us or cur <= 0:
                if pw < lim.min_pulse_width_us:  # off: a switch-on ramps from zero again
                    self._ramp_ma[lim.channel] = 0.0
                out.append(ChannelCommand(lim.channel))  # (a current under one step ramps on)
                continue
            out.append(ChannelCommand(lim.channel, cur, pw))
        return StimulationCommand(tuple(out)), "; ".join(notes)

    def _latch(
        self,
        now: float,
        reason: str,
        *,
        terminal: bool = False,
        kind: str = "stop",
        fresh: bool = False,
        requested: bool = False,
        keeps_request: bool = False,
        delay: tuple[str, float] | None = None,
    ) -> None:
        s = self._s
        self._stops += 1
        # not latched yet (fresh: a failed arm, whose stop is its own, not the earlier one's)
        first = fresh or s.state in (SafetyState.DISARMED, SafetyState.ARMED)
        was_terminal = s.latch.terminal
        if first:
            s.latch = _Latch(
                reason, terminal, requested and kind == "stop", now, *(delay or ("", math.nan))
            )
        elif terminal and not s.latch.terminal:
            s.latch = _Latch(
                f"{s.latch.reason}; then {reason}",
                True,
                s.latch.requested and keeps_request,
                s.latch.time_s,
                s.latch.delay_clause,
                s.latch.delay_from_s,
            )
        if kind == "estop":
            s.state = SafetyState.ESTOPPED
        elif s.state != SafetyState.ESTOPPED:
            s.state = SafetyState.STOPPED
        # a stop the device did not confirm is sent again by a later stop, while that can
        # still matter (before the device's own watchdog must have ended the output)
        resend = s.stop_unconfirmed and now - s.unconfirmed_at_s < self.config.device_watchdog_s
        if not first and kind != "estop" and not resend:
            if terminal and not was_terminal:  # logged once: the stop that ended the session
                self._record(now, kind, message=reason)
            return
        self._applied = self._off
        if s.device_started or resend:  # running, or perhaps still running
            if s.device_started:
                s.stopped_at_s = now
            s.device_started = False
            self._send_stop(now)
        log.warning("stimulation stopped: %s", reason)
        self._record(now, kind, message=reason)

    def _send_stop(self, now: float) -> None:
        """The stop command, sent again at once if the device does not confirm it (a frame lost
        on the line: the second ends the output in a fraction of the watchdog's time). A stop
        can only end an output, so it is the one command sent after an unconfirmed stop: once
        by every later stop or e-stop too, until one is confirmed or the device's watchdog must
        have acted (each attempt holds the stimulator's lock for up to an acknowledgement
        timeout)."""
        s = self._s
        errors = []
        attempts = 1 if s.stop_unconfirmed else _STOP_ATTEMPTS  # again: once per later stop
        for _attempt in range(attempts):
            try:
                self.stimulator.stop()
            except Exception as err:
                errors.append(str(err))
                continue
            except BaseException:  # interrupted on its way (Ctrl-C, SIGTERM's exit): unknown,
                if not s.stop_unconfirmed:  # so a later stop (guarded()'s end) sends it again
                    s.stop_unconfirmed = True
                    s.unconfirmed_at_s = now
                raise
            if s.stop_unconfirmed or errors:
                msg = "the device confirmed a stop sent again"
                self._record(
                    now, "fault", message=f"{msg} ({'; '.join(errors)})" if errors else msg
                )
            s.stop_unconfirmed = False
            return
        if not s.stop_unconfirmed:
            s.stop_unconfirmed = True
            s.unconfirmed_at_s = now
        msg = (
            f"the device did not confirm the stop ({'; '.join(errors)}); only stops are sent "
            "now, and its own watchdog stops it"
        )
        log.error(msg)
        self._record(now, "fault", message=msg)

    def _record(
        self,
        now: float,
        kind: str,
        command: StimulationCommand | None = None,
        *,
        message: str = "",
    ) -> None:
        chans = (command or self._applied).channels
        rec = SafetyRecord(
            time_s=now,
            kind=kind,
            state=self._s.state,
            channels=chans,
            charge_per_phase_uc=tuple(ch.charge_per_phase_uc for ch in chans),
            message=message,
        )
        self.log.append(rec)
        if self.on_record is not None:
            try:
                self.on_record(rec)
            except Exception:  # a failing audit sink must not break the stop path
                log.exception("safety record sink failed")


def _validate(config: SafetyConfig, stimulator: Stimulator) -> None:
    dev = stimulator.limits
    if not config.channels:
        raise ConfigError("the safety configuration lists no channel")
    seen: set[int] = set()
    for lim in config.channels:
        if lim.channel in seen:
            raise ConfigError(f"channel {lim.channel} is configured twice")
        seen.add(lim.channel)
        if lim.channel not in dev.channels:
            raise ConfigError(f"channel {lim.channel} is not one of the device's {dev.channels}")
        if not 0 < lim.max_current_ma <= dev.max_current_ma:
            raise ConfigError(
                f"channel {lim.channel}: the current limit must be in (0, {dev.max_current_ma:g}] "
                f"mA, not {lim.max_current_ma:g}"
            )
        if not (
            dev.min_pulse_width_us
            <= lim.min_pulse_width_us
            <= lim.max_pulse_width_us
            <= dev.max_pulse_width_us
        ):
            raise ConfigError(
                f"channel {lim.channel}: pulse widths must satisfy {dev.min_pulse_width_us:g} ≤ "
                f"min ≤ max ≤ {dev.max_pulse_width_us:g} µs, not {lim.min_pulse_width_us:g} and "
                f"{lim.max_pulse_width_us:g}"
            )
        steps = lim.min_pulse_width_us / dev.pulse_width_step_us
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            # rounded down to the device's grid, every pulse at the minimum would fall below it
            # and the channel go off: it could never hold its shortest pulse
            raise ConfigError(
                f"channel {lim.channel}: the shortest pulse must be a whole number of the "
                f"device's {dev.pulse_width_step_us:g} µs steps, not {lim.min_pulse_width_us:g} µs"
            )
        if lim.max_charge_per_phase_uc is not None and not lim.max_charge_per_phase_uc > 0:
            raise ConfigError(f"channel {lim.channel}: the charge cap must be positive")
    for name in (
        "stale_after_s",
        "keepalive_interval_s",
        "max_stimulation_s",
        "max_session_s",
        "frequency_hz",
    ):
        value = getattr(config, name)
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{name} must be a positive number, not {value}")
    if not dev.min_frequency_hz <= config.frequency_hz <= dev.max_frequency_hz:
        raise ConfigError(
            f"the stimulation frequency must be within the device's {dev.min_frequency_hz:.3g}-"
            f"{dev.max_frequency_hz:.3g} Hz, not {config.frequency_hz:g} Hz"
        )
    top_hz = config.max_frequency_hz
    if top_hz is not None:  # on what the device gives: its period grid can round upwards
        if not (math.isfinite(top_hz) and top_hz > 0):
            raise ConfigError(f"max_frequency_hz must be a positive number of Hz, not {top_hz}")
        given_hz = stimulator.delivered_frequency_hz(config.frequency_hz)
        if given_hz > top_hz:
            raise SiteLimitError(
                f"the stimulator gives {given_hz:.6g} Hz for the {config.frequency_hz:.6g} Hz "
                f"asked, above this site's ceiling of {top_hz:.6g} Hz",
                "max_frequency_hz",
            )
    for name in ("future_tolerance_s", "device_watchdog_s"):
        value = getattr(config, name)
        if not (math.isfinite(value) and value >= 0):
            raise ConfigError(f"{name} must be a finite number ≥ 0, not {value}")
    # written so that NaN fails too (a NaN ramp or slew limit allowed the full output at once)
    if not (config.ramp_s >= 0 and config.max_pulse_width_slew_us_per_s > 0):
        raise ConfigError("ramp_s must be ≥ 0 and the pulse-width slew limit positive")
