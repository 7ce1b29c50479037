"""TremorLab's native live-recording format (``.tlrec``): append-only, crash-safe.

Layout (little-endian; full specification in docs/formats.md)::

    file   = magic "TLREC01\\n" (8 bytes) | u32 H | header JSON (H bytes, UTF-8) | u32 CRC-32(JSON)
             | block*
    block  = "TLBK" | u32 n | u32 CRC-32(n bytes + rows) | n rows
    row    = i64 counter | f64 device_time_s | f64 host_time_s | c x f64 values (SI units)

The header says the channels (name, unit as the device sends it, kind), the nominal rate, the
device and protocol, and the wall-clock and monotonic times at creation. The writer buffers rows
and appends them as one block, then flushes and ``fsync``\\ s, at least every
``flush_interval_s`` (0.5 s by default, so a crash loses less than a second). A writer killed
mid-block leaves a torn tail; :func:`read_native_frames` keeps every complete block whose CRC
matches, skips damaged ones (searching for the next block marker) and cuts the tail off.

As a :class:`~tremorlab.recordings.model.Recording`, rows are placed by their device counter on
the nominal rate's grid: a sample lost in a sequence gap becomes a row of NaN. A counter that goes
backwards (a device restart) or jumps by more than ``max_fill_s`` (or past the file's fill
budget, which bounds what a damaged or crafted file can make the reader allocate) starts a new
segment that is appended without filling; ``metadata["discontinuities"]`` lists them.
"""

import contextlib
import json
import math
import os
import struct
import threading
import time
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from types import TracebackType
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from tremorlab.errors import RecordingError, excerpt
from tremorlab.recordings.model import MAX_FS_HZ, Channel, FloatArray, Recording

__all__ = [
    "BLOCK_MAGIC",
    "NATIVE_MAGIC",
    "FrameLike",
    "NativeData",
    "NativeWriter",
    "read_native",
    "read_native_frames",
    "write_native",
]

NATIVE_MAGIC = b"TLREC01\n"
BLOCK_MAGIC = b"TLBK"
FORMAT_NAME = "tremorlab-native"
FORMAT_VERSION = 1
MAX_FILL_VALUES = 2**26
"""Most NaN values the reader fills into the gaps of one file (512 MiB of float64)."""
_U32 = struct.Struct("<I")
_BLOCK_HEAD = struct.Struct("<4sII")  # magic, n rows, CRC-32 of (n, rows)


class FrameLike(Protocol):
    """Anything with a device frame's four fields (:class:`tremorlab.devices.Frame`)."""

    @property
    def counter(self) -> int: ...
    @property
    def device_time_s(self) -> float: ...
    @property
    def host_time_s(self) -> float: ...
    @property
    def values(self) -> Sequence[float]: ...


def _row_dtype(n_channels: int) -> np.dtype[Any]:
    return np.dtype(
        [
            ("counter", "<i8"),
            ("device_time_s", "<f8"),
            ("host_time_s", "<f8"),
            ("values", "<f8", (n_channels,)),
        ]
    )


def _fsync_dir(path: Path) -> None:
    """Make the file's directory entry durable too (POSIX; a no-op where unsupported)."""
    with contextlib.suppress(OSError):
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


class NativeWriter:
    """Append frames to a new ``.tlrec`` file; thread-safe; a context manager.

    Parameters
    ----------
    path : path
        A new file (an existing one is refused: recordings are never overwritten).
    channels : sequence of Channel
        The frame values' channels, in order; values are in SI units.
    fs_hz : float, Hz
        The nominal sampling rate.
    device : mapping, optional
        JSON-safe description of the source (``url``, ``protocol``, ``baudrate``, ...).
    flush_interval_s : float, s
        Longest time a row waits in memory: :meth:`append` writes, flushes and fsyncs a block
        when the last sync is older than this, and :meth:`poll` does so while no frame comes.
    metadata : mapping, optional
        More JSON-safe header fields (subject code, session id, ...).
    """

    def __init__(
        self,
        path: str | Path,
        channels: Sequence[Channel],
        fs_hz: float,
        *,
        device: Mapping[str, Any] | None = None,
        flush_interval_s: float = 0.5,
        metadata: Mapping[str, Any] | None = None,
        start_time: datetime | None = None,
    ) -> None:
        if not channels:
            raise RecordingError("a native recording needs at least one channel")
        if not (math.isfinite(fs_hz) and fs_hz > 0):
            raise RecordingError(f"sampling rate must be a positive number of Hz, not {fs_hz}")
        if not flush_interval_s > 0:
            raise RecordingError(f"flush interval must be positive, not {flush_interval_s} s")
        self.path = Path(path)
        self.channels = tuple(channels)
        self.fs_hz = float(fs_hz)
        self.flush_interval_s = float(flush_interval_s)
        self._dtype = _row_dtype(len(self.channels))
        self._rows: list[tuple[int, float, float, tuple[float, ...]]] = []
        self._lock = threading.Lock()
        self.n_rows = 0
        self.n_blocks = 0
        created = start_time or datetime.now(UTC)
        header = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "fs_hz": self.fs_hz,
            "channels": [{"name": c.name, "unit": c.unit, "kind": c.kind} for c in self.channels],
            "values": "SI",
            "created_utc": created.astimezone(UTC).isoformat(),
            "created_monotonic_s": time.monotonic(),
            "device": dict(device or {}),
            "metadata": dict(metadata or {}),
        }
        text = json.dumps(header, ensure_ascii=False, allow_nan=False).encode("utf-8")
        try:
            self._file = self.path.open("xb")
        except FileExistsError:
            raise RecordingError(
                f"{self.path} already exists: a recording is never overwritten"
            ) from None
        self._file.write(NATIVE_MAGIC + _U32.pack(len(text)) + text + _U32.pack(zlib.crc32(text)))
        self._sync()
        _fsync_dir(self.path)
        self.last_sync_s = time.monotonic()

    def __enter__(self) -> "NativeWriter":
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return self._file.closed

    def append(
        self, counter: int, device_time_s: float, host_time_s: float, values: Sequence[float]
    ) -> None:
        """Buffer one row; write a block if the last sync is ``flush_interval_s`` old."""
        if len(values) != len(self.channels):
            raise RecordingError(
                f"expected {len(self.channels)} values per frame but found {len(values)}"
            )
        with self._lock:
            if self._file.closed:
                raise RecordingError(f"{self.path} is closed")
            self._rows.append((int(counter), device_time_s, host_time_s, tuple(values)))
            if time.monotonic() - self.last_sync_s >= self.flush_interval_s:
                self._flush_locked()

    def append_frame(self, frame: FrameLike) -> None:
        self.append(frame.counter, frame.device_time_s, frame.host_time_s, frame.values)

    def extend(self, frames: Iterable[FrameLike]) -> None:
        for f in frames:
            self.append_frame(f)

    def append_block(
        self,
        counter: npt.ArrayLike,
        device_time_s: npt.ArrayLike,
        host_time_s: npt.ArrayLike,
        values: npt.ArrayLike,
    ) -> None:
        """Write many rows at once as one block (after any buffered rows), then sync.

        ``counter``, ``device_time_s``, ``host_time_s``: ``(n,)``; ``values``: ``(n, c)``, SI.
        """
        vals = np.asarray(values, dtype=np.float64)
        if vals.ndim != 2 or vals.shape[1] != len(self.channels):
            raise RecordingError(
                f"expected ({len(self.channels)} columns) values of shape (n, "
                f"{len(self.channels)}) but found {vals.shape}"
            )
        rows = np.empty(vals.shape[0], dtype=self._dtype)
        rows["counter"] = np.asarray(counter)
        rows["device_time_s"] = np.asarray(device_time_s)
        rows["host_time_s"] = np.asarray(host_time_s)
        rows["values"] = vals
        with self._lock:
            self._flush_locked()
            self._write_block(rows)
            self._sync()

    def poll(self) -> None:
        """Flush if due; call it regularly when frames may stop (a stalled device)."""
        with self._lock:
            if self._rows and time.monotonic() - self.last_sync_s >= self.flush_interval_s:
                self._flush_locked()

    def flush(self) -> None:
        """Write the buffered rows as one block, flush and fsync now."""
        with self._lock:
            self._flush_locked()

    def close(self) -> None:
        with self._lock:
            if not self._file.closed:
                self._flush_locked()
                self._file.close()

    def _flush_locked(self) -> None:
        if self._file.closed:
            raise RecordingError(f"{self.path} is closed")
        if self._rows:
            self._write_block(np.array(self._rows, dtype=self._dtype))
            self._rows.clear()
        self._sync()

    def _write_block(self, rows: npt.NDArray[Any]) -> None:
        count = _U32.pack(len(rows))
        payload = rows.tobytes()
        crc = zlib.crc32(payload, zlib.crc32(count))
        self._file.write(BLOCK_MAGIC + count + _U32.pack(crc) + payload)
        self.n_rows += len(rows)
        self.n_blocks += 1

    def _sync(self) -> None:
        self._file.flush()
        os.fsync(self._file.fileno())
        self.last_sync_s = time.monotonic()


@dataclass(frozen=True, slots=True)
class NativeData:
    """The rows of a ``.tlrec`` file as stored.

    Attributes
    ----------
    header : dict, the file's header
    channels : tuple of Channel
    counter : (n,) int64, device counters
    device_time_s, host_time_s : (n,) float64, s
    values : (n, c) float64, SI
    n_blocks : int, complete blocks read
    damaged_blocks : int, blocks skipped for a bad CRC or marker
    torn_tail_bytes : int, bytes cut off the end (an interrupted write)
    """

    header: dict[str, Any]
    channels: tuple[Channel, ...]
    counter: npt.NDArray[np.int64]
    device_time_s: FloatArray
    host_time_s: FloatArray
    values: FloatArray
    n_blocks: int
    damaged_blocks: int
    torn_tail_bytes: int


def _header(path: Path, data: bytes) -> tuple[dict[str, Any], int]:
    if not data.startswith(NATIVE_MAGIC):
        raise RecordingError(f"{path.name} is not a TremorLab native recording (no TLREC01 mark)")
    if len(data) < 12:
        raise RecordingError(f"{path.name} ends inside its header")
    (size,) = _U32.unpack_from(data, 8)
    end = 12 + size
    if len(data) < end + 4:
        raise RecordingError(f"{path.name} ends inside its header")
    text = data[12:end]
    if zlib.crc32(text) != _U32.unpack_from(data, end)[0]:
        raise RecordingError(f"{path.name} has a damaged header (CRC mismatch)")
    try:
        header = json.loads(text.decode("utf-8"))
    except ValueError:  # not UTF-8, not JSON
        raise RecordingError(f"{path.name} has a damaged header (not JSON)") from None
    except RecursionError:  # arrays in arrays past Python's stack: no writer makes that
        raise RecordingError(f"{path.name} has a damaged header (nested too deep)") from None
    if not isinstance(header, dict):
        raise RecordingError(f"{path.name} has a header that is not a JSON object")
    if header.get("format") != FORMAT_NAME or header.get("version") != FORMAT_VERSION:
        raise RecordingError(
            f"{path.name} is {excerpt(str(header.get('format')))} version "
            f"{excerpt(str(header.get('version')))}: expected {FORMAT_NAME} version "
            f"{FORMAT_VERSION}"
        )
    fs_hz = header.get("fs_hz")
    if (
        not isinstance(fs_hz, int | float)
        or isinstance(fs_hz, bool)
        or not 0 < fs_hz <= MAX_FS_HZ  # NaN fails this too
    ):
        raise RecordingError(
            f"{path.name} has a header whose fs_hz is {excerpt(str(fs_hz))}: expected a "
            f"positive number of Hz up to {MAX_FS_HZ:g}"
        )
    if not isinstance(header.get("metadata", {}), dict):
        raise RecordingError(f"{path.name} has a header whose metadata is not a JSON object")
    return header, end + 4


def _channels(path: Path, header: dict[str, Any]) -> tuple[Channel, ...]:
    specs = header.get("channels")
    if not isinstance(specs, list) or not specs:
        raise RecordingError(f"{path.name} has a header without a list of channels")
    out = []
    for spec in specs:
        fields = [spec.get(k) for k in ("name", "unit", "kind")] if isinstance(spec, dict) else []
        if len(fields) != 3 or not all(isinstance(f, str) for f in fields):
            raise RecordingError(
                f"{path.name} has a header channel {excerpt(json.dumps(spec))}: expected "
                '{"name": ..., "unit": ..., "kind": ...} with text values'
            )
        out.append(Channel(fields[0], fields[1], fields[2]))  # type: ignore[arg-type]
    return tuple(out)


def read_native_frames(path: str | Path) -> NativeData:
    """Every intact row of a ``.tlrec`` file, recovering one whose writer was killed.

    Raises
    ------
    RecordingError
        If the file is not a native recording or its header is damaged.
    """
    p = Path(path)
    data = p.read_bytes()
    header, pos = _header(p, data)
    channels = _channels(p, header)
    dtype = _row_dtype(len(channels))
    parts: list[npt.NDArray[Any]] = []
    damaged = 0
    torn = 0
    n = len(data)
    while pos < n:
        ok = False
        if n - pos >= _BLOCK_HEAD.size:
            magic, rows, crc = _BLOCK_HEAD.unpack_from(data, pos)
            end = pos + _BLOCK_HEAD.size + rows * dtype.itemsize
            if magic == BLOCK_MAGIC and end <= n:
                body = memoryview(data)[pos + _BLOCK_HEAD.size : end]
                if zlib.crc32(body, zlib.crc32(data[pos + 4 : pos + 8])) == crc:
                    parts.append(
                        np.frombuffer(data, dtype, count=rows, offset=pos + _BLOCK_HEAD.size)
                    )
                    pos = end
                    ok = True
        if ok:
            continue
        nxt = data.find(BLOCK_MAGIC, pos + 1)
        if nxt < 0:
            torn = n - pos
            break
        damaged += 1
        pos = nxt
    rows_all = np.concatenate(parts) if parts else np.empty(0, dtype)
    return NativeData(
        header=header,
        channels=channels,
        counter=rows_all["counter"].astype(np.int64),
        device_time_s=rows_all["device_time_s"].astype(np.float64),
        host_time_s=rows_all["host_time_s"].astype(np.float64),
        values=rows_all["values"].astype(np.float64).reshape(-1, len(channels)),
        n_blocks=len(parts),
        damaged_blocks=damaged,
        torn_tail_bytes=torn,
    )


def read_native(path: str | Path, *, max_fill_s: float = 600.0) -> Recording:
    """A ``.tlrec`` file as a Recording on the nominal rate's grid (NaN rows for lost samples).

    Parameters
    ----------
    path : path
    max_fill_s : float, s
        Longest counter gap filled with NaN rows; a longer one (or a counter going backwards)
        starts a new segment appended directly.

    Raises
    ------
    RecordingError
        If the file is not a native recording, its header is damaged, or it holds no frame.
    """
    d = read_native_frames(path)
    name = Path(path).name
    if d.counter.size == 0:
        raise RecordingError(f"{name} holds no complete frame")
    fs_hz = float(d.header["fs_hz"])
    max_fill = max(1, round(max_fill_s * fs_hz))
    # All the NaN rows together are bounded too, so that a crafted file cannot make the reader
    # allocate without limit: at most max_fill_s of the nominal rate or 10x the rows stored,
    # and never more than MAX_FILL_VALUES values; a gap past the budget starts a segment.
    budget = min(max(10 * d.counter.size, max_fill), MAX_FILL_VALUES // len(d.channels))
    step = np.diff(d.counter)
    fill = np.where((step > 1) & (step <= max_fill), step - 1, 0)
    over_budget = (fill > 0) & (np.cumsum(fill) > budget)
    breaks = np.flatnonzero((step <= 0) | (step > max_fill) | over_budget) + 1
    starts = np.concatenate([[0], breaks])
    ends = np.concatenate([breaks, [d.counter.size]])
    blocks = []
    discontinuities = []
    offset = 0
    for s, e in zip(starts, ends, strict=True):
        c = d.counter[s:e]
        seg = np.full((int(c[-1] - c[0]) + 1, len(d.channels)), np.nan)
        seg[c - c[0]] = d.values[s:e]
        if s > 0:
            discontinuities.append(
                {
                    "at_sample": offset,
                    "counter_before": int(d.counter[s - 1]),
                    "counter_after": int(c[0]),
                }
            )
        blocks.append(seg)
        offset += seg.shape[0]
    samples = np.concatenate(blocks)
    missing = int(samples.shape[0] - d.counter.size)
    metadata: dict[str, Any] = {
        **d.header.get("metadata", {}),
        "format": "native",
        "device": d.header.get("device", {}),
        "frames": int(d.counter.size),
        "missing_samples": missing,
        "first_counter": int(d.counter[0]),
        "last_counter": int(d.counter[-1]),
        "discontinuities": discontinuities,
        "recovery": {"damaged_blocks": d.damaged_blocks, "torn_tail_bytes": d.torn_tail_bytes},
    }
    return Recording(samples, fs_hz, d.channels, _start_time(d), metadata)


def _start_time(d: NativeData) -> datetime | None:
    """Wall clock of the first row: creation time plus the monotonic delay to its arrival."""
    try:
        created = datetime.fromisoformat(d.header["created_utc"])
    except (KeyError, TypeError, ValueError):
        return None
    first = float(d.host_time_s[0])
    t0 = d.header.get("created_monotonic_s")
    if math.isfinite(first) and isinstance(t0, int | float) and first >= t0:
        try:
            return created + timedelta(seconds=first - t0)
        except OverflowError:  # a damaged monotonic time
            return created
    return created


def write_native(recording: Recording, path: str | Path, *, block_rows: int = 65_536) -> Path:
    """Write a whole Recording as ``.tlrec`` (counters 0..n-1, device time i / fs, no host time)."""
    p = Path(path)
    n = recording.n_samples
    with NativeWriter(
        p,
        recording.channels,
        recording.fs_hz,
        device={"source": "recording"},
        metadata={k: v for k, v in recording.metadata.items() if _json_safe(v)},
        start_time=recording.start_time,
    ) as w:
        for i in range(0, n, block_rows):
            idx = np.arange(i, min(n, i + block_rows))
            w.append_block(
                idx, idx / recording.fs_hz, np.full(idx.size, np.nan), recording.samples[idx]
            )
    return p


def _json_safe(value: Any) -> bool:
    try:
        json.dumps(value, allow_nan=False)
    except (TypeError, ValueError):
        return False
    return True
