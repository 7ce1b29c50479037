"""Process-level guards of a stimulation session: SIGTERM, interpreter exit, a stale-data monitor.

``with guarded(safety): ...`` installs, for the duration of the block,

- a handler of each signal whose default action ends the process and that a stimulating process
  meets in practice (:data:`ENDING_SIGNALS`: SIGTERM, a service manager's stop or ``kill``;
  SIGHUP, the terminal or ssh session closed; SIGQUIT, Ctrl-\\; one the process ignores, SIGHUP
  under ``nohup``, stays ignored), on the main thread only, where
  Python runs signal handlers: it shuts the safety layer down (a terminal stop) and then does what
  the previous handler would have done (raise ``SystemExit(128 + signum)`` for the default
  action, 143 for SIGTERM); the previous handlers are restored on exit. (Before, only SIGTERM:
  SIGHUP and SIGQUIT ended the process with the output on, until the device's watchdog);
- an ``atexit`` hook that shuts it down if the interpreter exits inside the block (unregistered
  on exit);
- a monitor thread calling :meth:`SafetyLayer.check` every ``monitor_period_s``, so stale
  sensor data stop the output even when the control loop itself hangs;

and always shuts the safety layer down when the block ends, by any route. The stop cannot be
guarded against ``SIGKILL`` or a power cut: then the device's own watchdog stops it (1.2 s on a
RehaStim 2), which is why the safety layer never lets anything else feed that watchdog.

This lives in ``fes.stimulators`` (the I/O side) because it touches signals and threads.
"""

import atexit
import logging
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

from tremorlab.errors import ConfigError
from tremorlab.fes.safety import SafetyLayer
from tremorlab.scheduling import check_priority, try_realtime

__all__ = ["ENDING_SIGNALS", "answered_signals", "guarded", "signal_reason"]

ENDING_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)
"""The signals whose default action ends a process at once, with no stop and no ``atexit``, and
that a stimulating process meets in practice; each one is answered with a stop first."""


def answered_signals() -> list[signal.Signals]:
    """The :data:`ENDING_SIGNALS` this process does not ignore: one started under ``nohup``
    (SIGHUP ignored) keeps running when its terminal closes, as it asked to (answering SIGHUP
    there had stopped a server and its sessions at a closed ssh session)."""
    return [sig for sig in ENDING_SIGNALS if signal.getsignal(sig) is not signal.SIG_IGN]


def signal_reason(signum: int) -> str:
    """The stop reason of an ending signal: ``"SIGTERM received"``."""
    return f"{signal.Signals(signum).name} received"


log = logging.getLogger("tremorlab.fes.guard")


@contextmanager
def guarded(
    safety: SafetyLayer,
    *,
    monitor_period_s: float | None = 0.02,
    handle_sigterm: bool = True,
    realtime_priority: int = 0,
) -> Iterator[SafetyLayer]:
    """Guard a stimulation session (see the module docstring); yields ``safety``.

    Parameters
    ----------
    monitor_period_s : float or None, s
        Period of the stale-data monitor; None disables it (the caller then calls ``check``).
    handle_sigterm : bool
        Install the handlers of :data:`ENDING_SIGNALS` (only possible on the main thread;
        skipped elsewhere with a warning, the process owner's shutdown path must then end the
        session).
    realtime_priority : int
        Run the monitor under ``SCHED_FIFO`` at this priority (0: the normal scheduler), above
        the per-sample work; see :mod:`tremorlab.scheduling`.
    """
    check_priority(realtime_priority)  # bad input is the caller's error, before anything starts
    most_s = safety.config.stale_after_s / 2
    if monitor_period_s is not None and not 0 < monitor_period_s <= most_s:
        # (0 or NaN spun the loop; an infinite or huge wait ended the monitor's thread: no
        # monitor; one longer than the stale-data limit found stale data a period late)
        raise ConfigError(
            "the safety monitor's period must be positive and at most half the stale-data "
            f"limit ({most_s * 1000:g} ms), not {monitor_period_s!r} s"
        )
    previous: dict[int, Any] = {}
    if handle_sigterm and threading.current_thread() is threading.main_thread():

        def on_signal(signum: int, frame: FrameType | None) -> None:
            safety.shutdown(signal_reason(signum))
            before = previous.get(signum, signal.SIG_DFL)
            if callable(before):
                before(signum, frame)
            elif before != signal.SIG_IGN:
                raise SystemExit(128 + signum)

        for ending in answered_signals():
            previous[ending] = signal.signal(ending, on_signal)
    elif handle_sigterm:
        log.warning("signal handlers not installed: guarded() is not on the main thread")

    def at_exit() -> None:
        safety.shutdown("process exit")

    atexit.register(at_exit)
    halt = threading.Event()
    monitor: threading.Thread | None = None
    if monitor_period_s is not None:
        period = float(monitor_period_s)
        monitor = threading.Thread(
            target=_monitor,
            args=(safety, halt, period, realtime_priority),
            name="fes-safety-monitor",
            daemon=True,
        )
        monitor.start()
    try:
        yield safety
    finally:
        try:
            safety.shutdown("session ended")
        finally:
            halt.set()
            if monitor is not None:
                monitor.join(timeout=1.0)
            atexit.unregister(at_exit)
            for number, handler in previous.items():
                signal.signal(number, handler)


def _monitor(safety: SafetyLayer, halt: threading.Event, period_s: float, priority: int) -> None:
    try_realtime(priority)  # refused or failed: the normal scheduler, said once; never raises
    while True:
        # each check is due a period after the clock read before its wait: the layer tells a
        # stale-data stop that the check's own lateness explains (this computer held up) from
        # the sensor's. (The layer's clock, the wait's real time: the same in a session)
        try:
            due_s: float | None = safety.clock() + period_s
        except Exception:  # (a clock that failed: the check then judges without it)
            due_s = None
        if halt.wait(period_s):
            return
        try:
            safety.check(due_s=due_s)
        except Exception:  # the monitor must outlive any single failure
            log.exception("safety check failed")
