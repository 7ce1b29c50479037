"""Signals to a session process (``live_isolation = "process"``, the default), with the IMU and
the emulated RehaStim 2 in this process, as real hardware would be: what the device does is
seen here after the session process acts, or dies."""

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.live.conftest import LoopThread
from tests.live.test_session import FES, wait_for
from tremorlab.devices.pty_stream import PtyStreamer
from tremorlab.devices.virtual_patient import TremorParams, VirtualPatient
from tremorlab.errors import DeviceError
from tremorlab.fes.joint import TABLE_I
from tremorlab.fes.safety import InterlockError
from tremorlab.fes.stimulators.emulator import ScienceMode2Emulator
from tremorlab.live.hub import Hub
from tremorlab.live.journal import journal_path, read_journal
from tremorlab.live.process import _SIGTERM_GRACE_S, URGENT_ANSWER_S, ProcessSession
from tremorlab.live.session import LiveConfig
from tremorlab.live.sources import SourceSpec
from tremorlab.recordings import read_recording


@pytest.fixture
def sigterm_grace_s() -> float:
    """How long the session process waits for a stop after SIGTERM (its default)."""
    return _SIGTERM_GRACE_S


@pytest.fixture
def stimulating(
    loop_thread: LoopThread, tmp_path: Path, sigterm_grace_s: float
) -> Iterator[tuple[ProcessSession, ScienceMode2Emulator]]:
    """A session process stimulating through the emulator, and the emulator."""
    wrist = TABLE_I.with_(model="impedance", B_a=0.05, gravity_factor=0.0)
    patient = VirtualPatient(
        rate_hz=100.0, seed=0, wrist=wrist, tremor=TremorParams(frequency_hz=5.0)
    )
    with (
        PtyStreamer(patient, "tlb", link=tmp_path / "imu", chunk_s=0.004) as streamer,
        ScienceMode2Emulator(on_stimulation=FES.mapping.sink(patient.set_stimulation)) as em,
    ):
        spec = SourceSpec(
            kind="serial",
            protocol="tlb",
            rate_hz=100.0,
            port=streamer.port,
            stimulator_port=em.port,
        )
        hub = Hub(loop_thread.loop)
        ps = ProcessSession(
            LiveConfig(spec, tmp_path / "s.tlrec", fes=FES),
            hub,
            session_id=1,
            sigterm_grace_s=sigterm_grace_s,
        )
        ps.start()
        try:
            wait_for(lambda: ps.status().get("tracking"), 30, "tracking")
            ps.enable_fes()
            wait_for(lambda: em.stimulating, 30, "stimulation")
            yield ps, em
        finally:
            if not ps._ended:
                ps.stop()
            hub.close()


def test_sigterm_ends_a_session_process_stimulation_at_once_and_for_good(
    stimulating: tuple[ProcessSession, ScienceMode2Emulator],
) -> None:
    # a service manager's stop sends SIGTERM to every process of the service at once; before,
    # the session process died of it without a stop, and the device's own watchdog ended the
    # output 1.2 s later
    ps, em = stimulating
    t0 = time.monotonic()
    os.kill(ps.status()["process"]["pid"], signal.SIGTERM)
    wait_for(lambda: not em.stimulating, 3.0, "the output to end")
    end = next(e for e in em.events if e.host_time_s >= t0 and not e.output.active)
    # our stop, not the watchdog (1.2 s): its kind says so; the bound has room for a loaded
    # machine's wake-ups of the handler, the stop thread and the emulator
    assert end.kind == "stop" and end.host_time_s - t0 < 1.0
    # the session goes on (recording, status) until the server stops it; FES stays off
    fes = ps._call("status")["fes"]
    assert fes["state"] == "stopped" and fes["stop_reason"] == "SIGTERM received"
    with pytest.raises(InterlockError):
        ps.enable_fes()
    assert ps.stop().status["fes"]["stop_reason"] == "SIGTERM received"


@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGQUIT])
def test_sighup_and_sigquit_end_a_session_process_stimulation_as_sigterm_does(
    stimulating: tuple[ProcessSession, ScienceMode2Emulator], sig: signal.Signals
) -> None:
    # a foreground server's terminal or ssh session closed sends SIGHUP to the whole process
    # group; Ctrl-\\ sends SIGQUIT. Before, either killed the session process at once: the
    # output ran on until the device's watchdog (1.19 s), and no stop was in its log
    ps, em = stimulating
    t0 = time.monotonic()
    os.kill(ps.status()["process"]["pid"], sig)
    wait_for(lambda: not em.stimulating, 3.0, "the output to end")
    end = next(e for e in em.events if e.host_time_s >= t0 and not e.output.active)
    # our stop, not the watchdog (1.2 s): its kind says so; the bound has room for a loaded
    # machine's wake-ups of the handler, the stop thread and the emulator
    assert end.kind == "stop" and end.host_time_s - t0 < 1.0
    reason = f"{sig.name} received"
    assert ps._call("status")["fes"]["stop_reason"] == reason
    outcome = ps.stop()
    assert outcome.status["fes"]["stop_reason"] == reason
    assert any(r.kind == "stop" for r in outcome.stimulation)


def test_sigint_leaves_a_session_process_to_the_servers_orderly_stop(
    stimulating: tuple[ProcessSession, ScienceMode2Emulator],
) -> None:
    # Ctrl-C in a terminal reaches the whole process group; the server answers it by stopping
    # every session, stimulation first. Before, the session process died of KeyboardInterrupt
    # and the server's stop found it gone
    ps, em = stimulating
    os.kill(ps.status()["process"]["pid"], signal.SIGINT)
    time.sleep(0.5)
    assert ps._alive() and em.stimulating
    t0 = time.monotonic()
    outcome = ps.stop()
    end = next(e for e in em.events if e.host_time_s >= t0 and not e.output.active)
    assert end.kind == "stop" and outcome.status["fes"]["state"] == "stopped"


def test_a_session_process_ended_for_not_answering_an_e_stop_says_why(
    stimulating: tuple[ProcessSession, ScienceMode2Emulator],
) -> None:
    # A stopped (SIGSTOP, a debugger) or hung session process cannot stop its stimulator: the
    # server ends it when an e-stop goes unanswered for 1 s, its ports close and the
    # device's own watchdog ends the output. Before, its status and its stored session said
    # only "the live session process died": the e-stop that ended it was not recorded
    ps, em = stimulating
    pid = ps.status()["process"]["pid"]
    for _attempt in range(5):
        wait_for(lambda: em.stimulating, 30, "stimulation")
        os.kill(pid, signal.SIGSTOP)
        time.sleep(0.3)  # a stop already on its way reaches the device (its watchdog: 1.2 s)
        if em.stimulating:
            break
        # the session had stopped it itself just before (on a loaded machine its IMU data
        # went stale: a stop of ours, not the scene under test): again
        os.kill(pid, signal.SIGCONT)
        ps.enable_fes()
    ps.estop()  # never raises: unanswered, the process is ended
    assert not ps._alive()
    wait_for(lambda: not em.stimulating, 3.0, "the device's watchdog")
    assert em.events[-1].kind == "watchdog"  # nothing of ours reached it: the device did it
    st = ps.status()
    assert st["state"] == "failed" and st["fes"]["stop_confirmed"] is False
    why = f"it did not answer 'estop' within {URGENT_ANSWER_S:g} s"
    assert why in st["error"] and why in st["fes"]["stop_reason"], st
    assert "watchdog" in st["fes"]["stop_reason"]
    outcome = ps.stop()
    assert why in outcome.status["error"]  # what the stored session's summary keeps
    # its log ends with the output off, and says how: before, its last record was an update
    # at 19 mA, as if the current had never stopped
    last = outcome.stimulation[-1]
    assert last.kind == "stop" and last.state == "stopped", outcome.stimulation[-3:]
    assert why in last.message and "watchdog" in last.message
    assert last.time_s >= outcome.stimulation[-2].time_s


# its grace, 10 s by default, shortened: what ends it is the same
@pytest.mark.parametrize("sigterm_grace_s", [2.0])
def test_after_sigterm_a_session_process_nobody_stops_ends_by_itself(
    stimulating: tuple[ProcessSession, ScienceMode2Emulator],
) -> None:
    # multiprocessing's exit hook terminates its children and then waits for them: before,
    # a session process that answered SIGTERM by halting only kept its server from exiting
    ps, em = stimulating
    ps.record()
    time.sleep(1.0)
    os.kill(ps.status()["process"]["pid"], signal.SIGTERM)
    wait_for(lambda: not em.stimulating, 3.0, "the output to end")
    # its grace (2 s here), then its own stop (recorder and journal flushed: seconds on a
    # loaded machine: CI once took over 15 s in all, with the default grace of 10 s)
    t0 = time.monotonic()
    ps._join(60.0)  # (the pipe's reader reaps it too: one reaper at a time)
    print(f"ended {time.monotonic() - t0:.1f} s after the output stopped")
    assert not ps._alive() and ps._proc.exitcode == 0
    outcome = ps.stop()  # what it left: the recording it closed, as a dead session's
    assert outcome.status["state"] == "failed" and outcome.recording_path is not None
    assert read_recording(outcome.recording_path).n_samples > 50


class _StoppedSession:
    """What the stop socket needs of a session: the stops and the status after them."""

    stop_path_priority = 0

    def __init__(self) -> None:
        self.state = "armed"

    def estop(self) -> None:
        self.state = "estopped"

    def disable_fes(self) -> None:
        self.state = "stopped"

    def status(self) -> dict[str, object]:
        return {"fes": {"state": self.state}}


def test_a_stop_through_the_stop_socket_pushes_its_status_to_the_server(tmp_path: Path) -> None:
    # the server's copy of the status is pushed every 0.1 s; a page that asked the main port
    # right after the stop listener's answer read "armed" from it. The status after the stop
    # now goes to the server too, once the answer is sent
    import json
    import socket
    import threading

    from tremorlab.live.process import _bind_stop_socket, _serve_stop_socket

    path = tmp_path / "s.sock"
    listener = _bind_stop_socket(str(path))
    pushed: list[str] = []
    session = _StoppedSession()
    serving = threading.Thread(
        target=_serve_stop_socket, args=(listener, session, pushed.append), daemon=True
    )
    serving.start()
    try:
        replies = []
        for method in ("estop", "bogus", "disable_fes"):
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as conn:
                conn.connect(str(path))
                conn.sendall(json.dumps({"method": method}).encode() + b"\n")
                replies.append(json.loads(conn.makefile().readline()))
        assert [r["ok"] for r in replies] == [True, False, True]
        assert replies[0]["status"] == {"fes": {"state": "estopped"}}
        assert replies[2]["status"] == {"fes": {"state": "stopped"}}
        # one connection at a time, each pushed after its answer: once the third's push is
        # in, a push the refused request made would be in too (before, the refused request's
        # "pushes nothing" was checked as soon as its answer came, before any push of it could)
        wait_for(lambda: len(pushed) >= 2, 5, "the pushes")
        assert [json.loads(p) for p in pushed] == [replies[0]["status"], replies[2]["status"]]
    finally:
        listener.shutdown(socket.SHUT_RDWR)  # wakes its accept(): the thread ends
        listener.close()
        serving.join(5)
    assert not serving.is_alive()


def test_a_server_gone_during_a_command_is_a_stop_in_the_log(
    stimulating: tuple[ProcessSession, ScienceMode2Emulator],
) -> None:
    # the server dies (killed, out of memory) while a command is on its way: the session
    # process's answer finds the pipe broken. Before, that BrokenPipeError ended the process
    # without its session's stop: the exit hook stopped the device, but the journal the next
    # server stores ended on an update, current that never stopped
    ps, em = stimulating
    t0 = time.monotonic()
    ps._commands.send(("status", {}))
    ps._commands.close()
    wait_for(lambda: not em.stimulating, 5.0, "the output to end")
    end = next(e for e in em.events if e.host_time_s >= t0 and not e.output.active)
    assert end.kind == "stop"
    wait_for(lambda: not ps._alive(), 15.0, "the process to end")
    ps._ended = True
    _header, records = read_journal(journal_path(ps.config.recording_path))
    assert records[-1].kind == "stop", [r.kind for r in records[-3:]]


def test_a_late_answer_is_not_taken_for_the_next_commands(
    stimulating: tuple[ProcessSession, ScienceMode2Emulator],
) -> None:
    # a command that times out leaves its answer in the pipe: before, the next command read it
    # as its own (here the status would have been the trial just started). The process is
    # held (SIGSTOP) so that the first command's answer comes late
    ps, _em = stimulating
    ps.record()
    pid = ps.status()["process"]["pid"]
    os.kill(pid, signal.SIGSTOP)
    try:
        with pytest.raises(DeviceError, match="did not answer 'start_trial'"):
            ps._call("start_trial", task="postural", side=None, condition="late", timeout_s=0.2)
    finally:
        os.kill(pid, signal.SIGCONT)
    status = ps._call("status")
    assert isinstance(status, dict) and "state" in status, status
    assert ps._call("end_trial") is not None  # the trial had started, and the pipe is in step


def test_an_e_stop_ended_for_no_answer_is_unconfirmed_whatever_the_last_status_said(
    stimulating: tuple[ProcessSession, ScienceMode2Emulator],
) -> None:
    # the safety layer says "estopped" before the device's acknowledgement comes: a process
    # that pushed that status and was then ended for not answering the e-stop had said
    # stop_confirmed true, and the dashboard showed a green "E-stop sent" (2 of 5 in a review)
    ps, em = stimulating
    pid = ps.status()["process"]["pid"]
    os.kill(pid, signal.SIGSTOP)
    with ps._lock:  # its last push, made between the latch and the acknowledgement
        ps._status = {
            **ps._status,
            "fes": {**ps._status["fes"], "state": "estopped", "stop_confirmed": True},
        }
    ps.estop()  # unanswered: ended
    st = ps.status()
    assert st["fes"]["stop_confirmed"] is False and st["source"]["state"] == "closed"
    wait_for(lambda: not em.stimulating, 3.0, "the device's watchdog")
