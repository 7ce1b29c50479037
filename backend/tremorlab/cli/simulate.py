"""``tremorlab simulate``: a virtual patient streaming IMU frames over a pseudo-terminal.

Prints the port path on stdout (one line, flushed), then streams in real time until Ctrl-C,
SIGTERM or ``--seconds``; a summary goes to stderr. Open the printed path (or ``--link``) with any
serial reader: ``tremorlab record PATH --protocol tlb --out session.tlrec``.
"""

import argparse
import signal
import sys
import threading
from pathlib import Path
from types import FrameType
from typing import Any

__all__ = ["register", "run_simulate"]


def register(sub: Any) -> None:
    p = sub.add_parser(
        "simulate",
        help="virtual patient: a wrist with tremor streaming IMU frames on a pty",
        description="Stream a simulated wrist IMU (eq. 5 wrist model, drifting tremor in bursts, "
        "voluntary movements, sensor noise) over a pseudo-terminal in real time.",
    )
    p.add_argument("--protocol", choices=("csv", "tlb", "witmotion"), default="tlb")
    p.add_argument("--rate", type=float, default=1000.0, help="sampling rate, Hz (100-1000)")
    p.add_argument("--seed", type=int, default=0, help="random seed (deterministic stream)")
    p.add_argument("--link", type=Path, help="keep a symlink to the pty at this path")
    p.add_argument("--seconds", type=float, help="stop after this long, s (default: until Ctrl-C)")
    p.add_argument("--tremor-hz", type=float, default=5.0, help="tremor frequency centre, Hz")
    p.add_argument("--tremor-torque", type=float, default=0.1, help="tremor torque amplitude, N·m")
    p.add_argument("--voluntary-torque", type=float, default=0.02, help="voluntary torque std, N·m")
    p.add_argument("--no-bursts", action="store_true", help="steady tremor amplitude")
    p.add_argument(
        "--chunk-ms",
        type=float,
        default=0.0,
        help="write the frames due together at most every this many ms, as a USB-serial "
        "adapter delivers packets (an FTDI latency timer is 1-16 ms); 0: each frame when due",
    )
    p.add_argument(
        "--gravity", type=float, default=1.0, help="gravity factor, 0 (axis vertical) to 1"
    )
    p.set_defaults(handler=run_simulate)


def run_simulate(args: argparse.Namespace) -> int:
    from tremorlab.devices import PtyStreamer, TremorParams, VirtualPatient, VoluntaryParams
    from tremorlab.errors import DeviceError
    from tremorlab.fes.joint import TABLE_I

    if not 0.0 <= args.gravity <= 1.0:
        raise DeviceError(f"--gravity must be between 0 and 1, not {args.gravity}")
    if not 0.0 <= args.chunk_ms <= 100.0:
        raise DeviceError(f"--chunk-ms must be between 0 and 100, not {args.chunk_ms}")
    patient = VirtualPatient(
        rate_hz=args.rate,
        seed=args.seed,
        wrist=TABLE_I.with_(gravity_factor=args.gravity),
        tremor=TremorParams(
            frequency_hz=args.tremor_hz, torque_n_m=args.tremor_torque, bursts=not args.no_bursts
        ),
        voluntary=VoluntaryParams(torque_n_m=args.voluntary_torque),
    )
    done = threading.Event()

    def _stop(signum: int, frame: FrameType | None) -> None:
        done.set()

    previous = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with PtyStreamer(
            patient, args.protocol, link=args.link, chunk_s=args.chunk_ms / 1000
        ) as streamer:
            print(streamer.port, flush=True)
            print(
                f"simulate: {args.protocol} at {args.rate:g} Hz on {streamer.slave_path} "
                "(Ctrl-C to stop)",
                file=sys.stderr,
            )
            done.wait(args.seconds)
            written, withheld = streamer.frames_written, streamer.frames_withheld
            error = streamer.error
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if error is not None:
        raise DeviceError(f"the virtual patient stopped: {error}")
    print(f"simulate: {written} frames written, {withheld} not sent", file=sys.stderr)
    return 0
