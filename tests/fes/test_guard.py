"""SIGTERM, interpreter exit and the end of the block each stop the stimulator (real processes)."""

import math
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from tests.fes._stimulators import Clock, RecordingStimulator
from tremorlab.errors import ConfigError
from tremorlab.fes import ChannelLimits, InterlockError, SafetyConfig, SafetyLayer, SafetyState
from tremorlab.fes.stimulators.guard import ENDING_SIGNALS, _monitor, guarded

ROOT = Path(__file__).resolve().parents[2]

CHILD = textwrap.dedent(
    """
    import sys, threading, time
    from collections.abc import Sequence
    from tremorlab.fes import ChannelLimits, SafetyConfig, SafetyLayer, StimulationCommand
    from tremorlab.fes.stimulators import Stimulator
    from tremorlab.fes.stimulators.guard import ENDING_SIGNALS, guarded

    class FileStimulator(Stimulator):
        def __init__(self, path: str) -> None:
            super().__init__()
            self.path = path
        def _note(self, what: str) -> None:
            with open(self.path, "a") as f:
                f.write(what + "\\n")
        def start(self, channels: Sequence[int], frequency_hz: float) -> None:
            self._note("start")
        def update(self, command: StimulationCommand) -> None:
            self._note("update")
        def keepalive(self) -> None:
            pass
        def stop(self) -> None:
            self._note("stop")

    mode, path = sys.argv[1], sys.argv[2]
    safety = SafetyLayer(FileStimulator(path), SafetyConfig((ChannelLimits(1, 20.0, 300.0),)))
    armed = threading.Event()

    def session(handle_sigterm: bool) -> None:
        with guarded(safety, monitor_period_s=None, handle_sigterm=handle_sigterm):
            safety.arm(reason="child")
            print("armed", flush=True)
            armed.set()
            time.sleep(30)

    if mode == "sigterm":
        session(True)
    else:  # the session runs on a thread; the main thread ends and the interpreter exits
        threading.Thread(target=session, args=(False,), daemon=True).start()
        # once armed: before, a 0.5 s sleep, and a thread that armed later on a loaded machine
        # left no start and no stop
        armed.wait(20)
    """
)


def _child(mode: str, path: Path, *, nohup: bool = False) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "backend")}

    def ignore_hangups() -> None:  # as nohup does before it runs the command
        signal.signal(signal.SIGHUP, signal.SIG_IGN)

    return subprocess.Popen(
        [sys.executable, "-c", CHILD, mode, str(path)],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
        preexec_fn=ignore_hangups if nohup else None,  # noqa: PLW1509  (a test's own child)
    )


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT])
def test_an_ending_signal_stops_the_stimulator_and_exits_with_128_plus_it(
    tmp_path: Path, sig: signal.Signals
) -> None:
    # SIGTERM: 143. SIGHUP (a closed terminal or ssh session) and SIGQUIT (Ctrl-\\) had ended
    # the process at once, its output on: the calls were only ['start']
    notes = tmp_path / "calls.txt"
    child = _child("sigterm", notes)
    assert child.stdout is not None and child.stdout.readline().strip() == "armed"
    child.send_signal(sig)
    assert child.wait(timeout=20) == 128 + sig
    assert notes.read_text().split() == ["start", "stop"]


def test_under_nohup_a_hangup_stays_ignored(tmp_path: Path) -> None:
    # a process started with nohup asked to outlive its terminal: answering SIGHUP there had
    # stopped a server and every session in it at a closed ssh session
    notes = tmp_path / "calls.txt"
    child = _child("sigterm", notes, nohup=True)
    assert child.stdout is not None and child.stdout.readline().strip() == "armed"
    child.send_signal(signal.SIGHUP)
    time.sleep(0.5)
    assert child.poll() is None and notes.read_text().split() == ["start"]  # still stimulating
    child.send_signal(signal.SIGTERM)
    assert child.wait(timeout=20) == 143
    assert notes.read_text().split() == ["start", "stop"]


def test_interpreter_exit_stops_the_stimulator(tmp_path: Path) -> None:
    notes = tmp_path / "calls.txt"
    child = _child("exit", notes)
    assert child.wait(timeout=20) == 0
    assert notes.read_text().split() == ["start", "stop"]


def test_the_block_ends_the_session_and_restores_the_previous_handler() -> None:
    clock = Clock()
    stim = RecordingStimulator(clock)
    safety = SafetyLayer(stim, SafetyConfig((ChannelLimits(1, 20.0, 300.0),)), clock=clock)
    before = {sig: signal.getsignal(sig) for sig in ENDING_SIGNALS}
    with pytest.raises(RuntimeError), guarded(safety, monitor_period_s=None):
        assert all(signal.getsignal(sig) is not h for sig, h in before.items())
        safety.arm(reason="test")
        raise RuntimeError("the control loop crashed")
    assert all(signal.getsignal(sig) is h for sig, h in before.items())
    assert [c.kind for c in stim.calls] == ["start", "stop"]
    assert safety.state == SafetyState.STOPPED
    with pytest.raises(InterlockError, match="session ended"):
        safety.arm(reason="after the session")


def test_the_monitor_stops_a_hung_loop() -> None:
    stim = RecordingStimulator(time.monotonic)
    safety = SafetyLayer(stim, SafetyConfig((ChannelLimits(1, 20.0, 300.0),)))
    with guarded(safety, monitor_period_s=0.01, handle_sigterm=False):
        safety.arm(reason="test")  # and then no sensor data at all
        deadline = time.monotonic() + 5.0
        while safety.state == SafetyState.ARMED and time.monotonic() < deadline:
            time.sleep(0.01)
        assert "stale sensor data" in safety.stop_reason
        assert stim.calls[-1].kind == "stop"


def test_the_monitor_tells_each_check_when_it_was_due() -> None:
    # due a period after the monitor's clock read before its wait: the wait here wakes 0.25 s
    # late, so each check comes 0.25 s after it was due (what the layer measures a stale stop's
    # lateness from). A due time read after the wait would show no lateness
    clock = Clock()
    seen: list[tuple[float | None, float]] = []

    class LateWake:
        waits = 0

        def wait(self, timeout_s: float) -> bool:
            clock.advance(timeout_s + 0.25)
            self.waits += 1
            return len(seen) == 3 or self.waits > 10  # (bounded: a monitor that never checks)

    class Watched:
        def __init__(self) -> None:
            self.clock = clock

        def check(self, *, due_s: float | None = None) -> None:
            seen.append((due_s, clock()))
            clock.advance(1.0)  # each check at a new time: the next due follows from it

    _monitor(Watched(), LateWake(), 0.01, 0)  # type: ignore[arg-type]
    assert [due for due, _ in seen] == pytest.approx([100.01, 101.27, 102.53])
    assert [at - due for due, at in seen] == pytest.approx([0.25] * 3)  # type: ignore[operator]


def test_a_monitor_whose_clock_read_fails_still_checks_and_goes_on() -> None:
    # the due time cannot be read once: that check judges without it, and the next has one
    clock = Clock()
    seen: list[float | None] = []
    reads = [0]

    class Wake:
        def wait(self, timeout_s: float) -> bool:
            clock.advance(timeout_s)
            return len(seen) == 3

    class Watched:
        def clock(self) -> float:
            reads[0] += 1
            if reads[0] == 2:
                raise OSError("clock read failed")
            return clock()

        def check(self, *, due_s: float | None = None) -> None:
            seen.append(due_s)

    _monitor(Watched(), Wake(), 0.01, 0)  # type: ignore[arg-type]
    assert seen[0] == pytest.approx(100.01) and seen[1] is None
    assert seen[2] == pytest.approx(100.03)


def test_a_monitor_period_that_is_not_positive_is_refused() -> None:
    # 0 or NaN made the monitor loop spin, an infinite or huge period ended its thread (no
    # monitor at all), one longer than half the stale-data limit (75 ms) finds stale data that
    # late; refused before anything starts (20 ms, the session's, and 75 ms are taken)
    stim = RecordingStimulator(Clock())
    safety = SafetyLayer(stim, SafetyConfig((ChannelLimits(1, 20.0, 300.0),)))
    for period in (0.0, -0.02, math.nan, math.inf, 1e10, 1.0, 0.076):
        with (
            pytest.raises(ConfigError, match="the safety monitor's period must be positive"),
            guarded(safety, monitor_period_s=period, handle_sigterm=False),
        ):
            pass
    for period in (0.02, 0.075):
        with guarded(safety, monitor_period_s=period, handle_sigterm=False):
            pass
    assert [c.kind for c in stim.calls] == []


def test_sigterm_shuts_the_layer_down_before_the_previous_handler_runs() -> None:
    # "a SIGTERM handler that shuts the safety layer down (a terminal stop) and then does what
    # the previous handler would have done": a previous handler that returns (one that only
    # sets a flag) must not leave the output on. The handler is called directly: no signal
    clock = Clock()
    stim = RecordingStimulator(clock)
    safety = SafetyLayer(stim, SafetyConfig((ChannelLimits(1, 20.0, 300.0),)), clock=clock)
    seen: list[SafetyState] = []
    old = signal.signal(signal.SIGTERM, lambda signum, frame: seen.append(safety.state))
    try:
        with guarded(safety, monitor_period_s=None):
            safety.arm(reason="test")
            handler = signal.getsignal(signal.SIGTERM)
            assert callable(handler)
            handler(signal.SIGTERM, None)
            assert seen == [SafetyState.STOPPED]  # stopped before the previous handler ran
            assert safety.stop_reason == "SIGTERM received"
            assert [c.kind for c in stim.calls] == ["start", "stop"]
            with pytest.raises(InterlockError, match="SIGTERM"):
                safety.arm(reason="after SIGTERM")
    finally:
        signal.signal(signal.SIGTERM, old)


def test_the_monitor_outlives_a_failing_check() -> None:
    # "the monitor must outlive any single failure": a check that raises once (its clock did)
    # is logged, and the next one still stops a hung loop for stale data
    fail_once = threading.Event()

    def clock() -> float:
        if fail_once.is_set():
            fail_once.clear()
            raise OSError("clock read failed")
        return time.monotonic()

    stim = RecordingStimulator(time.monotonic)
    safety = SafetyLayer(stim, SafetyConfig((ChannelLimits(1, 20.0, 300.0),)), clock=clock)
    with guarded(safety, monitor_period_s=0.01, handle_sigterm=False):
        safety.arm(reason="test")  # and then no sensor data at all
        fail_once.set()
        deadline = time.monotonic() + 5.0  # bounds a hang, times nothing
        while safety.state == SafetyState.ARMED and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not fail_once.is_set()  # the failing check did run
        assert "stale sensor data" in safety.stop_reason
        assert stim.calls[-1].kind == "stop"
