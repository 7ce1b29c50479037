"""``tremorlab track FILE``: track the tremor of a recording sample by sample, CSV out.

One row per sample: ``time_s,s_t,s_v,frequency_hz,tremor_power,amplitude`` in SI (the recording
reader converts each channel to SI: deg/s becomes rad/s, g becomes m/s²; the tremor power is in
the signal unit squared, ``P = Σ (a_h² + b_h²)/4``, half the tremor's variance).
"""

import argparse
import io
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from tremorlab.cli._common import write_output
from tremorlab.config import get_settings
from tremorlab.errors import AnalysisError, TremorLabError

if TYPE_CHECKING:
    from tremorlab.recordings import Recording

__all__ = ["COLUMNS", "TRACKER_NAMES", "register", "run_track", "tracked_signal"]

COLUMNS = ("time_s", "s_t", "s_v", "frequency_hz", "tremor_power", "amplitude")
#: ``tremorlab.tracking.TRACKERS``, spelt out so that building the parser does not import the
#: numerical packages (a second to start every command); a test checks they agree
TRACKER_NAMES = ("ekf", "wflc", "bmflc", "kf-bmflc")
_CHUNK = 2048


def register(sub: Any) -> None:
    p = sub.add_parser(
        "track",
        help="online tremor tracking of a recording (EKF or a baseline), CSV out",
        description=(
            "Track the tremor of one signal of a recording sample by sample and write "
            f"{','.join(COLUMNS)} (SI units) as CSV."
        ),
    )
    p.add_argument(
        "file", type=Path, help="recording: .csv, .edf, .bdf, .tlrec, TSDF *_meta.json, dir or .zip"
    )
    p.add_argument(
        "--channel",
        help="channel to track (default: the gyroscope's principal tremor axis, else the "
        "accelerometer's)",
    )
    p.add_argument("--tracker", choices=TRACKER_NAMES, default="ekf")
    p.add_argument("--out", type=Path, help="output CSV (default: stdout)")
    p.add_argument("--fs", type=float, help="sampling rate, Hz, for CSV files without time_s")
    p.set_defaults(handler=run_track)


def tracked_signal(
    recording: "Recording", channel: str | None
) -> tuple[str, npt.NDArray[np.float64]]:
    """The signal to track (SI, ``(n,)``) and its name.

    The named channel; else the principal tremor axis (3-12 Hz) of the gyroscope channels, else
    of the accelerometer channels (a single channel of the kind is taken as it is; of two
    sensors of the kind, two wrists, the one with more power in the band). The axis is found
    from the rows without a gap; gaps (NaN) stay in the projected signal.

    Raises
    ------
    TremorLabError
        When the channel does not exist or the recording has no gyroscope or accelerometer.
    """
    from tremorlab.signals import principal_axis

    if channel is not None:
        return channel, np.asarray(recording.channel(channel), dtype=np.float64)
    for kind in ("gyro", "acc"):
        sensors = recording.sensors(kind)
        found: list[tuple[float, str, npt.NDArray[np.float64]]] = []
        for sensor, idx in sensors:
            names = [recording.channels[i].name for i in idx]
            data = recording.samples[:, idx]
            if data.shape[1] == 1:
                return names[0], np.asarray(data[:, 0], dtype=np.float64)
            good = np.isfinite(data).all(axis=1)
            try:
                axis = principal_axis(data[good], recording.fs_hz)
            except AnalysisError as err:
                n_all = int(good.sum())
                gaps = "" if good.all() else f" ({n_all} of {good.size} samples have every axis)"
                raise AnalysisError(
                    f"cannot find the principal axis of {', '.join(names)}{gaps}: {err}; track "
                    "one of them with --channel"
                ) from None
            # one sensor: gyro_principal; two wrists: the one moving more in the tremor band
            name = f"{kind if len(sensors) == 1 else sensor}_principal"
            found.append((axis.band_power, name, np.asarray(data @ axis.direction)))
        if found:
            _power, name, projected = max(found, key=lambda f: f[0])
            return name, np.asarray(projected, dtype=np.float64)
    raise TremorLabError(
        "the recording has no gyroscope or accelerometer channel to track; choose one with "
        f"--channel (it has {', '.join(recording.channel_names)})"
    )


def _units(recording: "Recording", name: str) -> str:
    """What the columns' numbers are in (the file holds none: its columns are the issue's):
    before, only the channel's name was said, and a tracked gyroscope's amplitude in rad/s
    read as the report's, in degrees."""
    kinds = {c.name: c for c in recording.channels}
    channel = kinds.get(name)
    unit = (
        channel.si_unit
        if channel is not None
        else {"gyro": "rad/s", "acc": "m/s²"}.get(name.split("_", 1)[0], "")
    )
    if not unit:
        return ""
    return (
        f": s_t, s_v and amplitude in {unit}, tremor_power in ({unit})² (half the tremor's "
        "variance), frequency_hz in Hz"
    )


def run_track(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from tremorlab.recordings import read_recording
    from tremorlab.tracking.registry import make_tracker

    recording = read_recording(
        args.file, fs_hz=args.fs, max_bytes=get_settings().max_recording_bytes
    )
    name, signal = tracked_signal(recording, args.channel)
    tracker = make_tracker(args.tracker, recording.fs_hz)
    n = signal.size
    out = np.empty((n, len(COLUMNS)))
    out[:, 0] = np.arange(n) / recording.fs_hz
    bar = tqdm(
        total=n,
        desc=f"track {name}",
        unit="sample",
        unit_scale=True,
        file=sys.stderr,
        disable=not sys.stderr.isatty(),
    )
    with bar:
        for start in range(0, n, _CHUNK):
            stop = min(n, start + _CHUNK)
            for i in range(start, stop):
                e = tracker.step(float(signal[i]))
                out[i, 1:] = (e.s_t, e.s_v, e.frequency_hz, e.tremor_power, e.amplitude)
            bar.update(stop - start)
    buffer = io.StringIO()
    buffer.write(",".join(COLUMNS) + "\n")
    np.savetxt(buffer, out, delimiter=",", fmt="%.9g")
    text = buffer.getvalue()
    if args.out is None:
        sys.stdout.write(text)
        print(f"tracked {name} ({args.tracker}){_units(recording, name)}", file=sys.stderr)
        return 0
    write_output(args.out, text.encode("utf-8"))
    print(
        f"wrote {n} rows of {name} ({args.tracker}) to {args.out}{_units(recording, name)}",
        file=sys.stderr,
    )
    return 0
