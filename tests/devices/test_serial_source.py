"""SerialSource through real ptys (the virtual patient) and pyserial's loop:// and socket://."""

import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from tremorlab.devices import (
    Frame,
    PortInfo,
    PtyStreamer,
    SerialSource,
    StateChange,
    VirtualPatient,
    find_port,
    make_protocol,
)
from tremorlab.devices.ports import port_trouble
from tremorlab.errors import DeviceError


def _until(cond: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def test_1000_hz_for_10_s_every_frame_in_order() -> None:
    patient = VirtualPatient(rate_hz=1000, seed=4)
    got: list[Frame] = []
    with (
        PtyStreamer(patient, "tlb", log_size=15_000) as streamer,
        SerialSource(streamer.port, protocol="tlb", on_frame=got.append) as src,
    ):
        assert src.wait_for("streaming", 10)
        assert _until(lambda: len(got) >= 10_000, 60)
    counters = [f.counter for f in got]
    first = counters[0]
    assert counters == list(range(first, first + len(got)))  # every frame, in order
    s = src.parser_stats
    assert s.sequence_gaps == s.checksum_failures == s.bad_lengths == 0
    assert s.resyncs <= 1  # the reader may join in the middle of a frame
    assert streamer.frames_dropped == 0
    # the values are those the patient produced (tlb carries float32)
    written = {w.counter: w.sample.imu[:6] for w in streamer.written}
    for f in got[:: len(got) // 50]:
        assert f.values == tuple(np.float32(written[f.counter]).astype(float).tolist())
    assert np.diff([f.device_time_s for f in got]) == pytest.approx(1e-3, abs=1e-6)
    assert all(np.diff([f.host_time_s for f in got]) >= 0)
    # 10 000 frames span 9.999 s: in floats 10.001 - 0.002 is 9.998999..., so with a margin
    # (a reader that joined at counter 2 failed here once)
    assert got[-1].device_time_s - got[0].device_time_s >= 9.999 - 1e-9


def test_unplug_and_replug_behind_the_same_link(tmp_path: Path) -> None:
    link = tmp_path / "imu"
    got: list[Frame] = []
    changes: list[StateChange] = []
    with (
        PtyStreamer(VirtualPatient(rate_hz=500, seed=5), "tlb", link=link) as streamer,
        SerialSource(str(link), protocol="tlb", on_frame=got.append, stale_after_s=1.0) as src,
    ):
        src.add_listener(changes.append)
        assert src.wait_for("streaming", 10)
        assert _until(lambda: len(got) > 200, 10)
        unplugged_at = time.monotonic()
        streamer.unplug()
        assert not link.exists()
        assert src.wait_for("lost", 5)
        lost = next(c for c in changes if c.state == "lost")
        # said for the bedside, not as pyserial's "device reports readiness to read but
        # returned no data (device disconnected or multiple access on port?)"
        assert lost.reason == (
            f"the connection to {link} was cut (the device was unplugged or switched off, "
            "or another program took its port)"
        )
        assert lost.time_s - unplugged_at <= src.stale_after_s  # reported within the timeout
        before = len(got)
        time.sleep(0.3)  # the source keeps retrying the vanished path
        assert src.stats.open_failures >= 1
        streamer.replug()
        assert src.wait_for("streaming", 10)
        assert _until(lambda: len(got) > before + 200, 10)
    # without a "stale" the stream recovered from: the streamer's thread held off the CPU for
    # stale_after_s on a loaded machine added one, which is not this test's (one before the loss
    # still fails it)
    seen = [c.state for c in src.history]
    states = [s for i, s in enumerate(seen) if seen[i : i + 2] != ["stale", "streaming"]]
    assert states[:2] == ["connecting", "streaming"]
    assert states[2:5] == ["lost", "connecting", "streaming"]
    assert src.stats.connects == 2 and src.stats.losses == 1
    counters = [f.counter for f in got]
    assert all(np.diff(counters) > 0)
    jump = counters[before] - counters[before - 1]
    assert jump > 0.3 * 500  # the frames of the outage are missing, and counted
    s = src.parser_stats
    assert s.sequence_gaps >= 1
    assert s.frames_missing == counters[-1] - counters[0] + 1 - len(got)


def test_a_silent_device_goes_stale_and_recovers() -> None:
    got: list[Frame] = []
    with (
        PtyStreamer(VirtualPatient(rate_hz=200, seed=6), "csv") as streamer,
        SerialSource(streamer.port, protocol="csv", on_frame=got.append, stale_after_s=0.3) as src,
    ):
        assert src.wait_for("streaming", 10)
        streamer.pause()
        assert src.wait_for("stale", 5)
        stale = src.history[-1]
        assert stale.time_s - (src.last_frame_s or 0.0) >= src.stale_after_s  # never early
        n = len(got)
        streamer.resume()
        assert src.wait_for("streaming", 5)
        assert _until(lambda: len(got) > n, 5)
    assert [c.state for c in src.history][-3:] == ["stale", "streaming", "closed"]


def test_a_failing_callback_does_not_stop_the_reader() -> None:
    seen: list[int] = []

    def callback(frame: Frame) -> None:
        seen.append(frame.counter)
        if frame.counter % 10 == 0:
            raise RuntimeError("user code bug")

    def bad_listener(change: StateChange) -> None:
        raise ValueError("listener bug")

    with (
        PtyStreamer(VirtualPatient(rate_hz=500, seed=7), "witmotion") as streamer,
        SerialSource(streamer.port, protocol="witmotion", on_frame=callback) as src,
    ):
        src.add_listener(bad_listener)
        assert src.wait_for("streaming", 10)
        assert _until(lambda: len(seen) > 100, 10)
        assert src.state == "streaming"
    assert src.stats.callback_errors >= 9
    assert src.stats.listener_errors >= 1
    assert src.stats.frames_delivered == len(seen) - src.stats.callback_errors


def test_a_parser_that_raises_is_a_lost_source_and_reading_goes_on() -> None:
    # a parser bug met by hostile bytes (a CSV t_us of 400 digits raised OverflowError): before,
    # the reader's thread died, the state said "streaming" for ever and no frame came again
    from tremorlab.devices.protocols import TlbProtocol

    class Fragile(TlbProtocol):
        fail = threading.Event()

        def _parse(self, host_time_s: float) -> list[Frame]:
            if self.fail.is_set():
                self.fail.clear()
                raise OverflowError("int too large to convert to float")
            return super()._parse(host_time_s)

    got: list[Frame] = []
    changes: list[StateChange] = []
    parser = Fragile()
    with (
        PtyStreamer(VirtualPatient(rate_hz=200, seed=8), "tlb") as streamer,
        SerialSource(streamer.port, protocol=parser, on_frame=got.append) as src,
    ):
        src.add_listener(changes.append)
        assert src.wait_for("streaming", 10)
        parser.fail.set()
        assert _until(lambda: any(c.state == "lost" for c in changes), 5)
        n = len(got)
        assert _until(lambda: len(got) > n + 50, 5)  # reading went on
        assert src.state == "streaming"
    lost = next(c for c in changes if c.state == "lost")
    assert lost.reason == (
        "the IMU sent data the tlb parser could not read (int too large to convert to float); "
        "reading on"
    )
    assert src.stats.parser_errors == 1 and src.stats.connects == 1
    states = [c.state for c in changes]
    assert states[states.index("lost") + 1] == "streaming"


def test_loop_url_and_the_queue() -> None:
    enc = make_protocol("tlb")
    frames = [Frame(i, i / 100, 0.0, (float(i),) * 6) for i in range(50)]
    with SerialSource("loop://", protocol="tlb", queue_size=10, baudrate=115200) as src:
        assert src.wait_for("connecting", 5)
        assert _until(lambda: src.stats.connects == 1, 5)
        src.write(b"".join(enc.encode(f) for f in frames))
        assert _until(lambda: src.stats.frames_delivered == 50, 10)
    queued = [src.frames.get_nowait() for _ in range(src.frames.qsize())]
    assert [f.counter for f in queued] == list(range(40, 50))  # the oldest were dropped
    assert src.stats.queue_dropped == 40
    with pytest.raises(DeviceError, match="not open"):
        src.write(b"x")


def test_socket_url_then_the_peer_goes_away() -> None:
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    enc = make_protocol("csv")
    payload = b"".join(enc.encode(Frame(i, i / 100, 0.0, (0.0,) * 6)) for i in range(20))
    opened, delivered = threading.Event(), threading.Event()

    # ordered by events: before, the server slept 0.3 s for the source to drop what was buffered
    # before it opened, and again before it left; a reader later than that lost the payload, and
    # a server thread 0.2 s late put a "stale" in the history
    def serve() -> None:
        conn, _ = server.accept()
        with conn:
            opened.wait(10)  # the source has dropped what was buffered before it opened
            conn.sendall(payload)
            delivered.wait(10)

    thread = threading.Thread(target=serve)
    thread.start()
    url = f"socket://127.0.0.1:{port}"
    # (staleness is not this test's: the history is compared whole)
    with SerialSource(url, protocol="csv", reconnect=False, stale_after_s=60) as src:
        try:
            assert _until(lambda: src.stats.connects == 1, 10)  # counted after the reset
            opened.set()
            assert _until(lambda: src.stats.frames_delivered == 20, 10)
        finally:
            opened.set()
            delivered.set()
        assert src.wait_for("closed", 10)
    thread.join()
    server.close()
    assert [src.frames.get_nowait().counter for _ in range(20)] == list(range(20))
    assert [c.state for c in src.history] == ["connecting", "streaming", "lost", "closed"]
    assert "the connection to" in src.history[2].reason and "was cut" in src.history[2].reason


def test_a_missing_port_is_lost_and_retried_with_backoff(tmp_path: Path) -> None:
    with SerialSource(str(tmp_path / "nothing"), backoff_initial_s=0.02) as src:
        assert src.wait_for("lost", 5)
        assert _until(lambda: src.stats.open_failures >= 3, 5)
    assert src.history[1].reason == (
        f"there is no port {tmp_path / 'nothing'} (plug the device in, or check the port's name)"
    )
    with SerialSource(str(tmp_path / "nothing"), reconnect=False) as once:
        assert once.wait_for("closed", 5)
    assert once.stats.open_failures == 1


def test_find_port_by_usb_serial_number() -> None:
    ports = [
        PortInfo("/dev/ttyUSB0", "FT232R", serial_number="A50285BI", vid=0x0403, pid=0x6001),
        PortInfo("/dev/ttyACM0", "Arduino", serial_number="95530343", vid=0x2341, pid=0x0043),
    ]
    assert find_port(serial_number="a50285bi", ports=ports) == ports[0]
    found = find_port(serial_number="95530343", vid_pid="2341:0043", ports=ports)
    assert found is not None and found.path == "/dev/ttyACM0"
    assert find_port(serial_number="95530343", vid_pid="0403:6001", ports=ports) is None
    assert find_port(ports=ports) is None
    assert ports[0].vid_pid == "0403:6001"
    assert ports[0].to_dict()["vid_pid"] == "0403:6001"


def test_a_source_needs_somewhere_to_read() -> None:
    with pytest.raises(DeviceError, match="URL or a USB serial number"):
        SerialSource()


def test_an_unread_device_drops_frames_like_a_uart() -> None:
    got: list[Frame] = []
    with PtyStreamer(VirtualPatient(rate_hz=1000, seed=14), "tlb", on_full="drop") as streamer:
        assert _until(lambda: streamer.frames_dropped > 0, 10)  # nobody reads: the buffer fills
        with SerialSource(streamer.port, protocol="tlb", on_frame=got.append) as src:
            assert src.wait_for("streaming", 10)  # the stale buffer is flushed on open
            assert _until(lambda: len(got) > 100, 10)
    assert all(np.diff([f.counter for f in got]) >= 1)
    assert got[0].counter > 0


def test_a_ports_failures_are_said_in_words_for_the_bedside() -> None:
    import errno

    import serial

    port = "/dev/ttyUSB0"
    said = {
        # what pyserial raises at open, with the errno of the OSError inside
        serial.SerialException(errno.ENOENT, f"could not open port {port}: [Errno 2] ..."): (
            f"there is no port {port} (plug the device in, or check the port's name)"
        ),
        serial.SerialException(errno.EACCES, "could not open port: [Errno 13] ..."): (
            f"permission to open {port} was denied (the account running TremorLab may not "
            "open serial ports; on Linux, add it to the dialout group)"
        ),
        serial.SerialException(errno.EBUSY, "..."): f"{port} is busy (another program has it open)",
        serial.SerialException("Could not configure port: (25, 'Inappropriate ioctl')"): (
            f"{port} is not a serial port"
        ),
        # an unplug, as a read meets it
        serial.SerialException(
            "device reports readiness to read but returned no data (device disconnected or "
            "multiple access on port?)"
        ): f"the connection to {port} was cut (the device was unplugged or switched off, or "
        "another program took its port)",
        # as pyserial raises a failed read or write: the number only in the text
        serial.SerialException("read failed: [Errno 5] Input/output error"): f"the connection "
        f"to {port} was cut (the device was unplugged or switched off, or another program took "
        "its port)",
        serial.SerialException("write failed: [Errno 6] No such device or address"): f"the "
        f"connection to {port} was cut (the device was unplugged or switched off, or another "
        "program took its port)",
    }
    for err, words in said.items():
        assert port_trouble(err, port) == words, err
    # the same numbers at open: no device behind the port, not a connection cut
    for code in (errno.EIO, errno.ENXIO, errno.ENODEV):
        err = serial.SerialException(code, f"could not open port {port}: [Errno {code}] ...")
        assert port_trouble(err, port, opening=True) == (
            f"no device answers at {port} (plug it in and switch it on, or check the port's name)"
        )
    assert port_trouble(serial.SerialException("something new"), port) is None  # said as is
