"""A stimulator that stops answering, during closed-loop FES on the virtual patient.

Over real ptys (tests/live/test_session.py's sessions): the emulated RehaStim 2 goes deaf (the
line towards it is cut), or keeps listening but stops acknowledging, or reports an electrode
error. Each time stimulation stops, the live session says so (``fes.enabled`` false,
``fes.state`` stopped with the reason, ``stop_confirmed`` when the device could not confirm,
and a ``stimulation_stopped`` event), and it goes on tracking and recording. Times are bounds
that tell the mechanisms apart (our stop vs. the device's 1.2 s watchdog), not speed targets.
"""

import time

import pytest

from tests.live.conftest import loop_thread  # noqa: F401  (fixture)
from tests.live.test_session import FES, _stimulating, make_session, wait_for  # noqa: F401
from tremorlab.errors import TremorLabError
from tremorlab.fes.stimulators.sciencemode2 import Command
from tremorlab.live.session import LiveSession


def _running_with_fes(session: LiveSession) -> None:
    wait_for(lambda: session.status()["tracking"], 15, "tracking")
    if session.state != "recording":
        session.record()
    session.enable_fes()
    wait_for(lambda: _stimulating(session), 20, "stimulation to start")


def _goes_on(session: LiveSession, viewer: object) -> None:
    """Still recording, tracking, publishing."""
    samples = session.status()["recording"]["samples"]
    updates = len(viewer.of_type("update"))  # type: ignore[attr-defined]
    wait_for(lambda: session.status()["recording"]["samples"] > samples + 200, 10, "samples")
    wait_for(lambda: len(viewer.of_type("update")) > updates + 10, 5, "updates")  # type: ignore[attr-defined]
    st = session.status()
    assert session.state == "recording" and st["tracking"] and st["error"] == ""


def _stop_events(viewer: object) -> list[str]:
    return [
        m["message"]
        for m in viewer.of_type("event")  # type: ignore[attr-defined]
        if m["kind"] == "stimulation_stopped"
    ]


def test_a_deaf_stimulator_is_noticed_and_the_session_goes_on(make_session) -> None:  # type: ignore[no-untyped-def]  # noqa: F811
    session, viewer = make_session(fes=FES)
    _running_with_fes(session)
    em = session._sources.emulator
    t0 = time.monotonic()
    em.set_deaf()
    wait_for(lambda: not session.status()["fes"]["enabled"], 3, "the session to notice")
    # the stop it then sends waits for its acknowledgement (200 ms) before giving up
    wait_for(lambda: session.status()["fes"]["stop_confirmed"] is False, 2, "the stop to fail")
    fes = session.status()["fes"]
    assert fes["state"] == "stopped" and fes["stop_confirmed"] is False
    assert fes["stop_reason"].startswith("device error: no acknowledgement of ")
    wait_for(lambda: len(_stop_events(viewer)) == 1, 2, "the stimulation_stopped event")
    assert "no acknowledgement" in _stop_events(viewer)[0]
    # the line is cut, so only the device's own watchdog can end its output
    wait_for(lambda: not _stimulating(session), 3, "the device's output to stop")
    stop = next(e for e in em.events if e.host_time_s >= t0 and not e.output.active)
    assert stop.kind == "watchdog"
    _goes_on(session, viewer)
    with pytest.raises(TremorLabError):  # no restart while the device cannot be reached
        session.enable_fes()
    em.set_deaf(False)
    time.sleep(1.3)  # the device's watchdog window, after which arming is allowed again
    session.enable_fes()
    wait_for(lambda: _stimulating(session), 20, "stimulation to restart on request")
    assert len(_stop_events(viewer)) == 1


def test_unacknowledged_commands_and_an_electrode_error_stop_stimulation(make_session) -> None:  # type: ignore[no-untyped-def]  # noqa: F811
    session, viewer = make_session(fes=FES)
    _running_with_fes(session)
    em = session._sources.emulator
    silent = (
        Command.START_CHANNEL_LIST_MODE,
        Command.STOP_CHANNEL_LIST_MODE,
        Command.GET_STIMULATION_MODE,
    )
    t0 = time.monotonic()
    for cmd in silent:
        em.set_ack_policy(cmd, "drop")  # the device listens but never answers
    wait_for(lambda: session.status()["fes"]["stop_confirmed"] is False, 3, "the session")
    wait_for(lambda: not _stimulating(session), 1.0, "the output to stop")
    stop = next(e for e in em.events if e.host_time_s >= t0 and not e.output.active)
    assert stop.kind == "stop"  # our stop reached the device, before its watchdog
    fes = session.status()["fes"]
    assert fes["state"] == "stopped" and fes["stop_confirmed"] is False
    assert "no acknowledgement" in fes["stop_reason"]
    _goes_on(session, viewer)

    for cmd in silent:
        em.set_ack_policy(cmd, "ok")
    time.sleep(1.3)
    _running_with_fes(session)
    t1 = time.monotonic()
    em.report_error(-2)
    wait_for(lambda: not session.status()["fes"]["enabled"], 3, "the session to notice")
    # the device turns its output off before it reports: before, the emulator reported first,
    # and a session quick to stop was seen here with the output still on
    assert not _stimulating(session)
    # the controller's updates may reach the device between t1 and the error; after the error
    # the device's output stays off (nothing restarted it)
    after = [e for e in em.events if e.host_time_s >= t1]
    error = next(i for i, e in enumerate(after) if e.kind == "error")
    assert all(e.kind == "update" for e in after[:error])
    assert not any(e.output.active for e in after[error:])
    fes = session.status()["fes"]
    assert "electrode error" in fes["stop_reason"] and fes["state"] == "stopped"
    wait_for(lambda: len(_stop_events(viewer)) == 2, 2, "the second stimulation_stopped event")
    assert "electrode error" in _stop_events(viewer)[1]
    _goes_on(session, viewer)
