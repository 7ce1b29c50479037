"""TSDF recordings (Time Series Data Format: JSON metadata beside little-endian binaries).

Read through ``tsdf``, the format's reference implementation. A TSDF recording is a metadata file
``*_meta.json`` naming one binary with a ``time`` channel and one or more binaries of values with
the same number of rows; values may be integers with ``scale_factors``. Accepted paths: the
metadata file, a directory holding exactly one, or a ``.zip`` of either (the upload form).
Times may be ``relative_s``, ``relative_ms``, ``time_delta_ms`` (per-sample deltas, summed) or
``absolute_unix_time_ms``.
"""

import json
import math
import shutil
import tempfile
import zipfile
import zlib
from collections import Counter
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import tsdf

from tremorlab.errors import RecordingError, excerpt
from tremorlab.recordings.io import human_bytes
from tremorlab.recordings.model import Channel, FloatArray, Recording
from tremorlab.recordings.timebase import rate_from_times

__all__ = ["find_meta", "read_tsdf", "write_tsdf"]

_TIME_TO_S = {
    "relative_s": 1.0,
    "s": 1.0,
    "relative_ms": 1e-3,
    "ms": 1e-3,
    "absolute_unix_time_ms": 1e-3,
    "time_delta_ms": 1e-3,
    "time_delta_s": 1.0,
}
_SKIP_UNITS = {"boolean_num"}  # quality flags travel beside the samples but are not samples


def read_tsdf(path: Path, *, max_bytes: int | None = None) -> Recording:
    """Read a TSDF recording from a metadata file, a directory or a zip.

    Raises
    ------
    RecordingError
        For invalid metadata, missing or short binaries, or bad times.
    """
    if path.suffix.lower() == ".zip":
        with tempfile.TemporaryDirectory(prefix="tremorlab-tsdf-") as tmp:
            root = _extract_zip(path, Path(tmp), max_bytes=max_bytes)
            # named as the archive: its temporary folder means nothing to whoever sent it
            return _read_meta(find_meta(root, shown=path.name))
    return _read_meta(find_meta(path))


def _read_meta(meta_path: Path) -> Recording:
    """The recording a TSDF metadata file describes (its binaries beside it)."""
    try:
        streams = tsdf.load_metadata_from_path(meta_path)
    except json.JSONDecodeError as err:
        raise RecordingError(
            f"{meta_path.name} is not valid JSON ({err.msg}, line {err.lineno})"
        ) from None
    except Exception as err:  # the library raises bare Exception subclasses
        raise RecordingError(
            f"{meta_path.name} is not valid TSDF metadata ({excerpt(str(err), 200)})"
        ) from None
    time_meta = [m for m in streams.values() if list(m.channels) == ["time"]]
    value_meta = [
        m
        for m in streams.values()
        if list(m.channels) != ["time"] and not set(m.units) & _SKIP_UNITS
    ]
    if len(time_meta) != 1 or not value_meta:
        raise RecordingError(
            f"{meta_path.name} must describe one binary with a 'time' channel and at least one "
            f"binary of values; found {len(time_meta)} time and {len(value_meta)} value binaries"
        )
    tmeta = time_meta[0]
    t = _load(tmeta).reshape(-1)
    unit = str(tmeta.units[0])
    if unit not in _TIME_TO_S:
        raise RecordingError(
            f"{meta_path.name}: time unit '{unit}' is not one of {', '.join(sorted(_TIME_TO_S))}"
        )
    time_scale = getattr(tmeta, "scale_factors", None)
    if time_scale not in (None, [], [1], [1.0]):
        # (a producer storing integer ticks would get a wrong rate without a word: the time
        # binary's factor was not applied)
        raise RecordingError(
            f"{_name(tmeta)}: its time channel has scale factors {excerpt(str(time_scale))}; "
            "TremorLab reads a time binary in its unit as it is (scale factors [1]): write "
            "the times in that unit"
        )
    t_s = t.astype(np.float64) * _TIME_TO_S[unit]
    if unit.startswith("time_delta"):
        t_s = np.cumsum(t_s)
    fs_hz = rate_from_times(t_s, row_label="row")
    channels: list[Channel] = []
    columns: list[FloatArray] = []
    for meta in value_meta:
        values = _load(meta).astype(np.float64)
        if values.ndim == 1:
            values = values[:, None]
        if values.shape[0] != t_s.size:
            raise RecordingError(
                f"{_name(meta)} has {values.shape[0]} rows but the time binary has {t_s.size}"
            )
        scale = getattr(meta, "scale_factors", None)
        if scale is not None and not (isinstance(scale, list) and not scale):
            try:
                factors = np.asarray(scale, dtype=np.float64)
            except (TypeError, ValueError):
                factors = np.array([math.nan])
            if factors.ndim != 1 or not np.isfinite(factors).all():
                raise RecordingError(
                    f"{_name(meta)}: scale factors must be a list of numbers, not "
                    f"{excerpt(str(scale))}"
                )
            if factors.size != values.shape[1]:
                raise RecordingError(
                    f"{_name(meta)}: {factors.size} scale factors for {values.shape[1]} channels"
                )
            values = values * factors
        for j, (name, unit_text) in enumerate(zip(meta.channels, meta.units, strict=True)):
            try:
                channels.append(Channel.parse(str(name), str(unit_text)))
            except RecordingError as err:
                raise RecordingError(
                    f"{_name(meta)} channel '{excerpt(str(name))}': {err}"
                ) from None
            columns.append(values[:, j])
    start = _start_time(tmeta)
    extra = {
        k: v
        for k, v in vars(tmeta).items()
        if k in ("study_id", "subject_id", "device_id") and isinstance(v, str)
    }
    return Recording.from_display_units(
        np.column_stack(columns),
        fs_hz,
        channels,
        start_time=start,
        metadata={"format": "tsdf", **extra},
    )


def _name(meta: Any) -> str:
    """A binary's file name as the metadata gives it, fit for a message."""
    return excerpt(str(getattr(meta, "file_name", "?")))


def _load(meta: Any) -> FloatArray:
    folder = Path(meta.file_dir_path).resolve()
    path = (folder / str(meta.file_name)).resolve()
    if not path.is_relative_to(folder):
        # an absolute or ../ name would read any file of the server (an upload's samples are
        # downloadable as CSV)
        raise RecordingError(
            f"the TSDF binary {_name(meta)} is not in the folder of its metadata: "
            "expected a file name such as imu_values.bin"
        )
    try:
        if path.is_file():
            # the library reads the rows the metadata declares: a longer binary would be cut
            # without a word, and a huge declared count sizes the read before the file does
            size = path.stat().st_size
            declared = int(meta.rows) * len(meta.channels) * int(meta.bits) // 8
            if size != declared:
                raise RecordingError(
                    f"the TSDF binary {_name(meta)} holds {size} bytes but its metadata "
                    f"declares {int(meta.rows)} rows of {len(meta.channels)} "
                    f"{int(meta.bits)}-bit values ({max(0, declared)} bytes)"
                )
        return np.asarray(tsdf.load_ndarray_from_binary(meta))
    except FileNotFoundError:
        raise RecordingError(f"the TSDF binary {_name(meta)} is missing") from None
    except RecordingError:
        raise
    except Exception as err:
        raise RecordingError(
            f"the TSDF binary {_name(meta)} does not match its metadata ({excerpt(str(err), 200)})"
        ) from None


def find_meta(path: Path, *, shown: str | None = None) -> Path:
    """The TSDF metadata file of ``path`` (itself, or the one *_meta.json a folder holds);
    ``shown`` names the folder in a refusal (the archive a temporary folder was unpacked from)."""
    if path.is_dir():
        metas = sorted(path.rglob("*_meta.json"))
        if len(metas) != 1:
            raise RecordingError(
                f"{shown or path.name} must hold exactly one *_meta.json TSDF metadata file, "
                f"found {len(metas)}"
            )
        return metas[0]
    if not path.name.endswith(".json"):
        raise RecordingError(f"{path.name} is not a TSDF metadata file (*_meta.json)")
    return path


MAX_ZIP_MEMBERS = 1000
"""Most files in a TSDF zip (a recording is a metadata file and a few binaries)."""


def _extract_zip(path: Path, dest: Path, *, max_bytes: int | None) -> Path:
    try:
        with zipfile.ZipFile(path) as archive:
            # (not is_dir(): it raises IndexError on a member whose name is empty; such a
            # member is no file of the recording and is left out below, as a hidden one is)
            members = [m for m in archive.infolist() if not m.filename.endswith("/")]
            if len(members) > MAX_ZIP_MEMBERS:  # before anything is unpacked
                raise RecordingError(
                    f"{path.name} holds {len(members)} files: a TSDF recording is a few (its "
                    f"*_meta.json and binaries; at most {MAX_ZIP_MEMBERS}): zip the recording's "
                    "own folder"
                )
            total = sum(m.file_size for m in members)
            if max_bytes is not None and total > max_bytes:
                raise RecordingError(
                    f"{path.name} unpacks to {human_bytes(total)}, over the "
                    f"{human_bytes(max_bytes)} limit"
                )
            # flattened (no directory can escape dest): two files of one name would overwrite
            # each other, and the recording read would be whichever came last (two recordings
            # in one archive, each in a folder of its own)
            names = [Path(m.filename).name for m in members]
            # (a name of blanks alone is no file of the recording either)
            kept = [
                (m, n)
                for m, n in zip(members, names, strict=True)
                if n.strip() and not n.startswith(".")
            ]
            seen = Counter(names)  # (names.count() made 80,000 members take 50 s)
            twice = sorted({n for _, n in kept if seen[n] > 1})
            if twice:
                raise RecordingError(
                    f"{path.name} holds more than one file named {', '.join(twice[:3])}: it "
                    "must hold one TSDF recording (upload each recording in a zip of its own)"
                )
            for member, name in kept:
                with archive.open(member) as src, (dest / name).open("wb") as out:
                    shutil.copyfileobj(src, out)
    except zipfile.BadZipFile:
        raise RecordingError(f"{path.name} is not a readable zip archive") from None
    except UnicodeDecodeError:  # a member's local header says UTF-8, its name is not
        raise RecordingError(
            f"{path.name} could not be unpacked: a damaged zip archive? (a file name in it is "
            "not valid UTF-8)"
        ) from None
    except (zlib.error, EOFError, OSError) as err:  # damaged data, offsets outside the file
        raise RecordingError(
            f"{path.name} could not be unpacked: a damaged zip archive? "
            f"({excerpt(str(err) or type(err).__name__, 200)})"
        ) from None
    except (NotImplementedError, RuntimeError) as err:  # a compression method, an encrypted file
        raise RecordingError(
            f"{path.name} cannot be unpacked: {excerpt(str(err), 200)}; upload a plain zip"
        ) from None
    return dest


def _start_time(meta: Any) -> datetime | None:
    text = getattr(meta, "start_iso8601", None)
    if not text:
        return None
    try:
        return datetime.fromisoformat(str(text).replace("Z", "+00:00"))
    except ValueError:
        return None


def write_tsdf(recording: Recording, directory: Path, *, stem: str = "recording") -> Path:
    """Write ``<stem>_meta.json``, ``<stem>_time.bin`` and ``<stem>_values.bin`` (float64).

    Values are written in each channel's file unit, times as ``relative_s``. Returns the metadata
    path.
    """
    directory.mkdir(parents=True, exist_ok=True)
    start = recording.start_time or datetime(1970, 1, 1)
    end = start.timestamp() + recording.duration_s
    common: dict[str, Any] = {
        "study_id": str(recording.metadata.get("study_id", "tremorlab")),
        "subject_id": str(recording.metadata.get("subject_id", "X")),
        "device_id": str(recording.metadata.get("device_id", "unknown")),
        "metadata_version": "0.1",
        "start_iso8601": start.isoformat(),
        "end_iso8601": datetime.fromtimestamp(end, tz=start.tzinfo).isoformat(),
    }
    t_meta = tsdf.write_binary_file(
        str(directory),
        f"{stem}_time.bin",
        recording.time_s(),
        {**common, "channels": ["time"], "units": ["relative_s"]},
    )
    v_meta = tsdf.write_binary_file(
        str(directory),
        f"{stem}_values.bin",
        np.ascontiguousarray(recording.display_samples()),
        {
            **common,
            "channels": recording.channel_names,
            "units": [c.unit for c in recording.channels],
        },
    )
    meta_path = directory / f"{stem}_meta.json"
    tsdf.write_metadata([t_meta, v_meta], str(meta_path))
    return meta_path
