"""CSV recordings: the header convention and its reader and writer.

The convention (also in docs/formats.md)::

    # fs_hz: 5000                      optional comment lines "# key: value" become metadata;
    # start_time: 2026-01-31T10:00:00Z   fs_hz and start_time are understood
    time_s,acc_x[g],acc_y[g],gyro_z[deg/s],emg_ecr[mV]
    0.0000,0.012,-0.981,1.25,0.031
    ...

- The first non-comment line is the header; commas separate fields.
- ``time_s`` (or ``time[s]``; ``time[ms]``, ``time[us]`` in those units) as the first column is
  optional; when present it gives the rate (the mean of near-uniform intervals). Without it,
  the rate comes from ``--fs`` or ``# fs_hz``.
- Every other column is ``name[unit]``; the unit says the kind (g or m/s^2: acc; deg/s or rad/s:
  gyro; V, mV, uV: emg; deg or rad: angle; others: other).
"""

import codecs
import io
import json
import math
import re
from collections.abc import Iterator, Mapping
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from tremorlab.errors import RecordingError, excerpt
from tremorlab.recordings.model import (
    MAX_CHANNELS,
    TIME_OFFSET_KEY,
    Channel,
    Recording,
    SIOverflowError,
    utc_text,
)
from tremorlab.recordings.timebase import rate_from_times
from tremorlab.recordings.units import lookup_unit

__all__ = ["read_csv", "write_csv"]

_LINE_END = re.compile(rb"\r\n|\r|\n")
_NOT_BLANK = re.compile(rb"\S")
_COLUMN = re.compile(r"^\s*([^\[\]]*?)\s*\[([^\[\]]*)\]\s*$")
_TIME_NAMES = ("time_s", "time[s]", "t_s", "t[s]")


def _unquote(field: str) -> str:
    """``"acc_x[g]"`` -> ``acc_x[g]``: a CSV field without its surrounding double quotes."""
    if len(field) >= 2 and field[0] == field[-1] == '"':
        return field[1:-1].replace('""', '"').strip()
    return field


def _time_to_s(field: str) -> float | None:
    """The factor to s of a time column's header (``time_s``, ``time[ms]``, ``t[us]``), or None
    when ``field`` is no time column."""
    if field.replace(" ", "").lower() in _TIME_NAMES:
        return 1.0
    m = _COLUMN.match(field)
    if m is None or m.group(1).lower() not in ("time", "t", "timestamp"):
        return None
    try:
        spec = lookup_unit(m.group(2))
    except RecordingError:
        return None
    return spec.to_si if spec.si_unit == "s" else None


def _parse_header(line: str) -> tuple[float | None, list[Channel]]:
    # R's write.csv and spreadsheets quote header names ("time_s","acc_x[g]"); pandas reads the
    # quoted cells of the rows as numbers the same way
    fields = [_unquote(f.strip()) for f in line.rstrip("\r\n").split(",")]
    if not any(fields):
        raise RecordingError("the CSV header line is empty: expected columns such as acc_x[g]")
    for sep, what in ((";", "semicolons"), ("\t", "tabs")):
        if len(fields) == 1 and sep in fields[0]:  # a spreadsheet's export with another locale
            raise RecordingError(
                f"the CSV header separates its columns with {what}: expected commas (and a "
                "decimal point), such as time_s,acc_x[g]"
            )
    time_to_s = _time_to_s(fields[0])
    has_time = time_to_s is not None
    if len(fields) - int(has_time) > MAX_CHANNELS:  # before a column is read
        raise RecordingError(
            f"the CSV header has {len(fields) - int(has_time)} channel columns: a recording "
            f"holds at most {MAX_CHANNELS}"
        )
    channels: list[Channel] = []
    for pos, text in enumerate(fields[1:] if has_time else fields, start=2 if has_time else 1):
        if _time_to_s(text) is not None:  # time[ms], timestamp[...] too (read as a channel)
            raise RecordingError(
                f"column {pos} '{excerpt(text)}' is a time column: a time column may only be "
                "the first"
            )
        m = _COLUMN.match(text)
        if m is None or not m.group(1):
            raise RecordingError(
                f"column {pos} '{excerpt(text)}' is not of the form name[unit] "
                "(such as acc_x[g], gyro_z[deg/s], emg_ecr[mV])"
            )
        try:
            channels.append(Channel.parse(m.group(1), m.group(2)))
        except RecordingError as err:
            raise RecordingError(f"column {pos} '{excerpt(text)}': {err}") from None
    if not channels:
        raise RecordingError("the CSV has a time column but no data columns")
    return time_to_s, channels


def read_csv(path: Path, *, fs_hz: float | None = None) -> Recording:
    """Read a CSV recording (see the module docstring for the convention).

    Parameters
    ----------
    path : Path
    fs_hz : float, Hz, optional
        The sampling rate when the file has no time column; if it has one, the two must agree
        within 1%.

    Raises
    ------
    RecordingError
        For an empty or truncated file, a bad header, unparsable values, or bad times.
    """
    # The file is held once, as bytes: the header and comments are decoded line by line, and
    # pandas parses the rest from the bytes. (Decoded text, a universal-newline copy of it and
    # a StringIO each, as before, took about 14 times the file's size: 2 GB for 139 MiB.)
    raw = path.read_bytes()
    if _NOT_BLANK.search(raw) is None:
        raise RecordingError(f"{path.name} is empty")
    try:
        raw.decode("utf-8-sig")  # UTF-8 throughout (the text is not kept)
    except UnicodeDecodeError:
        raise RecordingError(
            f"{path.name} is not a UTF-8 text file, so not a CSV recording"
        ) from None
    nul = raw.find(b"\x00")
    if nul >= 0:  # pandas ends a field at a NUL: "1\x00999" was read as 1, without a word
        nul_line = raw.count(b"\n", 0, nul) + 1
        raise RecordingError(
            f"{path.name} holds a NUL byte on line {nul_line}: the file is damaged (a text file "
            "holds none); copy it again from its source"
        )
    metadata: dict[str, Any] = {}
    lines_before = 0
    # universal newlines: a classic Mac (Excel "CSV (Macintosh)") file ends its lines in a lone
    # "\r", which would otherwise make the whole file one header line
    offset = len(codecs.BOM_UTF8) if raw.startswith(codecs.BOM_UTF8) else 0
    header = ""
    while offset < len(raw):
        end = _LINE_END.search(raw, offset)
        line = raw[offset : end.start() if end else len(raw)].decode("utf-8")
        offset = end.end() if end else len(raw)
        lines_before += 1
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            key, sep, value = stripped.lstrip("#").partition(":")
            if not sep:
                key, sep, value = stripped.lstrip("#").partition("=")
            if sep and key.strip():
                metadata[key.strip()] = _metadata_value(value.strip())
            continue
        header = line
        break
    if not header:
        raise RecordingError(f"{path.name} has no header line: expected columns such as acc_x[g]")
    time_to_s, channels = _parse_header(header)
    has_time = time_to_s is not None
    n_cols = len(channels) + int(has_time)
    text: list[str] = []

    def body() -> str:  # the rest of the file, after the header, as text (for messages)
        if not text:
            text.append(raw[offset:].decode("utf-8"))
        return text[0]

    if _NOT_BLANK.search(raw, offset) is None:
        raise RecordingError(f"{path.name} has a header but no samples")
    if not raw.endswith((b"\n", b"\r")):
        last_line = lines_before + len(body().splitlines())
        raise RecordingError(
            f"{path.name} ends in the middle of line {last_line}: the file looks truncated"
        )
    stream = io.BytesIO(raw)
    stream.seek(offset)
    try:
        frame = pd.read_csv(
            stream,
            header=None,
            names=list(range(n_cols)),
            dtype=np.float64,
            engine="c",
            encoding="utf-8",
            comment="#",
            skip_blank_lines=True,
            on_bad_lines="error",
        )
    except (ValueError, pd.errors.ParserError) as err:
        raise RecordingError(_explain_parse_error(path.name, err, lines_before, body())) from None
    del stream
    # pandas pads a row with too few fields with NaN (one with too many is its error above);
    # the commas tell: every row has n_cols - 1 of them (a full scan only when they do not add
    # up, or when comments make the count unreliable)
    if raw.find(b"#", offset) >= 0 or raw.count(b",", offset) != (n_cols - 1) * len(frame):
        for k, fields in _data_lines(body()):
            if len(fields) < n_cols:
                raise RecordingError(
                    f"{path.name} line {lines_before + k} has {len(fields)} "
                    f"fields where the header has {n_cols}"
                )
    values = frame.to_numpy(dtype=np.float64)
    del frame
    short = np.isnan(values).all(axis=1) if values.size else np.zeros(0, bool)
    # a file that marks its gaps as nan: a row of nan is a gap (without a time column too)
    if short.any() and metadata.get(GAPS_KEY) != GAPS_VALUE:
        raise RecordingError(
            f"{path.name} has an empty row at data row {int(np.argmax(short)) + 1}"
        )
    fs_from_meta = _float_or_none(metadata.get("fs_hz"))
    if time_to_s is not None:
        rate = rate_from_times(
            values[:, 0] * time_to_s,
            row_label="line",
            row_number=lambda i: _line_of_row(body(), i, lines_before),
        )
        # the rate given with the file (tremorlab's --fs, the API's fs_hz), or its own line
        for given, what in ((fs_hz, "the sampling rate given"), (fs_from_meta, "'# fs_hz'")):
            if given is not None and not abs(given - rate) <= 0.01 * rate:  # NaN too
                raise RecordingError(
                    f"{what} says {given:g} Hz but the time column gives {rate:.6g} Hz"
                )
        first_s = float(values[0, 0] * time_to_s)
        if TIME_OFFSET_KEY in metadata:  # a TremorLab export's own line (its times from 0)
            noted = _float_or_none(metadata.pop(TIME_OFFSET_KEY))
            if noted is not None and math.isfinite(noted) and first_s == 0.0:
                metadata[TIME_OFFSET_KEY] = noted
        if first_s != 0.0:
            # TremorLab's times count from the first sample: the file's own clock is noted,
            # so a span typed in it can be told apart (Recording.slice_time says so)
            metadata[TIME_OFFSET_KEY] = first_s
        data = values[:, 1:]
    else:
        if (
            fs_hz is not None
            and fs_from_meta is not None
            and not abs(fs_hz - fs_from_meta) <= 0.01 * fs_from_meta  # NaN too
        ):
            raise RecordingError(
                f"the sampling rate given says {fs_hz:g} Hz but the file's '# fs_hz' line "
                f"says {fs_from_meta:g} Hz"
            )
        chosen = fs_hz if fs_hz is not None else fs_from_meta
        if chosen is None:
            raise RecordingError(
                f"{path.name} has no time_s column and no sampling rate: give the sampling "
                "rate (the upload's sampling-rate field, or --fs HZ on the command line) or "
                "add a '# fs_hz: ...' line"
            )
        rate = float(chosen)
        data = values
    start = _parse_start(metadata.get("start_time"))
    try:
        # the comments' keys first: the reader's own "format" is not theirs to change
        return Recording.from_display_units(
            data, rate, channels, start_time=start, metadata={**metadata, "format": "csv"}
        )
    except SIOverflowError as err:  # its data row, as a line of the file
        at_line = _line_of_row(body(), err.sample, lines_before)
        raise RecordingError(f"{path.name} line {at_line} holds {err.what}") from None


def _metadata_value(text: str) -> Any:
    """A comment line's value: a JSON list or object (as :func:`write_csv` writes a structured
    value: an EDF's annotations, a TSDF's device) as that structure, anything else as text."""
    if text[:1] in ("[", "{"):
        try:
            return json.loads(text)
        except (ValueError, RecursionError):  # not JSON, or nested past Python's stack
            pass
    return text


def _float_or_none(value: Any) -> float | None:
    if value is None:
        return None
    try:
        return float(value)
    except ValueError:
        raise RecordingError(f"'# fs_hz: {excerpt(str(value))}' is not a number of Hz") from None


def _data_lines(body: str) -> Iterator[tuple[int, list[str]]]:
    """The lines of ``body`` that hold data, as pandas reads them (a comment cut off, blank and
    comment-only lines skipped): each line's number (1-based in ``body``) and its fields."""
    for k, line in enumerate(body.splitlines(), start=1):
        data = line.split("#", 1)[0]
        if data.strip():
            yield k, data.split(",")


def _line_of_row(body: str, row: int, lines_before: int) -> int:
    """The file's line number of data row ``row`` (from 0) of ``body``."""
    for seen, (k, _) in enumerate(_data_lines(body)):
        if seen == row:
            return lines_before + k
    return lines_before + 1 + row  # not found (cannot happen for a row pandas read)


def _overflows(field: str) -> bool:
    """``field`` is a finite decimal number that float64 cannot hold (``1e400``)."""
    try:
        value = float(field)
    except ValueError:
        return False
    return math.isinf(value) and "inf" not in field.lower()


def _first_unreadable(body: str, column: int) -> tuple[int, str] | None:
    """The first data line (1-based in ``body``) whose field ``column`` overflows float64,
    with that field; else the first that is no number at all (pandas' missing-value words,
    which it reads as NaN, aside); None if neither is found."""
    other: tuple[int, str] | None = None
    for k, fields in _data_lines(body):
        field = fields[column].strip() if column < len(fields) else ""
        if not field or field in _NA_WORDS:
            continue
        if _overflows(field):
            return k, field
        if other is None:
            try:
                float(field)
            except ValueError:
                other = k, field
            else:
                if "_" in field:  # Python's float() takes 1_000, pandas does not
                    other = k, field
    return other


# what pandas.read_csv reads as NaN by default (those with a '#' are comments here)
_NA_WORDS = frozenset(
    {"-NaN", "-nan", "<NA>", "N/A", "NA", "NULL", "NaN", "None", "n/a", "nan", "null"}
)


def _parse_start(value: Any) -> datetime | None:
    if not value:
        return None
    try:
        return datetime.fromisoformat(str(value).replace("Z", "+00:00"))
    except ValueError:
        raise RecordingError(
            f"'# start_time: {excerpt(str(value))}' is not an ISO 8601 date and time"
        ) from None


def _explain_parse_error(name: str, err: Exception, lines_before: int, body: str) -> str:
    msg = str(err)
    m = re.search(r"object dtyped data in column (\d+)", msg)
    if m:  # pandas read a field as text: a number beyond float64's range, such as 1e400
        found = _first_unreadable(body, int(m.group(1)))
        if found is not None:
            k, field = found
            return f"{name} line {lines_before + k} holds '{excerpt(field)}', " + (
                "beyond the range of a 64-bit number (about ±1.8e308)"
                if _overflows(field)
                else "where a number was expected"
            )
    m = re.search(r"EOF inside string starting at row (\d+)", msg)
    if m:  # pandas counts the data rows from 0 after the header
        line = int(m.group(1)) + lines_before + 1
        return (
            f'{name} line {line} opens a double quote (") that is never closed: the rest of '
            "the file would be one text field; remove it or close it"
        )
    m = re.search(r"Expected (\d+) fields in line (\d+), saw (\d+)", msg)
    if m:
        line = int(m.group(2)) + lines_before
        return f"{name} line {line} has {m.group(3)} fields where the header has {m.group(1)}"
    m = re.search(r"could not convert string to float: '([^']*)'", msg)
    if m:
        bad = m.group(1)
        where = next(
            (
                f" line {lines_before + k}"
                for k, fields in _data_lines(body)
                if bad.strip() in (f.strip() for f in fields)
            ),
            "",
        )
        return f"{name}{where} holds '{excerpt(bad)}' where a number was expected"
    return f"{name} could not be read as CSV numbers: {excerpt(msg or repr(err), 200)}"


GAPS_KEY, GAPS_VALUE = "gaps", "nan"
"""``# gaps: nan``: the file's NaN cells mark a sensor's gaps (a TremorLab recording's, exported),
to be read as the live recording's are, not refused as errors (:func:`csv_marks_gaps`)."""
_OWN_KEYS = ("format", "fs_hz", "start_time", GAPS_KEY)  # the reader's, or written above


def csv_marks_gaps(path: Path) -> bool:
    """Whether a CSV says its NaN cells are gaps (``# gaps: nan`` among its first comment
    lines, as TremorLab's export writes it). Before, the CSV export of a live recording with a
    sensor dropout could not be read back (its NaN cells refused), though the recording it came
    from was reported over its longest stretch."""
    try:
        with path.open("rb") as f:
            head = f.read(1 << 16)
    except OSError:
        return False
    for raw in head.splitlines():
        line = raw.strip()
        if not line:
            continue
        if not line.startswith(b"#"):
            return False  # the header: no comment after it
        key, _, value = line.lstrip(b"#").partition(b":")
        if key.strip() == GAPS_KEY.encode() and value.strip() == GAPS_VALUE.encode():
            return True
    return False


_KEY = re.compile(r"^[A-Za-z0-9_.\- ]{1,64}$")


def _metadata_lines(metadata: Mapping[str, Any]) -> Iterator[tuple[str, str]]:
    """The recording's metadata as comment lines (before, a CSV export dropped it all: an EDF's
    annotations, a TSDF's study and device): text as it is on one line, anything else as one
    line of JSON, which the reader gives back as that structure."""
    for key, value in metadata.items():
        if key in _OWN_KEYS or not _KEY.match(str(key)) or value is None:
            continue
        if isinstance(value, str):
            text = " ".join(value.split())
        else:
            try:
                text = json.dumps(value, ensure_ascii=False, allow_nan=False, default=str)
            except ValueError:  # a NaN in it: left out
                continue
        if text:
            yield str(key), text


def write_csv(recording: Recording, path: Path) -> None:
    """Write a recording in the CSV convention, in each channel's file unit, with ``time_s``."""
    header = ["time_s"] + [f"{c.name}[{c.unit}]" for c in recording.channels]
    values = np.column_stack([recording.time_s(), recording.display_samples()])
    with path.open("w", encoding="utf-8", newline="\n") as out:
        out.write("# tremorlab csv v1\n")
        out.write(f"# fs_hz: {recording.fs_hz:.12g}\n")
        if recording.start_time is not None:
            out.write(f"# start_time: {utc_text(recording.start_time)}\n")
        gaps = not np.isfinite(values).all()
        if gaps:  # a live recording's sensor outage: kept as such (csv_marks_gaps)
            out.write(f"# {GAPS_KEY}: {GAPS_VALUE}\n")
        for key, value in _metadata_lines(recording.metadata):
            out.write(f"# {key}: {value}\n")
        out.write(",".join(header) + "\n")
        pd.DataFrame(values).to_csv(
            out, header=False, index=False, float_format="%.9g", na_rep="nan"
        )
