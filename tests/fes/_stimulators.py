"""A stimulator for the safety-layer tests: it records every call and can be told to fail."""

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from tremorlab.errors import DeviceError
from tremorlab.fes import StimulationCommand
from tremorlab.fes.stimulators import Stimulator


@dataclass
class Call:
    kind: str  # start, update, keepalive, stop
    time_s: float
    command: StimulationCommand | None = None
    failed: bool = False


class RecordingStimulator(Stimulator):
    def __init__(self, clock: Callable[[], float]) -> None:
        super().__init__()
        self.clock = clock
        self.calls: list[Call] = []
        self.fail_next = False  # the next call fails
        self.fail_stops = False  # every stop fails while set (a device that never confirms)
        self.running = False
        self.fault_message: str | None = None
        # reported by the device while the failing call was on its way (after the layer's check)
        self.fault_on_failure: str | None = None

    def _call(self, kind: str, command: StimulationCommand | None = None) -> None:
        failed = self.fail_next or (kind == "stop" and self.fail_stops)
        self.fail_next = False
        self.calls.append(Call(kind, self.clock(), command, failed))
        if failed:
            self.fault_message, self.fault_on_failure = self.fault_on_failure, None
            raise DeviceError(f"injected failure of {kind}")

    def start(self, channels: Sequence[int], frequency_hz: float) -> None:
        self._call("start")
        self.running = True

    def update(self, command: StimulationCommand) -> None:
        self._call("update", command)

    def keepalive(self) -> None:
        self._call("keepalive")

    def stop(self) -> None:
        self.running = False
        self._call("stop")

    def fault(self) -> str | None:
        msg, self.fault_message = self.fault_message, None
        return msg

    def sent(self, kind: str) -> list[Call]:
        return [c for c in self.calls if c.kind == kind]


class Clock:
    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> float:
        self.t += dt
        return self.t
