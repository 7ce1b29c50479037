"""``tremorlab record PORT``: record an IMU stream to a crash-safe ``.tlrec`` file.

Frames are appended as they arrive and flushed and fsynced every ``--flush-interval`` seconds
(0.5 by default), so a crash or a kill loses less than a second; the file reads back with every
recordings reader (``tremorlab report FILE.tlrec``) and exports to EDF+. State changes (stale,
lost, reconnected) and a summary go to stderr.
"""

import argparse
import signal
import sys
import threading
import time
from pathlib import Path
from types import FrameType
from typing import Any

__all__ = ["register", "run_record"]

# The output rates a WitMotion sensor can be set to (RRATE register), Hz.
_WITMOTION_RATES_HZ = (0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 125.0, 200.0)


def register(sub: Any) -> None:
    p = sub.add_parser(
        "record",
        help="record an IMU serial stream to a crash-safe .tlrec file",
        description="Record IMU frames from a serial port (any pyserial URL) to a .tlrec file.",
    )
    p.add_argument("port", help="device path, /dev/serial/by-id/..., socket://host:port")
    p.add_argument("--protocol", choices=("csv", "tlb", "witmotion"), default="tlb")
    p.add_argument("--out", type=Path, required=True, help="new .tlrec file to write")
    p.add_argument("--seconds", type=float, help="stop after this long, s (default: Ctrl-C)")
    p.add_argument("--baud", type=int, default=921_600, help="baud rate (default 921600)")
    p.add_argument("--rate", type=float, help="nominal sampling rate, Hz (default: measured)")
    p.add_argument("--serial-number", help="find the port by USB serial number on reconnect")
    p.add_argument("--stale", type=float, default=0.5, help="report stale after this silence, s")
    p.add_argument(
        "--flush-interval", type=float, default=0.5, help="longest time between fsyncs, s"
    )
    p.add_argument("--connect-timeout", type=float, default=10.0, help="first frame within, s")
    p.set_defaults(handler=run_record)


def run_record(args: argparse.Namespace) -> int:
    from tremorlab.devices import Frame, SerialSource, StateChange
    from tremorlab.errors import DeviceError, RecordingError
    from tremorlab.recordings.native import NativeWriter

    if args.out.exists():
        raise RecordingError(f"{args.out} already exists: a recording is never overwritten")
    done = threading.Event()

    def _stop(signum: int, frame: FrameType | None) -> None:
        done.set()

    def _state(change: StateChange) -> None:
        print(f"record: {change.state} ({change.reason})", file=sys.stderr, flush=True)

    early: list[Frame] = []  # frames that come while the rate is measured
    writer: NativeWriter | None = None
    lock = threading.Lock()

    failure: list[Exception] = []

    def _frame(frame: Frame) -> None:
        with lock:
            if failure:
                return
            if writer is None:
                early.append(frame)
                return
            try:
                writer.append_frame(frame)
            except (OSError, RecordingError) as err:  # disk full, file gone: stop, say why
                failure.append(err)
                done.set()

    source = SerialSource(
        args.port,
        protocol=args.protocol,
        baudrate=args.baud,
        serial_number=args.serial_number,
        stale_after_s=args.stale,
        on_frame=_frame,
    )
    source.add_listener(_state)
    previous = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with source:
            deadline = time.monotonic() + args.connect_timeout
            while not source.wait_for(("streaming", "lost", "closed"), 0.1):
                if done.is_set():
                    print("tremorlab: interrupted before the first frame", file=sys.stderr)
                    return 130
                if time.monotonic() > deadline:
                    raise DeviceError(
                        f"no valid {args.protocol} frame from {args.port} within "
                        f"{args.connect_timeout:g} s"
                    )
            if source.state != "streaming":
                reason = source.history[-1].reason if source.history else args.port
                raise DeviceError(f"cannot record: {reason}")
            rate = args.rate or _measure_rate_hz(early, lock, source)
            if args.rate and source.parser.name == "witmotion":
                said = _given_rate_warning(early, lock, args.rate)
                if said:
                    print(f"record: warning: {said}", file=sys.stderr, flush=True)
            with lock:
                writer = NativeWriter(
                    args.out,
                    source.parser.channels,
                    rate,
                    device={
                        "url": args.port,
                        "port": source.port_path,
                        "protocol": args.protocol,
                        "baudrate": args.baud,
                        "serial_number": args.serial_number,
                    },
                    flush_interval_s=args.flush_interval,
                )
                writer.extend(early)
                early.clear()
            with writer:
                print(f"record: recording {args.port} -> {args.out}", file=sys.stderr, flush=True)
                end = None if args.seconds is None else time.monotonic() + args.seconds
                while not done.is_set() and (end is None or time.monotonic() < end):
                    done.wait(0.1 if end is None else max(0.0, min(0.1, end - time.monotonic())))
                    with lock:
                        try:
                            if not failure:
                                writer.poll()
                        except (OSError, RecordingError) as err:
                            failure.append(err)
                source.close()  # no frame may come after the writer closes
            if failure:
                raise RecordingError(f"recording to {args.out} stopped: {failure[0]}")
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    stats = source.parser_stats
    print(
        f"record: {writer.n_rows if writer else 0} frames to {args.out}; "
        f"gaps {stats.sequence_gaps} ({stats.frames_missing} frames), "
        f"checksum failures {stats.checksum_failures}, resyncs {stats.resyncs}",
        file=sys.stderr,
    )
    return 0


def _first_frames(early: list[Any], lock: threading.Lock, window_s: float) -> list[Any] | None:
    """The frames come so far once they span ``window_s`` of host time, waiting up to five
    times that for them; None when they do not by then."""
    deadline = time.monotonic() + 5 * window_s
    while True:
        with lock:
            frames = list(early)
        if len(frames) >= 2 and frames[-1].host_time_s - frames[0].host_time_s >= window_s:
            return frames
        if time.monotonic() > deadline:
            return None
        time.sleep(0.02)


def _given_rate_warning(
    early: list[Any], lock: threading.Lock, rate_hz: float, *, window_s: float = 0.5
) -> str | None:
    """A WitMotion recorded at a given ``--rate``: its arrivals over the first ``window_s`` s
    against it. Further than 5 %, the sentence that says so (the recording goes on: the rate
    was given); None within it, or when too few frames came in ``5 window_s`` to tell."""
    from tremorlab.devices.frames import arrival_rate_hz

    frames = _first_frames(early, lock, window_s)
    if frames is None:
        return None
    try:
        measured = arrival_rate_hz(frames)
    except ValueError:
        return None
    if abs(measured - rate_hz) <= 0.05 * rate_hz:
        return None
    return (
        f"the WitMotion's frames arrive at {measured:.1f} Hz, not at the {rate_hz:g} Hz given: "
        "frames are lost on the way, or the sensor is set to another rate, and the recording's "
        f"times and every frequency of its report are then off by a factor of "
        f"{rate_hz / measured:.2f}"
    )


def _measure_rate_hz(
    early: list[Any], lock: threading.Lock, source: Any, *, window_s: float = 0.5
) -> float:
    """The device's rate over its first ``window_s`` seconds of frames.

    From the device clock where the protocol has one (csv, tlb). From the host clock for
    WitMotion, whose device time is itself nominal, snapped to the nearest of its selectable
    output rates when within 5 % (host arrival times jitter). Further from every one, frames
    are being lost on the way, uncounted (a WitMotion frame carries no counter): the recording
    is refused, saying so. Before 2026-12-25 it was stored at the rounded arrival rate without
    a word, a recording whose samples are unevenly spaced in time where frames went missing.
    (A loss that lands within 5 % of another rate, a 125 Hz sensor losing a fifth, is not seen.)
    """
    from tremorlab.errors import DeviceError

    frames = _first_frames(early, lock, window_s)
    if frames is None:
        raise DeviceError(
            f"too few frames from {source.port_path} to measure the rate; give --rate"
        )
    dc = frames[-1].counter - frames[0].counter
    if source.parser.name == "witmotion":
        from tremorlab.devices.frames import arrival_rate_hz

        try:
            measured = arrival_rate_hz(frames)
        except ValueError:
            raise DeviceError(
                "cannot measure the rate: the device counter does not advance"
            ) from None
        nearest = min(_WITMOTION_RATES_HZ, key=lambda r: abs(r - measured))
        if abs(nearest - measured) <= 0.05 * nearest:
            return nearest
        raise DeviceError(
            f"cannot record: the WitMotion's frames arrive at {measured:.1f} Hz, not within 5 % "
            f"of a rate it can be set to (the nearest is {nearest:g} Hz), so frames are being "
            "lost on the way; raise the baud rate or lower the sensor's output rate, or give "
            "--rate to record the frames as they come"
        )
    dt = frames[-1].device_time_s - frames[0].device_time_s
    if dc <= 0 or dt <= 0:
        raise DeviceError("cannot measure the rate: the device counter or clock does not advance")
    return float(round(dc / dt, 3))
