"""EDF+ and BDF recordings through pyedflib, the clinical exchange formats.

EDF stores 16-bit and BDF 24-bit integers with a physical range per signal; pyedflib converts to
and from physical values. Signals of different rates are brought to the highest rate with a
polyphase anti-imaging filter (the metadata says which were resampled), because a
:class:`Recording` has one rate. Labels and units must be ASCII in EDF: ``m/s²`` is written
``m/s^2`` and ``µV`` ``uV``; the reader maps them back.
"""

import math
import re
import shutil
import tempfile
import warnings
from dataclasses import dataclass
from datetime import UTC, datetime
from fractions import Fraction
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pyedflib
from pyedflib._extensions._pyedflib import set_starttime_subsecond
from scipy import signal

from tremorlab.errors import RecordingError, excerpt, first_line
from tremorlab.recordings.io import human_bytes
from tremorlab.recordings.model import Channel, FloatArray, Recording
from tremorlab.signals.preprocess import edge_padding

__all__ = ["read_edf", "write_edf"]

# largest up- or down-sampling factor of a signal brought to the fastest one's rate: the polyphase
# filter has 20 taps per unit of it (2^16: 10 MiB of taps, any whole-Hz rates up to 65 kHz)
_MAX_RESAMPLE_FACTOR = 2**16
_ASCII_UNIT = {"m/s²": "m/s^2", "µV": "uV", "N·m": "N.m", "1": ""}


def read_edf(path: Path) -> Recording:
    """Read an EDF, EDF+, BDF or BDF+ file.

    A signal whose header gives an empty physical or digital range (minimum equal to maximum,
    which the standard forbids: its samples cannot be scaled) is skipped and named, as a signal
    in a unit TremorLab does not convert is; the rest of the file is read. pyedflib refuses to
    open such a file at all (an EDF+ for either range, a plain EDF for the physical one), so it
    is read from a private temporary copy whose header gives those signals a range of 0 to 1
    (an EDF+ annotation signal with an empty physical range: -1 to 1, and it is read).

    Raises
    ------
    RecordingError
        If pyedflib cannot open the file (truncated, not EDF) or it has no signals.
    """
    _check_size(path)
    try:
        reader = pyedflib.EdfReader(str(path))
    except OSError as err:
        # the library names the file by its full path: on a server, where the upload is
        # staged (never a client's business); the name is said once already
        why = first_line(err).replace(f"{path}: ", "").replace(str(path), path.name)
        flat = _flat_signals(path)  # the library names the field, not the signal
        if flat:
            return _read_without_flat(path, flat, why)
        raise _unreadable(path, why) from None
    return _read(path, reader, {})


def _unreadable(path: Path, why: str) -> RecordingError:
    """The refusal of a file pyedflib cannot open (``why``: its first word, of the file's
    name)."""
    if "discontinuous" in why.lower():
        return RecordingError(
            f"{path.name} is an EDF+D (discontinuous) file, which TremorLab does not read: "
            "export it as EDF+C (continuous), or as one file per continuous part"
        )
    return RecordingError(f"{path.name} is not a readable EDF/BDF file ({why})")


@dataclass(frozen=True, slots=True)
class _Flat:
    """A signal whose header gives an empty physical or digital range."""

    header_index: int  # among all the header's signals, 0-based
    reader_index: int | None  # among pyedflib's (annotation signals left out); None: one
    reason: str


# a (physical or digital) minimum and maximum field, their offsets (x ns) in the signal headers
_RANGE_FIELDS = {"physical": (104, 112), "digital": (120, 128)}


def _read_without_flat(path: Path, flat: list[_Flat], why: str) -> Recording:
    """Read ``path`` from a copy whose header gives each data signal of ``flat`` a range of 0
    to 1, those signals skipped, and each annotation signal a physical range of -1 to 1 (its
    digital range is the standard's; the library checks it)."""
    tmp: str | None = None
    try:
        try:
            tmp = tempfile.mkdtemp(prefix="tremorlab-edf-")  # (the owner's only)
            copy = Path(tmp) / "unflattened.edf"
            shutil.copyfile(path, copy)
            with copy.open("r+b") as f:
                ns = int(f.read(256)[252:256].decode("ascii").strip())
                for sig in flat:
                    annotation = sig.reader_index is None
                    ranges = ("physical",) if annotation else ("physical", "digital")
                    for what in ranges:
                        lo, hi = _RANGE_FIELDS[what]
                        for offset, value in ((lo, "-1" if annotation else "0"), (hi, "1")):
                            f.seek(256 + ns * offset + 8 * sig.header_index)
                            f.write(value.ljust(8).encode("ascii"))
        except OSError as err:  # a full temporary directory, say
            raise RecordingError(
                f"{path.name} has a signal without a range ({flat[0].reason.split(':')[0]}), "
                "and the working copy it is read from could not be made on this computer "
                f"({err.strerror or type(err).__name__})"
            ) from None
        try:
            reader = pyedflib.EdfReader(str(copy))
        except OSError as err:  # something else is wrong with it too: refused for that
            again = first_line(err).replace(f"{copy}: ", "").replace(str(copy), path.name)
            raise _unreadable(path, again or why) from None
        skip = {s.reader_index: s.reason for s in flat if s.reader_index is not None}
        return _read(path, reader, skip)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def _read(path: Path, reader: Any, flat: dict[int, str]) -> Recording:
    """The recording of an open reader (closed here) of ``path``; the signals of ``flat``
    (index: why) skipped."""
    try:
        n = reader.signals_in_file
        if n == 0:
            raise RecordingError(f"{path.name} holds no signals")
        all_labels = [str(label).strip() for label in reader.getSignalLabels()]
        all_rates = [float(r) for r in reader.getSampleFrequencies()]
        numbers: list[int] = []  # of the signals read, in the file (1-based)
        rates: list[float] = []
        channels: list[Channel] = []
        skipped: list[dict[str, Any]] = []
        first_refusal = ""
        names: set[str] = set()
        for i in range(n):
            unit = reader.getPhysicalDimension(i).strip()
            try:
                if i in flat:
                    raise RecordingError(flat[i])
                if reader.getDigitalMinimum(i) == reader.getDigitalMaximum(i):
                    # the library would give the raw counts as if physical values
                    raise RecordingError(
                        f"its digital minimum and maximum are both {reader.getDigitalMinimum(i)}"
                        ": its samples cannot be scaled to physical units"
                    )
                if reader.getDigitalMinimum(i) > reader.getDigitalMaximum(i):
                    # which the standard forbids: the library would negate every sample
                    raise RecordingError(
                        f"its digital minimum {reader.getDigitalMinimum(i)} is above its "
                        f"maximum {reader.getDigitalMaximum(i)}: its samples' sign is unknown"
                    )
                channel = Channel.parse(_unique(all_labels[i] or f"signal_{i + 1}", names), unit)
            except RecordingError as err:
                # a clinical EDF carries side signals in units TremorLab does not convert
                # (a temperature in degC, SpO2 in %): skipped and named, the rest is read
                first_refusal = first_refusal or f"signal {i + 1} '{excerpt(all_labels[i])}': {err}"
                skipped.append(
                    {"signal": i + 1, "label": all_labels[i], "unit": unit, "reason": str(err)}
                )
                continue
            names.add(channel.name)
            channels.append(channel)
            numbers.append(i + 1)
            rates.append(all_rates[i])
        if not channels:
            raise RecordingError(f"{path.name} has no signal TremorLab can read ({first_refusal})")
        start: datetime | None = _start_time(reader)
        onsets, durations, texts = reader.readAnnotations()
        annotations = [
            {"onset_s": float(o), "duration_s": float(d) if d >= 0 else None, "text": str(t)}
            for o, d, t in zip(onsets, durations, texts, strict=True)
        ]
        equipment = reader.getEquipment().strip() if hasattr(reader, "getEquipment") else ""
        additional = str(reader.getHeader().get("recording_additional", ""))
        written_n = _written_length(additional)
        if (
            equipment == "TremorLab"
            and start is not None
            and start.replace(tzinfo=None) == _NO_START
        ):
            start = None  # TremorLab's stand-in: the recording has no start time
        counts = [int(reader.getNSamples()[k - 1]) for k in numbers]
        fs_hz = max(rates)
        fastest = counts[rates.index(fs_hz)]
        n_out = min(round(n * fs_hz / r) for n, r in zip(counts, rates, strict=True))
        if written_n is not None and 0 < written_n <= n_out:
            n_out = written_n  # EDF pads the last data record; TremorLab notes the true length
        # each signal read into its column of one array, then converted there (before: every
        # signal's own array, their copy, and the copy in SI: 14 times the file's size)
        data = np.empty((n_out, len(channels)))
        for i, rate in enumerate(rates):
            _place(
                path,
                data,
                i,
                reader.readSignal(numbers[i] - 1),
                rate,
                fs_hz,
                fastest,
                label=f"signal {numbers[i]} '{excerpt(all_labels[numbers[i] - 1])}'",
            )
    finally:
        reader.close()
    resampled = [channels[i].name for i, r in enumerate(rates) if r != fs_hz]
    # BDF's first byte is 255 ("\xffBIOSEMI"), EDF's "0" (the recording said "edf" for both)
    with path.open("rb") as f:
        kind = "bdf" if f.read(1) == b"\xff" else "edf"
    metadata: dict[str, Any] = {"format": kind, "annotations": annotations}
    if equipment:
        metadata["equipment"] = equipment
    if resampled:
        metadata["resampled_channels"] = resampled
    if skipped:
        metadata["skipped_signals"] = skipped
    return Recording.from_display_units(
        data, fs_hz, channels, start_time=start, metadata=metadata, owned=True
    )


def _place(
    path: Path,
    data: FloatArray,
    i: int,
    values: Any,
    rate: float,
    fs_hz: float,
    fastest: int,
    *,
    label: str,
) -> None:
    """Signal ``i``'s samples into ``data[:, i]``, brought to the fastest signal's rate."""
    col = np.asarray(values, dtype=np.float64)
    n_out = data.shape[0]
    if rate != fs_hz and len(col):
        # every signal has the same data records, so the ratio of the sample counts is the
        # exact ratio of the rates (2048/2047 Hz too: no rounding that shortens a column)
        ratio = Fraction(fastest, len(col))
        if max(ratio.numerator, ratio.denominator) > _MAX_RESAMPLE_FACTOR:
            raise RecordingError(
                f"{path.name} {label} at {rate:g} Hz "
                f"cannot be brought to the {fs_hz:g} Hz of the fastest signal: the ratio "
                f"of their rates is {ratio.numerator}/{ratio.denominator}, not a simple "
                "fraction"
            )
        # extended along the line through its ends (with zeros an offset rang at both)
        col = signal.resample_poly(
            col, ratio.numerator, ratio.denominator, padtype=edge_padding(len(col))
        )
    data[:, i] = col[:n_out]


def write_edf(
    recording: Recording, path: Path, *, file_type: Literal["edf", "bdf"] = "edf"
) -> None:
    """Write EDF+ (16-bit) or BDF+ (24-bit) with each channel in its file unit.

    Raises
    ------
    RecordingError
        For NaN samples (EDF has no missing value), non-ASCII labels, or a rate that no data
        record of at most 60 s holds a whole number of samples of.
    """
    finite = np.isfinite(recording.samples)
    if not finite.all():
        # a live recording's sensor dropout: rows of NaN (EDF+C has no missing value)
        rows = np.flatnonzero(~finite.all(axis=1))
        raise RecordingError(
            f"{file_type.upper()} cannot hold missing samples, and this recording has "
            f"{rows.size} (NaN, the first at {rows[0] / recording.fs_hz:.2f} s: where the "
            "sensor sent nothing): download it as CSV, which writes them as nan"
        )
    record_s = _record_duration(recording.fs_hz)
    digital_max = 32767 if file_type == "edf" else 8388607
    headers: list[dict[str, str | int | float | None]] = []
    display = recording.display_samples()
    for i, ch in enumerate(recording.channels):
        if not ch.name.isascii() or len(ch.name) > 16:
            raise RecordingError(f"EDF labels are at most 16 ASCII characters; '{ch.name}' is not")
        lo, hi = float(display[:, i].min()), float(display[:, i].max())
        lo, hi = _physical_range(lo, hi)
        headers.append(
            {
                "label": ch.name,
                "dimension": _ASCII_UNIT.get(ch.unit, ch.unit),
                "sample_frequency": recording.fs_hz,
                "physical_min": lo,
                "physical_max": hi,
                "digital_min": -digital_max - 1,
                "digital_max": digital_max,
                "transducer": ch.kind,
                "prefilter": "",
            }
        )
    kind = pyedflib.FILETYPE_EDFPLUS if file_type == "edf" else pyedflib.FILETYPE_BDFPLUS
    writer = pyedflib.EdfWriter(str(path), len(headers), file_type=kind)
    try:
        writer.setSignalHeaders(headers)
        with warnings.catch_warnings():
            # pyedflib warns that a forced record duration may change rates; ours is exact.
            warnings.simplefilter("ignore", UserWarning)
            writer.setDatarecordDuration(record_s)
        # EDF's start is a local date and time without a zone: TremorLab writes UTC (a start
        # with an offset was written as its wall-clock time, read back hours off). Without a
        # start, a fixed stand-in, tagged (pyedflib would write the moment of writing: every
        # export of one recording differed, and claimed a start it never had; _NO_START)
        start = recording.start_time
        if start is not None and start.tzinfo is not None:
            start = start.astimezone(UTC).replace(tzinfo=None)
        writer.setStartdatetime((start or _NO_START).replace(microsecond=0))
        writer.setEquipment("TremorLab")
        # EDF holds whole data records, so the last one is padded; the true length goes in the
        # header's recording-additional field, which TremorLab's reader honours.
        additional = f"{_LENGTH_TAG}{recording.n_samples}"
        writer.setRecordingAdditional(additional)
        writer.setPatientCode(str(recording.metadata.get("patient_code", "X"))[:80])
        if start is not None and start.microsecond:
            # EDF+'s fraction of a second, in edflib's units of 100 ns, set after the last
            # header setter (each one writes pyedflib's own again, which multiplies by 100,
            # not 10: a fraction of 0.1 s or more was refused and lost, a smaller one written
            # 10 times too large for any other reader)
            set_starttime_subsecond(writer.handle, start.microsecond * 10)
        writer.writeSamples([np.ascontiguousarray(display[:, i]) for i in range(len(headers))])
        for onset_s, duration_s, text in _annotations(recording.metadata.get("annotations")):
            if 0.0 <= onset_s <= recording.duration_s:  # (edflib drops the others)
                writer.writeAnnotation(onset_s, -1 if duration_s is None else duration_s, text)
    finally:
        writer.close()


_LENGTH_TAG = "tremorlab_n_samples="
_NO_START = datetime(1985, 1, 1)
"""The start TremorLab writes for a recording without one (EDF's earliest date; EDF+ cannot say
"unknown" here), read back as none from a file of TremorLab's (its equipment field)."""


def _start_time(reader: Any) -> datetime | None:
    """The file's start, UTC as TremorLab writes it (EDF has no zone), with EDF+'s fraction of
    a second read in edflib's units of 100 ns (pyedflib's own reader divides them by 100, not
    10: 0.345678 s read as 0.034568 s)."""
    start: datetime | None = reader.getStartdatetime()
    if start is None:
        return None
    subsecond = int(getattr(reader, "starttime_subsecond", 0) or 0)
    if 0 < subsecond <= 9_999_999:
        start = start.replace(microsecond=min(round(subsecond / 10), 999_999))
    return start.replace(tzinfo=UTC)


def _unique(label: str, taken: set[str]) -> str:
    """``label``, or ``label_2``, ``label_3`` ... when another signal has it (clinical EDFs
    often label two signals "EMG")."""
    name, k = label, 1
    while name in taken:
        k += 1
        name = f"{label}_{k}"
    return name


def _flat_signals(path: Path) -> list[_Flat]:
    """The signals whose header gives an empty physical or digital range (minimum equal to
    maximum); none if the header cannot be read. In an EDF+ or BDF+ the annotation signals
    ("EDF Annotations", anywhere among the signals) have no index of pyedflib's."""
    try:
        with path.open("rb") as f:
            head = f.read(256)
            ns = int(head[252:256].decode("ascii").strip())
            if not 0 < ns <= 4096:
                return []
            block = f.read(256 * ns)
    except (OSError, ValueError, UnicodeDecodeError):
        return []
    if len(block) < 256 * ns:
        return []
    plus = head[192:196] in (b"EDF+", b"BDF+")

    def field(offset: int, width: int, i: int) -> str:  # field i of a header column
        at = ns * offset + i * width
        return block[at : at + width].decode("ascii", "replace").strip()

    # column offsets (x ns): label 16, transducer 80, dimension 8, then the four ranges of 8
    flat: list[_Flat] = []
    data_signals = 0  # before signal i
    for i in range(ns):
        annotation = plus and field(0, 16, i) in ("EDF Annotations", "BDF Annotations")
        for what, (lo, hi) in _RANGE_FIELDS.items():
            a, b = field(lo, 8, i), field(hi, 8, i)
            try:
                same = float(a) == float(b)
            except ValueError:
                continue
            if same:
                reason = (
                    f"its {what} minimum and maximum are both {a}: its samples cannot be "
                    "scaled to physical units"
                )
                flat.append(_Flat(i, None if annotation else data_signals, reason))
                break
        data_signals += not annotation
    return flat


def _annotations(value: Any) -> list[tuple[float, float | None, str]]:
    """The annotations to write: the EDF reader's (onset, duration, text), or a text alone (a
    CSV's comment line "# annotations: ...") as one annotation at the start; others left out."""
    if isinstance(value, str):
        return [(0.0, None, value)] if value.strip() else []
    if not isinstance(value, list):
        return []
    out: list[tuple[float, float | None, str]] = []
    for ann in value:
        if not isinstance(ann, dict) or "text" not in ann:
            continue
        try:
            onset = float(ann.get("onset_s", 0.0))
            duration = ann.get("duration_s")
            duration = None if duration is None else float(duration)
        except (TypeError, ValueError):
            continue
        if math.isfinite(onset) and (duration is None or math.isfinite(duration)):
            out.append((onset, duration, _annotation_text(str(ann["text"]))))
    return out


ANNOTATION_BYTES = 40
"""The longest annotation text edflib writes, in UTF-8 bytes (it cut longer ones silently)."""


def _annotation_text(text: str) -> str:
    """``text`` as an EDF+ annotation holds it: the TAL's separators (NUL, 0x14, 0x15, which
    split it into two or ended it) as spaces; past :data:`ANNOTATION_BYTES`, cut at a
    character's end and marked with "…"."""
    text = re.sub(r"[\x00\x14\x15]", " ", text)
    raw = text.encode("utf-8")
    if len(raw) <= ANNOTATION_BYTES:
        return text
    mark = "…".encode()
    return raw[: ANNOTATION_BYTES - len(mark)].decode("utf-8", "ignore") + "…"


def _written_length(recording_additional: str) -> int | None:
    found = re.search(rf"{_LENGTH_TAG}(\d+)", str(recording_additional))
    return int(found.group(1)) if found else None


def _record_duration(fs_hz: float) -> float:
    """The shortest data-record length (s, at most 60) holding a whole number of samples."""
    for record_s in (1, 2, 4, 5, 10, 20, 25, 50, 0.5, 0.25, 0.2, 0.1, 60):
        samples = fs_hz * record_s
        if abs(samples - round(samples)) < 1e-6 * max(1.0, samples) and round(samples) >= 1:
            return float(record_s)
    raise RecordingError(
        f"EDF cannot store {fs_hz:.9g} Hz (no data record of at most 60 s holds a whole number "
        "of samples); resample the recording first"
    )


def _physical_range(lo: float, hi: float) -> tuple[float, float]:
    """A physical range that EDF's 8-character fields can write and that covers [lo, hi]."""
    if hi - lo < 1e-12:
        lo, hi = lo - 1.0, hi + 1.0
    pad = 1e-3 * (hi - lo)
    lo, hi = lo - pad, hi + pad
    return _round_out(lo, down=True), _round_out(hi, down=False)


def _round_out(x: float, *, down: bool) -> float:
    """Round away from the data to the most significant digits that 8 characters can hold."""
    if x == 0:
        return 0.0
    for digits in range(6, 0, -1):
        exponent = math.floor(math.log10(abs(x))) - digits + 1
        step = 10.0**exponent
        y = (math.floor(x / step) if down else math.ceil(x / step)) * step
        y = float(f"{y:.{digits}g}")
        if len(str(y)) <= 8:
            return y
    raise RecordingError(f"EDF cannot hold the physical value {x:g} in 8 characters")


def _check_size(path: Path) -> None:
    """Refuse a file shorter than its header declares (a copy cut short), in one sentence.

    pyedflib refuses it too, but as "not EDF(+) or BDF(+) compliant (Filesize)" or "a read
    error occurred", and its C library prints "filesize 25390 != 1650*30+1280" on the process's
    standard output, into the JSON of ``tremorlab report file.edf > report.json``. A header
    this cannot parse is left to pyedflib to refuse (a longer file pyedflib reads).
    """
    try:
        size = path.stat().st_size
        with path.open("rb") as f:
            head = f.read(256)
            fields = head.decode("latin-1")  # a BDF begins with the byte 0xff
            header_bytes = int(fields[184:192])
            n_records = int(fields[236:244])
            n_signals = int(fields[252:256])
            if not 0 < n_signals <= 4096 or header_bytes != 256 * (n_signals + 1):
                return
            f.seek(256 + 216 * n_signals)  # each signal's samples per data record, 8 chars each
            counts = [f.read(8) for _ in range(n_signals)]
            complete = all(len(c) == 8 for c in counts)
            per_record = sum(int(c.decode("ascii")) for c in counts) if complete else 0
    except (OSError, UnicodeDecodeError, ValueError):
        return
    if size < header_bytes:
        raise RecordingError(
            f"{path.name} is truncated: its header alone is {human_bytes(header_bytes)} "
            f"({n_signals} signals), the file holds {human_bytes(size)}; copy it again from "
            "its source"
        )
    try:  # apart: a field this cannot read ("0,5") leaves the checks below to run
        record_s: float | None = float(fields[244:252])
    except ValueError:
        record_s = None
    if record_s is not None and not record_s > 0 and per_record > 0:  # (pyedflib: 1/0)
        raise RecordingError(
            f"{path.name} declares data records of {record_s:g} s, so its signals have no "
            "sampling rate: re-export the file (an EDF+ of annotations alone has no samples to "
            "read)"
        )
    if n_records <= 0 or per_record <= 0:  # -1: a recording in progress, its length unknown
        return
    record_bytes = per_record * (3 if head[:1] == b"\xff" else 2)  # BDF 24-bit, EDF 16-bit
    declared = header_bytes + n_records * record_bytes
    if size >= declared + record_bytes:
        # more records than the header declares, or larger ones (its samples per record
        # too low): read as the header says, half the data was dropped, or each record's
        # first part read as the whole signal, without a word
        extra = (size - declared) / record_bytes
        raise RecordingError(
            f"{path.name} is longer than its header declares: {n_records} data records of "
            f"{human_bytes(record_bytes)} ({human_bytes(declared)}), the file holds "
            f"{human_bytes(size)} ({extra:.3g} record(s) more); its header is damaged (the number "
            "of records or of samples per record): re-export the file"
        )
    if size < declared:
        whole = (size - header_bytes) // record_bytes
        raise RecordingError(
            f"{path.name} is truncated: its header declares {n_records} data records "
            f"({human_bytes(declared)}), the file holds {human_bytes(size)} "
            f"({whole} whole records); copy it again from its source"
        )
