"""Recordings: the in-memory model and the file formats (CSV, EDF+/BDF, TSDF, native .tlrec).

Samples are held in SI units; each channel keeps the unit of its source for display and export.
"""

from tremorlab.recordings.io import (
    RecordingFormat,
    detect_format,
    marks_gaps,
    read_recording,
    write_recording,
)
from tremorlab.recordings.model import Channel, FloatArray, Recording, infer_kind
from tremorlab.recordings.native import NativeWriter, read_native
from tremorlab.recordings.units import CHANNEL_KINDS, ChannelKind, known_units, lookup_unit

__all__ = [
    "CHANNEL_KINDS",
    "Channel",
    "ChannelKind",
    "FloatArray",
    "NativeWriter",
    "Recording",
    "RecordingFormat",
    "detect_format",
    "infer_kind",
    "known_units",
    "lookup_unit",
    "marks_gaps",
    "read_native",
    "read_recording",
    "write_recording",
]
