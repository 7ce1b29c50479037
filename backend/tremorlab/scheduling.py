"""Real-time scheduling for the threads a live session must not keep waiting.

Why: on a busy machine the kernel's fair scheduler lets a woken thread wait in the run queue
behind every other runnable one. bench/live.py (16 sessions at 100 Hz on 2 cores) found the
per-sample reader waiting 10-50 ms there for a few frames in every hundred (measured from the
thread's own ``/proc/thread-self/schedstat``), which was its whole p99. A thread under
``SCHED_FIFO`` runs as soon as it wakes, ahead of every ordinary thread of the machine (the web
server, report workers, viewers, the virtual patient); its work per wake-up is short and
bounded, and the kernel's real-time throttling (``kernel.sched_rt_runtime_us``, 95 % by
default) keeps the rest of the machine alive whatever happens.

What gets it (docs/live.md): each session's reader (frame -> tracker -> controller -> safety
step) at ``Settings.live_realtime_priority``, and the stop paths one above it (the safety
layer's stale-data monitor, the stimulator driver's acknowledgement reader, the e-stop and
FES-disable command thread), so no sample work of any session runs ahead of a stop path. The
reader is made real-time only when the stop paths' priority is permitted too
(:func:`probe_realtime` first): a reader above its own stop paths would be worse than none.

It needs permission: root, ``CAP_SYS_NICE``, or a ``RLIMIT_RTPRIO`` of at least the stop
paths' priority (the reader's + 1; for example ``LimitRTPRIO=`` in a systemd unit, ``--ulimit
rtprio=`` for Docker). Without it the thread stays under the normal scheduler and
:func:`make_current_thread_realtime` says why in one line; nothing fails.
``SCHED_RESET_ON_FORK`` is set, so threads and processes the thread starts do not inherit the
priority.
"""

import logging
import os
import threading

__all__ = [
    "MAX_PRIORITY",
    "check_priority",
    "describe_current_thread",
    "make_current_thread_realtime",
    "probe_realtime",
    "try_realtime",
]

log = logging.getLogger(__name__)

MAX_PRIORITY = 98  # 99 is the kernel's own (watchdogs, migration)
_warned: set[int] = set()
_warn_lock = threading.Lock()


def check_priority(priority: int, *, highest: int = MAX_PRIORITY) -> int:
    """``priority`` if it is an int in 0 (off) to ``highest``; else ValueError, one sentence."""
    if not (isinstance(priority, int) and 0 <= priority <= highest):
        raise ValueError(f"a real-time priority is 0 (off) to {highest}, not {priority!r}")
    return priority


def make_current_thread_realtime(priority: int) -> str:
    """Put the calling thread under ``SCHED_FIFO`` at ``priority`` (1-98); 0 leaves it alone.

    Returns
    -------
    str
        What the thread runs under afterwards: ``"SCHED_FIFO 10"``, or ``"normal"`` with the
        reason (``"normal (not permitted: ...)"``). A refusal is logged once per priority.

    Raises
    ------
    ValueError
        If ``priority`` is outside 0-98.
    """
    if check_priority(priority) == 0:
        return "normal (real-time priority off)"
    if not hasattr(os, "sched_setscheduler"):
        return "normal (no SCHED_FIFO on this platform)"
    try:
        # pid 0 is the calling thread: on Linux the policy is per thread
        os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(priority))
    except OSError as err:
        reason = err.strerror or str(err)
        with _warn_lock:
            first = priority not in _warned
            _warned.add(priority)
        if first:
            log.warning(
                "real-time priority %d refused (%s): the threads that asked for it run under "
                "the normal scheduler; grant CAP_SYS_NICE or an RLIMIT_RTPRIO of at least %d "
                "(docs/deployment.md)",
                priority,
                reason,
                priority,
            )
        return f"normal (not permitted: {reason})"
    return describe_current_thread()


def describe_current_thread() -> str:
    """The calling thread's scheduling, e.g. ``"SCHED_FIFO 10"`` or ``"normal"``."""
    if not hasattr(os, "sched_getscheduler"):
        return "normal"
    policy = os.sched_getscheduler(0) & ~getattr(os, "SCHED_RESET_ON_FORK", 0)
    if policy == os.SCHED_FIFO:
        return f"SCHED_FIFO {os.sched_getparam(0).sched_priority}"
    if policy == getattr(os, "SCHED_RR", -1):
        return f"SCHED_RR {os.sched_getparam(0).sched_priority}"
    return "normal"


def try_realtime(priority: int) -> str:
    """:func:`make_current_thread_realtime` for a thread's first line: never raises (a thread
    that must run, such as a safety monitor, runs normally rather than not at all)."""
    try:
        return make_current_thread_realtime(priority)
    except Exception as err:  # a bad value or an odd platform: log, go on normally
        log.exception("real-time priority %r could not be applied", priority)
        return f"normal (could not apply: {err})"


def probe_realtime(priority: int) -> str:
    """Whether a thread of this process may run under ``SCHED_FIFO`` at ``priority``: what a
    short-lived thread got (``"SCHED_FIFO N"`` or ``"normal (...)"``); nothing else changes."""
    out: list[str] = []
    probe = threading.Thread(
        target=lambda: out.append(try_realtime(priority)), name="realtime-probe", daemon=True
    )
    probe.start()
    probe.join()
    return out[0] if out else "normal (the probe did not run)"
