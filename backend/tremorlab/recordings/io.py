"""Read and write any supported recording format by path."""

from pathlib import Path
from typing import Literal

from tremorlab.errors import RecordingError
from tremorlab.recordings.model import Recording

__all__ = [
    "RecordingFormat",
    "detect_format",
    "human_bytes",
    "read_recording",
    "write_recording",
]

RecordingFormat = Literal["csv", "edf", "bdf", "tsdf", "native"]

_SUFFIXES: dict[str, RecordingFormat] = {
    ".csv": "csv",
    ".txt": "csv",
    ".edf": "edf",
    ".bdf": "bdf",
    ".json": "tsdf",
    ".zip": "tsdf",
    ".tlrec": "native",
}


def marks_gaps(path: str | Path) -> bool:
    """Whether NaN samples in ``path`` mark gaps: TremorLab's own format (.tlrec) writes a
    sensor's outage so (the live recorder keeps the sample grid), and so does its CSV export of
    such a recording (``# gaps: nan``); in the other formats a NaN sample is an error (see
    :meth:`Recording.check_finite`)."""
    fmt = detect_format(Path(path))
    if fmt == "csv":
        from tremorlab.recordings.csv_io import csv_marks_gaps

        return csv_marks_gaps(Path(path))
    return fmt == "native"


def detect_format(path: Path) -> RecordingFormat:
    """The format of ``path``: a TSDF directory, else by suffix, else by the first bytes."""
    if path.is_dir():
        return "tsdf"
    fmt = _SUFFIXES.get(path.suffix.lower())
    if fmt is not None:
        return fmt
    with path.open("rb") as f:
        head = f.read(8)
    if head.startswith(b"0       "):
        return "edf"
    if head.startswith(b"\xffBIOSEMI"):
        return "bdf"
    if head.startswith(b"PK\x03\x04"):
        return "tsdf"
    if head.startswith(b"TLREC"):
        return "native"
    raise RecordingError(
        f"cannot tell the format of {path.name}: expected .csv, .edf, .bdf, .tlrec, a TSDF "
        "*_meta.json, a TSDF directory or a .zip of one"
    )


def human_bytes(n: int) -> str:
    """``1536`` -> ``"1.5 KiB"``: sizes in messages a person reads."""
    size = float(n)
    for unit in ("bytes", "KiB", "MiB", "GiB"):
        if size < 1024 or unit == "GiB":
            return f"{int(size)} bytes" if unit == "bytes" else f"{size:.1f} {unit}"
        size /= 1024
    return f"{size:.1f} GiB"


def _size_bytes(path: Path) -> int:
    """Bytes a read would load: a TSDF metadata file counts with the binaries beside it."""
    if path.is_dir():  # the files beside its one metadata file, not all the folder holds
        from tremorlab.recordings.tsdf_io import find_meta

        path = find_meta(path)
    if path.name.endswith("_meta.json"):
        return sum(p.stat().st_size for p in path.parent.iterdir() if p.is_file())
    return path.stat().st_size


def read_recording(
    path: str | Path,
    *,
    fs_hz: float | None = None,
    max_bytes: int | None = None,
    fmt: RecordingFormat | None = None,
) -> Recording:
    """Read a recording, samples converted to SI.

    Parameters
    ----------
    path : str or Path
    fs_hz : float, Hz, optional
        Sampling rate for CSV files without a time column (ignored by self-describing formats).
    max_bytes : int, optional
        Refuse files larger than this (the setting ``TREMORLAB_MAX_RECORDING_BYTES``).
    fmt : optional
        Force a format instead of detecting it.

    Raises
    ------
    RecordingError
        With one sentence saying what is wrong with the file.
    """
    p = Path(path)
    if not p.exists():
        raise RecordingError(f"{p} does not exist")
    size = _size_bytes(p)
    if max_bytes is not None and size > max_bytes:
        raise RecordingError(
            f"{p.name} is {human_bytes(size)}, over the {human_bytes(max_bytes)} limit "
            "(TREMORLAB_MAX_RECORDING_BYTES)"
        )
    if size == 0:
        raise RecordingError(f"{p.name} is empty")
    kind = fmt or detect_format(p)
    if kind == "csv":
        from tremorlab.recordings.csv_io import read_csv

        return read_csv(p, fs_hz=fs_hz)
    if kind in ("edf", "bdf"):
        from tremorlab.recordings.edf_io import read_edf

        return read_edf(p)
    if kind == "native":
        from tremorlab.recordings.native import read_native

        return read_native(p)
    from tremorlab.recordings.tsdf_io import read_tsdf

    return read_tsdf(p, max_bytes=max_bytes)


def write_recording(
    recording: Recording, path: str | Path, *, fmt: RecordingFormat | None = None
) -> Path:
    """Write ``recording`` in the format its suffix names (.csv, .edf, .bdf, .tlrec; a directory:
    TSDF)."""
    p = Path(path)
    kind = fmt or _SUFFIXES.get(p.suffix.lower()) or ("tsdf" if not p.suffix else None)
    if kind == "csv":
        from tremorlab.recordings.csv_io import write_csv

        write_csv(recording, p)
    elif kind in ("edf", "bdf"):
        from tremorlab.recordings.edf_io import write_edf

        write_edf(recording, p, file_type="bdf" if kind == "bdf" else "edf")
    elif kind == "native":
        from tremorlab.recordings.native import write_native

        write_native(recording, p)
    elif kind == "tsdf":
        from tremorlab.recordings.tsdf_io import write_tsdf

        directory = p.parent if p.suffix == ".json" else p
        stem = p.name.removesuffix("_meta.json") if p.suffix == ".json" else "recording"
        return write_tsdf(recording, directory, stem=stem)
    else:
        raise RecordingError(
            f"cannot write {p.name}: use a .csv, .edf, .bdf or .tlrec suffix, or a directory for "
            "TSDF"
        )
    return p
