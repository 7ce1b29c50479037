"""``tremorlab simulate``, ``record`` and ``devices``, as processes where it matters."""

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from tests.devices.conftest import RawPty
from tremorlab.cli import main
from tremorlab.cli.record import _given_rate_warning, _measure_rate_hz
from tremorlab.devices import (
    Frame,
    PtyStreamer,
    SerialSource,
    VirtualPatient,
    make_protocol,
    pty_stream,
)
from tremorlab.errors import DeviceError
from tremorlab.recordings import read_recording, write_recording
from tremorlab.recordings.native import read_native_frames

ROOT = Path(__file__).resolve().parents[2]


def _tremorlab(*args: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "backend")}
    return subprocess.Popen(
        [sys.executable, "-m", "tremorlab", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _lines(stream: object) -> "queue.Queue[str]":
    """Lines of a pipe, read on a thread (so a test can wait with a timeout)."""
    q: queue.Queue[str] = queue.Queue()

    def pump() -> None:
        for line in stream:  # type: ignore[attr-defined]
            q.put(line)

    threading.Thread(target=pump, daemon=True).start()
    return q


def _wait_line(q: "queue.Queue[str]", text: str, timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            line = q.get(timeout=max(0.01, deadline - time.monotonic()))
        except queue.Empty:
            break
        if text in line:
            return line
    raise AssertionError(f"no line with {text!r} within {timeout_s} s")


def test_simulate_prints_its_port_and_stops_cleanly_on_sigterm(tmp_path: Path) -> None:
    link = tmp_path / "imu"
    proc = _tremorlab("simulate", "--protocol", "csv", "--rate", "200", "--link", str(link))
    try:
        assert proc.stdout is not None and proc.stderr is not None
        port = proc.stdout.readline().strip()
        assert port == str(link) and link.is_symlink()
        got: list[Frame] = []
        with SerialSource(port, protocol="csv", on_frame=got.append) as src:
            assert src.wait_for("streaming", 10)
            deadline = time.monotonic() + 10
            while len(got) < 50 and time.monotonic() < deadline:
                time.sleep(0.02)
        assert len(got) >= 50 and np.all(np.diff([f.counter for f in got]) == 1)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
        assert "frames written" in proc.stderr.read()
        assert not link.exists()  # the link goes with the device
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_simulate_writes_in_packets_with_chunk_ms(tmp_path: Path) -> None:
    """500 Hz in 20 ms packets: about 10 frames share a read (a packet may split across two
    reads, so at most ~20 arrival times per 100 frames). A loaded machine only merges reads, so
    the bound holds under load; that each frame is written apart without packets is checked on a
    fake clock (below)."""
    link = tmp_path / "imu"
    args = ("--protocol", "tlb", "--rate", "500", "--chunk-ms", "20", "--link", str(link))
    proc = _tremorlab("simulate", *args)
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == str(link)
        got: list[Frame] = []
        with SerialSource(str(link), protocol="tlb", on_frame=got.append) as src:
            assert src.wait_for("streaming", 10)
            deadline = time.monotonic() + 10
            while len(got) < 400 and time.monotonic() < deadline:
                time.sleep(0.02)
        frames = got[100:400]  # past the first read, which takes what queued before it
        assert len(frames) == 300 and np.all(np.diff([f.counter for f in frames]) == 1)
        assert len({f.host_time_s for f in frames}) <= 3 * 25  # arrival times: in packets
    finally:
        proc.kill()
        proc.wait()


class _FakeTime:
    """A PtyStreamer's clock and stop event: waiting moves the clock, which also ticks 1 µs a
    reading (so the loop always moves on); the stop is set ``seconds`` in."""

    def __init__(self, seconds: float) -> None:
        self.now = 100.0
        self.end = self.now + seconds

    def monotonic(self) -> float:
        self.now += 1e-6
        return self.now

    def is_set(self) -> bool:
        return self.now >= self.end

    def wait(self, timeout_s: float) -> bool:
        self.now += timeout_s
        return False


@pytest.mark.parametrize(("chunk_s", "frames_per_write"), [(0.0, 1), (0.02, 10)])
def test_the_streamer_writes_each_frame_when_due_or_in_packets_of_chunk_s(
    monkeypatch: pytest.MonkeyPatch, chunk_s: float, frames_per_write: int
) -> None:
    # on a fake clock: before, over a real pty, "each frame read apart" (more than 75 reads of
    # 300 frames at 500 Hz) failed when a loaded machine held the simulator or the reader for
    # tens of ms a few times (the streamer then writes every frame due at once)
    fake = _FakeTime(0.61)
    monkeypatch.setattr(pty_stream, "time", fake)
    streamer = PtyStreamer(VirtualPatient(rate_hz=500, seed=3), "tlb", chunk_s=chunk_s)
    parser = make_protocol("tlb")
    writes: list[list[int]] = []

    def write(data: bytes) -> int:
        writes.append([f.counter for f in parser.feed(data, 0.0)])
        return len(data)

    monkeypatch.setattr(streamer, "_stop", fake)
    monkeypatch.setattr(streamer, "_write", write)
    streamer._open_pty()
    try:
        streamer._loop()
    finally:
        streamer._close_pty()
    counters = [c for w in writes for c in w]
    assert counters == list(range(len(counters))) and len(counters) >= 300  # 0.61 s, in order
    assert writes[0] == [0] and all(len(w) == frames_per_write for w in writes[1:])


def test_simulate_refuses_a_chunk_outside_0_to_100_ms(capsys: pytest.CaptureFixture[str]) -> None:
    assert "--chunk-ms must be between 0 and 100, not 250" in _fail(
        capsys, ["simulate", "--chunk-ms", "250", "--seconds", "0.1"]
    )


def test_a_killed_recorder_keeps_everything_up_to_one_second_before(tmp_path: Path) -> None:
    out = tmp_path / "session.tlrec"
    with PtyStreamer(VirtualPatient(rate_hz=500, seed=12), "tlb", log_size=10_000) as streamer:
        # flushed every 0.1 s: before, at the default 0.5 s, the 1 s bound below left 0.5 s for
        # the recorder's reader lag plus the fsync of its previous block (which holds the next
        # write back), and a loaded machine's disk took that; the 1 s is still the promise
        args = ("--protocol", "tlb", "--flush-interval", "0.1", "--out", str(out))
        proc = _tremorlab("record", streamer.port, *args)
        try:
            assert proc.stderr is not None
            err = _lines(proc.stderr)
            _wait_line(err, "recording", 30)
            time.sleep(2.5)
            killed_at = time.monotonic()
            proc.send_signal(signal.SIGKILL)
            assert proc.wait(timeout=10) == -signal.SIGKILL
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        written = {w.counter: w for w in streamer.written}
    d = read_native_frames(out)
    first = int(d.counter[0])
    assert d.counter.tolist() == list(range(first, first + d.counter.size))  # no hole
    # Both processes read CLOCK_MONOTONIC: every frame written to the pty up to 1 s before the
    # kill was received (within milliseconds) and must be on disk, and so is every frame the
    # recorder stamped as received up to then.
    due = [c for c, w in written.items() if c >= first and w.write_time_s <= killed_at - 1.0]
    assert len(due) > 500
    assert set(due) <= set(d.counter.tolist())
    assert d.host_time_s[-1] >= killed_at - 1.0
    for c, row in zip(d.counter[::100], d.values[::100], strict=True):
        assert row.tolist() == np.float32(written[int(c)].sample.imu[:6]).astype(float).tolist()
    # the recovered file is an ordinary recording: it reads and exports to EDF+
    rec = read_recording(out)
    assert rec.fs_hz == pytest.approx(500.0)
    assert rec.metadata["device"]["protocol"] == "tlb"
    edf = read_recording(write_recording(rec, tmp_path / "session.edf"))
    # (EDF rounds the length up to whole 1 s data records: compare the recorded part.)
    assert edf.n_samples >= rec.n_samples
    np.testing.assert_allclose(edf.samples[: rec.n_samples, 3:], rec.samples[:, 3:], atol=1e-3)


def test_record_for_some_seconds_in_process(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "w.tlrec"
    with PtyStreamer(VirtualPatient(rate_hz=200, seed=13), "witmotion") as streamer:
        code = main(
            [
                "record",
                streamer.port,
                "--protocol",
                "witmotion",
                "--out",
                str(out),
                "--seconds",
                "1",
            ]
        )
    assert code == 0
    err = capsys.readouterr().err
    assert "frames to" in err
    rec = read_recording(out)
    assert rec.fs_hz == 200.0  # measured on the host clock for WitMotion
    assert rec.channel_names[-3:] == ["roll", "pitch", "yaw"]
    assert rec.n_samples >= 150
    # --rate 100 for the same 200 Hz sensor: recorded as asked, with the warning
    out = tmp_path / "given.tlrec"
    with PtyStreamer(VirtualPatient(rate_hz=200, seed=13), "witmotion") as streamer:
        argv = ["record", streamer.port, "--protocol", "witmotion", "--rate", "100"]
        assert main([*argv, "--out", str(out), "--seconds", "1"]) == 0
    err = capsys.readouterr().err
    assert "record: warning: the WitMotion's frames arrive at " in err
    assert "not at the 100 Hz given" in err
    assert read_recording(out).fs_hz == 100.0


def test_a_witmotion_rate_far_from_its_selectable_rates_is_refused() -> None:
    # WitMotion frames carry no counter: a link that loses frames shows as a lower arrival
    # rate. Within 5 % of a rate the sensor can be set to, that rate; further, refused, saying
    # frames are lost (before, stored at the rounded arrival rate without a word: its samples
    # unevenly spaced in time where frames went missing)
    source = SimpleNamespace(parser=SimpleNamespace(name="witmotion"), port_path="/dev/ttyUSB0")

    def frames(rate_hz: float) -> list[Frame]:
        return [Frame(k, k / 100.0, 10.0 + k / rate_hz, (0.0,)) for k in range(100)]

    assert _measure_rate_hz(frames(95.0), threading.Lock(), source) == 100.0  # 5 % exactly
    assert _measure_rate_hz(frames(196.0), threading.Lock(), source) == 200.0
    for rate_hz in (94.9, 80.0):
        with pytest.raises(DeviceError, match="^cannot record: the WitMotion's frames arrive at"):
            _measure_rate_hz(frames(rate_hz), threading.Lock(), source)
    with pytest.raises(DeviceError) as err:
        _measure_rate_hz(frames(80.0), threading.Lock(), source)
    assert str(err.value) == (
        "cannot record: the WitMotion's frames arrive at 80.0 Hz, not within 5 % of a rate it "
        "can be set to (the nearest is 100 Hz), so frames are being lost on the way; raise the "
        "baud rate or lower the sensor's output rate, or give --rate to record the frames as "
        "they come"
    )


def test_a_given_witmotion_rate_is_checked_against_its_arrivals() -> None:
    # --rate 100 for a WitMotion whose frames arrive at 80 Hz (a lossy link): recorded as
    # asked, with a warning that says by how much its frequencies are off (before, nothing)
    def frames(rate_hz: float) -> list[Frame]:
        return [Frame(k, k / 100.0, 10.0 + k / rate_hz, (0.0,)) for k in range(100)]

    assert _given_rate_warning(frames(96.0), threading.Lock(), 100.0) is None
    assert _given_rate_warning(frames(80.0), threading.Lock(), 100.0) == (
        "the WitMotion's frames arrive at 80.0 Hz, not at the 100 Hz given: frames are lost on "
        "the way, or the sensor is set to another rate, and the recording's times and every "
        "frequency of its report are then off by a factor of 1.25"
    )
    # too few frames to tell (a second of a 1 Hz sensor): no warning, and no wait past 5 x
    assert _given_rate_warning(frames(1.0)[:1], threading.Lock(), 1.0, window_s=0.01) is None


def _fail(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) >= 1 and "Traceback" not in "\n".join(err)
    return err[-1]


def test_record_refusals(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], raw_pty: RawPty
) -> None:
    existing = tmp_path / "old.tlrec"
    existing.write_bytes(b"x")
    line = _fail(capsys, ["record", "/dev/null", "--out", str(existing)])
    assert line.startswith("tremorlab: ") and "never overwritten" in line
    line = _fail(
        capsys,
        ["record", str(tmp_path / "no-such-tty"), "--out", str(tmp_path / "n.tlrec")],
    )
    assert line == (
        f"tremorlab: cannot record: there is no port {tmp_path / 'no-such-tty'} (plug the "
        "device in, or check the port's name)"
    )
    assert not (tmp_path / "n.tlrec").exists()
    raw_pty.write(b"this is not a tlb stream\r\n" * 20)  # a device speaking something else
    argv = ["record", raw_pty.path, "--out", str(tmp_path / "g.tlrec"), "--connect-timeout", "0.5"]
    line = _fail(capsys, argv)
    assert line == f"tremorlab: no valid tlb frame from {raw_pty.path} within 0.5 s"
    assert not (tmp_path / "g.tlrec").exists()


def test_devices_lists_ports_as_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["devices", "--json"]) == 0
    ports = json.loads(capsys.readouterr().out)
    assert isinstance(ports, list)
    for p in ports:
        assert {"path", "description", "serial_number", "vid_pid", "by_id"} <= p.keys()
    assert main(["devices"]) == 0
    assert capsys.readouterr().out.strip()
