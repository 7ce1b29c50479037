"""Real-time scheduling of the threads a live session must not keep waiting."""

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from tremorlab.scheduling import (
    describe_current_thread,
    make_current_thread_realtime,
    probe_realtime,
    try_realtime,
)

ROOT = Path(__file__).resolve().parents[1]
root_only = pytest.mark.skipif(
    os.geteuid() != 0 or not probe_realtime(11).startswith("SCHED_FIFO"),
    reason="needs root with CAP_SYS_NICE to grant and to withhold the permission (CI's is)",
)


def _in_thread(fn):  # type: ignore[no-untyped-def]
    """Run ``fn`` on a fresh thread (the policy is per thread); its result."""
    out: list[object] = []
    t = threading.Thread(target=lambda: out.append(fn()))
    t.start()
    t.join()
    return out[0]


def test_priority_zero_leaves_the_thread_alone() -> None:
    said, after = _in_thread(lambda: (make_current_thread_realtime(0), describe_current_thread()))
    assert (said, after) == ("normal (real-time priority off)", "normal")


def test_try_realtime_never_raises_and_the_probe_changes_nothing() -> None:
    assert try_realtime(1000).startswith("normal (could not apply: a real-time priority is 0")
    assert try_realtime("10").startswith("normal (could not apply:")  # type: ignore[arg-type]
    probe_realtime(7)
    assert describe_current_thread() == "normal"


@pytest.mark.parametrize("bad", [-1, 99, 1000])
def test_a_priority_outside_0_to_98_is_refused_in_one_sentence(bad: int) -> None:
    with pytest.raises(ValueError, match="0 \\(off\\) to 98"):
        make_current_thread_realtime(bad)


@root_only
def test_the_thread_gets_sched_fifo_and_what_it_starts_does_not() -> None:
    def body() -> tuple[str, str, str]:
        said = make_current_thread_realtime(7)
        child: list[str] = []
        t = threading.Thread(target=lambda: child.append(describe_current_thread()))
        t.start()
        t.join()
        return said, describe_current_thread(), child[0]

    said, now, child = _in_thread(body)
    assert said == now == "SCHED_FIFO 7"
    assert child == "normal"  # SCHED_RESET_ON_FORK: a thread it starts is ordinary
    assert describe_current_thread() == "normal"  # the test's own thread is untouched


_AS_NOBODY = """
import json, logging, os, resource, sys
logging.basicConfig(stream=sys.stderr, level=logging.WARNING, format="%(message)s")
try:
    resource.setrlimit(resource.RLIMIT_RTPRIO, (int(sys.argv[1]),) * 2)
except ValueError:  # root without CAP_SYS_RESOURCE (a container) cannot raise the hard limit
    sys.exit(3)
from tremorlab.scheduling import make_current_thread_realtime  # before: nobody cannot read it
os.setgroups([]); os.setgid(65534); os.setuid(65534)  # no CAP_SYS_NICE from here on
print(json.dumps([make_current_thread_realtime(p) for p in (5, 11, 11)]))
"""


@root_only
@pytest.mark.parametrize(
    ("rtprio", "expected", "warnings"),
    [
        (0, ["not permitted"] * 3, 2),  # an ordinary user with no RLIMIT_RTPRIO
        (5, ["SCHED_FIFO 5", "not permitted", "not permitted"], 1),  # the limit is the ceiling
        (20, ["SCHED_FIFO 5", "SCHED_FIFO 11", "SCHED_FIFO 11"], 0),
    ],
)
def test_without_permission_the_thread_stays_normal_and_says_why_once(
    rtprio: int, expected: list[str], warnings: int
) -> None:
    proc = subprocess.run(
        [sys.executable, "-c", _AS_NOBODY, str(rtprio)],
        capture_output=True,
        check=False,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONPATH": str(ROOT / "backend")},
        cwd="/",
    )
    if proc.returncode == 3:
        pytest.skip(f"this machine's RLIMIT_RTPRIO cannot be raised to {rtprio}")
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout)
    for said, want in zip(got, expected, strict=True):
        if want == "not permitted":
            assert said == "normal (not permitted: Operation not permitted)"
        else:
            assert said == want
    refusals = [line for line in proc.stderr.splitlines() if "refused" in line]
    assert len(refusals) == warnings  # once per refused priority, however often asked
    for line in refusals:
        assert "CAP_SYS_NICE" in line and "RLIMIT_RTPRIO" in line
