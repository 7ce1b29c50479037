"""The server's copy of a session process's status: fresh before a viewer sees an event.

A page answers an event by asking the server for the status (``GET /live/sessions/{id}``), which
reads the copy the process pushes every 0.1 s; an event must not reach the server before the
status that goes with it (a ``rate_mismatch`` read with ``source.rate_warning`` still null
showed no banner)."""

import json
import multiprocessing
import multiprocessing.connection
import threading
from pathlib import Path

import pytest

from tests.live.conftest import LoopThread
from tests.live.test_session import wait_for
from tremorlab.devices.pty_stream import PtyStreamer
from tremorlab.devices.virtual_patient import TremorParams, VirtualPatient
from tremorlab.live.hub import Hub
from tremorlab.live.process import ProcessSession, _PipeHub
from tremorlab.live.session import LiveConfig
from tremorlab.live.sources import SourceSpec


def _received(conn: multiprocessing.connection.Connection, n: int) -> list[tuple[bytes, str]]:
    out: list[tuple[bytes, str]] = []
    for _ in range(n):
        assert conn.poll(5), f"only {len(out)} of {n} messages"
        data = conn.recv_bytes()
        out.append((data[:1], data[1:].decode()))
    return out


def test_an_event_goes_after_the_status_of_its_moment() -> None:
    server, child = multiprocessing.Pipe(duplex=False)
    hub = _PipeHub(child)
    states = iter(["one", "two"])
    hub.status = lambda: json.dumps({"state": next(states)})
    hub.publish({"type": "update", "t_s": [0.0]})  # an update alone: no status with it
    hub.publish({"type": "event", "kind": "estop", "message": "Emergency stop"})
    hub.publish({"type": "event", "kind": "rate_mismatch", "message": "..."})
    got = _received(server, 5)
    assert [kind for kind, _ in got] == [b"U", b"S", b"E", b"S", b"E"]  # (E: an event)
    assert json.loads(got[1][1]) == {"state": "one"} and "estop" in got[2][1]
    assert json.loads(got[3][1]) == {"state": "two"} and "rate_mismatch" in got[4][1]


def test_a_status_made_before_an_events_does_not_go_out_after_it() -> None:
    # the 0.1 s pusher made its status (before the e-stop) and was about to send it when the
    # e-stop's event came: sent after the event's, it put the server's copy back to "armed"
    server, child = multiprocessing.Pipe(duplex=False)
    hub = _PipeHub(child)
    hub.status = lambda: json.dumps({"fes": "estopped"})
    making, go = threading.Event(), threading.Event()

    def old() -> str:
        making.set()
        go.wait(5)
        return json.dumps({"fes": "armed"})

    pusher = threading.Thread(target=hub.push_status, args=(old,), daemon=True)
    pusher.start()
    assert making.wait(5)
    event = threading.Thread(
        target=hub.publish, args=({"type": "event", "kind": "estop", "message": "x"},)
    )
    event.start()
    go.set()
    pusher.join(5)
    event.join(5)
    got = _received(server, 3)
    assert [(k, json.loads(t).get("fes")) for k, t in got] == [
        (b"S", "armed"),
        (b"S", "estopped"),
        (b"E", None),
    ]


class _Watching(Hub):
    """A server's hub that notes, as each rate_mismatch event arrives from the session process,
    what the server's copy of the status says then."""

    def __init__(self, loop_thread: LoopThread) -> None:
        super().__init__(loop_thread.loop)
        self.session: ProcessSession | None = None
        self.seen: list[object] = []

    def publish_text(self, text: str, *, event: bool = False) -> None:
        if '"rate_mismatch"' in text and self.session is not None:
            self.seen.append(self.session.status()["source"].get("rate_warning"))
        super().publish_text(text, event=event)


def test_a_rate_mismatch_reaches_the_server_after_the_status_that_says_it(
    loop_thread: LoopThread, tmp_path: Path
) -> None:
    # a device whose clock runs at 200 samples a second in a 100 Hz session, in its own process
    # (live_isolation "process", the default): the page that asks for the status on the event
    # must find the warning in it
    patient = VirtualPatient(rate_hz=100.0, seed=0, tremor=TremorParams(frequency_hz=5.0))
    with PtyStreamer(patient, "tlb", link=tmp_path / "imu", chunk_s=0.004) as streamer:
        original = streamer._frame
        streamer._frame = lambda s: original(s)._replace(device_time_s=s.index / 200)  # type: ignore[method-assign,assignment]
        hub = _Watching(loop_thread)
        spec = SourceSpec(kind="serial", protocol="tlb", rate_hz=100.0, port=streamer.port)
        ps = ProcessSession(LiveConfig(spec, tmp_path / "s.tlrec"), hub, session_id=1)
        hub.session = ps
        ps.start()
        try:
            wait_for(lambda: bool(hub.seen), 30, "the rate_mismatch event")
            assert hub.seen[0] is not None and str(hub.seen[0]).startswith(
                "The IMU's own clock gives 200 Hz, not the 100 Hz"
            ), hub.seen
        finally:
            ps.stop()
            hub.close()


class _EstopSession:
    """What the stop socket needs of a session whose e-stop announces itself on the pipe hub,
    as LiveSession.estop does (its event, and before it the status)."""

    stop_path_priority = 0

    def __init__(self, hub: _PipeHub) -> None:
        self.hub = hub
        self.state = "armed"
        self.stops = 0

    def estop(self) -> None:
        self.stops += 1
        self.state = "estopped"
        self.hub.publish({"type": "event", "kind": "estop", "message": "Emergency stop"})

    def status(self) -> dict[str, object]:
        return {"fes": {"state": self.state}}


def _drain(conn: multiprocessing.connection.Connection) -> list[tuple[bytes, str]]:
    out: list[tuple[bytes, str]] = []
    while conn.poll(1.0):
        data = conn.recv_bytes()
        out.append((data[:1], data[1:].decode()))
    return out


def test_a_server_that_stops_reading_its_pipe_holds_up_no_stop(tmp_path: Path) -> None:
    # The server reads the session process's pipe on one ordinary thread; a busy server (a
    # starved thread, a stopped process) leaves it unread, and the pipe fills (64 KB: about a
    # second of updates). Before, every publish waited for room in it: an e-stop through the
    # stop socket stopped the output, then waited in its own announcement for ever, unanswered,
    # and the socket's one thread with it, so the next e-stop through the listener never
    # reached the safety layer (and one through the server's urgent pipe went unanswered, and
    # the server killed the process). Now the pipe is written by a thread of its own.
    import socket

    from tremorlab.live.process import _bind_stop_socket, _serve_stop_socket

    server, child = multiprocessing.Pipe(duplex=False)
    hub = _PipeHub(child)
    session = _EstopSession(hub)
    hub.status = lambda: json.dumps(session.status())

    def fill() -> None:
        for _ in range(128):
            hub.publish({"type": "update", "pad": "x" * 4096})

    filler = threading.Thread(target=fill, daemon=True)
    filler.start()
    filler.join(5)  # more than the pipe holds; the server reads none of it
    listener = _bind_stop_socket(str(tmp_path / "s.sock"))
    serving = threading.Thread(
        target=_serve_stop_socket,
        args=(listener, session, lambda text: hub.push_status(lambda: text)),
        daemon=True,
    )
    serving.start()
    try:
        replies = []
        for _ in range(2):  # the second press too
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as conn:
                conn.settimeout(5)  # bounds a hang only
                conn.connect(str(tmp_path / "s.sock"))
                conn.sendall(b'{"method": "estop"}\n')
                try:
                    replies.append(json.loads(conn.makefile().readline() or "null"))
                except TimeoutError:
                    replies.append(None)
        assert session.stops == 2, "the second e-stop did not reach the session"
        assert [r and r["ok"] for r in replies] == [True, True]
        assert not filler.is_alive()
        # once the server reads again, each event comes after the status of its moment, and
        # updates that could not wait were dropped, not queued without end
        got = _drain(server)
        events = [i for i, (k, t) in enumerate(got) if k == b"E" and '"estop"' in t]
        assert len(events) == 2
        for i in events:
            assert got[i - 1][0] == b"S" and json.loads(got[i - 1][1])["fes"]["state"] == "estopped"
        # of 128 updates and, per e-stop, its status, its event and the socket's status after it
        assert hub.dropped > 0 and len(got) < 128 + 2 * 3
    finally:
        listener.shutdown(socket.SHUT_RDWR)
        listener.close()
        serving.join(5)
        server.close()  # a writer still waiting for room gets EPIPE and ends
        hub.close()
        child.close()


def test_an_urgent_call_outwaits_the_processs_own_stop_and_not_the_devices_watchdog() -> None:
    # the process's stop, with a stimulator slow to acknowledge: the stimulator's lock behind
    # an update awaiting its acknowledgement, then the stop sent up to twice, each awaited as
    # long. Before, the server killed it at 0.5 s, under that 0.6 s: a routine FES disable
    # stored a healthy session as failed, its recording's last flush lost
    import inspect

    from tremorlab.fes.safety import _STOP_ATTEMPTS
    from tremorlab.fes.stimulators.rehastim2 import RehaStim2
    from tremorlab.fes.stimulators.sciencemode2 import WATCHDOG_S
    from tremorlab.live.process import URGENT_ANSWER_S

    ack_s = inspect.signature(RehaStim2).parameters["ack_timeout_s"].default
    own_stop_s = ack_s * (1 + _STOP_ATTEMPTS)
    assert own_stop_s == pytest.approx(0.6)
    assert own_stop_s + 0.3 <= URGENT_ANSWER_S  # (a loaded machine's scheduling)
    assert inspect.signature(ProcessSession).parameters["estop_timeout_s"].default == (
        URGENT_ANSWER_S
    )
    # the stop listener's path waits as long; and a hung process is ended before the
    # device's own watchdog could have acted
    from tremorlab.live.stopsocket import stop_through_socket

    assert inspect.signature(stop_through_socket).parameters["timeout_s"].default == (
        URGENT_ANSWER_S
    )
    assert URGENT_ANSWER_S < WATCHDOG_S


def test_a_session_process_holds_its_files_until_it_ends(
    loop_thread: LoopThread, tmp_path: Path
) -> None:
    # a server killed outright leaves it stopping by itself, writing last: the next start
    # waits for its lock (tests/api/test_live_recover.py)
    from tremorlab.live.journal import session_lock_path, wait_for_session_files

    patient = VirtualPatient(rate_hz=100.0, seed=0, tremor=TremorParams(frequency_hz=5.0))
    with PtyStreamer(patient, "tlb", link=tmp_path / "imu", chunk_s=0.004) as streamer:
        hub = Hub(loop_thread.loop)
        spec = SourceSpec(kind="serial", protocol="tlb", rate_hz=100.0, port=streamer.port)
        recording = tmp_path / "live" / "7.tlrec"
        ps = ProcessSession(LiveConfig(spec, recording), hub, session_id=7)
        ps.start()
        try:
            assert not wait_for_session_files(recording, 0.0)  # held while it runs
        finally:
            ps.stop()
            hub.close()
    assert wait_for_session_files(recording, 0.0)  # let go when it ended (and removed)
    assert not session_lock_path(recording).exists()
