"""The interface every stimulator implements, and the device limits of ScienceMode2.

Only the safety layer (:class:`tremorlab.fes.safety.SafetyLayer`) calls a stimulator during a
session; it holds :attr:`Stimulator.lock` around each check-and-send, so a stop decided on
another thread can never be overtaken by an update. The lock is re-entrant because a SIGTERM
handler runs on the main thread, possibly while that thread is inside a send.

Every method returns normally or raises :class:`~tremorlab.errors.DeviceError` (device error,
refusal, acknowledgement timeout, port failure) with one sentence saying what failed.
"""

import threading
from abc import ABC, abstractmethod
from collections.abc import Sequence
from types import TracebackType

from tremorlab.fes.stimulation import DeviceLimits, StimulationCommand

__all__ = ["SCIENCEMODE2_LIMITS", "Stimulator"]

#: RehaStim 2 in ScienceMode2: channels 1-8, 0-130 mA, 20-500 µs (pysciencemode's Channel checks
#: and the ScienceMode2 description, section 4.3), 1 mA and 1 µs resolution.
SCIENCEMODE2_LIMITS = DeviceLimits(
    channels=(1, 2, 3, 4, 5, 6, 7, 8),
    max_current_ma=130.0,
    min_pulse_width_us=20.0,
    max_pulse_width_us=500.0,
    # main interval 8-1025 ms (sciencemode2.main_interval_ms)
    min_frequency_hz=1000.0 / 1025.0,
    max_frequency_hz=125.0,
)


class Stimulator(ABC):
    """A multi-channel stimulator driven in a channel list (all listed channels pulse each period).

    Lifecycle: :meth:`start` (configure the channels, output off) -> :meth:`update` any number of
    times (set the output) with :meth:`keepalive` in between -> :meth:`stop` (output off; start
    again before the next update) -> :meth:`close`.
    """

    #: what the hardware can do; the safety layer checks its configuration against it
    limits: DeviceLimits = SCIENCEMODE2_LIMITS

    def __init__(self) -> None:
        self.lock = threading.RLock()

    @abstractmethod
    def start(self, channels: Sequence[int], frequency_hz: float) -> None:
        """Configure ``channels`` (ascending) at ``frequency_hz``; the output stays off."""

    def delivered_frequency_hz(self, frequency_hz: float) -> float:
        """The frequency the device stimulates at when started at ``frequency_hz`` (in
        ``limits``' range): the nearest its own timing can give. This one: exactly that."""
        return frequency_hz

    @abstractmethod
    def update(self, command: StimulationCommand) -> None:
        """Deliver ``command`` (every started channel, in order) until the next update or stop."""

    @abstractmethod
    def keepalive(self) -> None:
        """Tell the device the controller is alive (feeds its watchdog); changes no output."""

    @abstractmethod
    def stop(self) -> None:
        """Stop all output now."""

    def fault(self) -> str | None:
        """An error the device reported on its own since the last call (then cleared), else None."""
        return None

    def close(self) -> None:  # noqa: B027 - optional hook, nothing to release by default
        """Release the port or connection (no stop: the safety layer stops first)."""

    def __enter__(self) -> "Stimulator":
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
