"""Recording files and their rows: ingest (validate, hash, move into place), look up, export.

A file becomes a recording in one unit of work: it is read with the foundation's readers
(:func:`tremorlab.recordings.read_recording`), refused with one sentence if it cannot be read or
holds NaN/inf samples, then moved into ``<data_dir>/recordings`` and committed with its row and
audit event. When anything fails, neither the file nor the row remains.
"""

import contextlib
import hashlib
import json
import os
import re
import shutil
import threading
import uuid
from collections.abc import Mapping
from datetime import datetime
from pathlib import Path
from typing import Any, Literal

from sqlalchemy import Select, select
from sqlalchemy.orm import Session

from tremorlab.errors import RecordingError
from tremorlab.recordings import Recording as SampleRecording
from tremorlab.recordings import detect_format, marks_gaps, read_recording, write_recording
from tremorlab.store import audit
from tremorlab.store.enums import RecordingSource
from tremorlab.store.errors import ConflictError, InvalidInputError, NotFoundError
from tremorlab.store.models import ClinicalSession, Patient, Recording, Trial, User
from tremorlab.store.pagination import Page, paginate
from tremorlab.store.records import apply_changes, fetch
from tremorlab.store.types import as_utc

__all__ = [
    "INCOMING_DIR",
    "ExportFormat",
    "clean_original_name",
    "discard_staged",
    "export_recording",
    "file_sha256",
    "get_recording",
    "ingest_recording",
    "list_recordings",
    "load_samples",
    "read_arguments",
    "recording_path",
    "staging_path",
    "sweep_interrupted_uploads",
    "update_recording",
]

_SAFE_NAME = re.compile(r"[^\w. -]+")  # letters and digits of any script (str patterns)
_STORED_NAME = re.compile(r"^[0-9a-f]{32}\.[a-z0-9]{1,12}$")  # what ingest names a moved file
INCOMING_DIR = ".incoming"
"""Sub-directory of the recordings directory where uploads are staged before validation."""
ExportFormat = Literal["csv", "edf", "bdf"]


def file_sha256(path: Path) -> str:
    """SHA-256 of a file, hex."""
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def clean_original_name(name: str, max_chars: int = 255) -> str:
    """The bare name of an uploaded file, as kept and shown: no directory part (``/`` or
    ``\\``), control characters (NUL, escape sequences, newlines) replaced by ``_``, at most
    ``max_chars`` with the suffix kept; ``""`` for a name that is nothing but a path
    (``..``, ``/``)."""
    base = Path(name.replace("\\", "/")).name
    base = "".join(c if c.isprintable() else "_" for c in base).strip()
    if base in ("", ".", ".."):
        return ""
    if len(base) > max_chars:
        suffix = Path(base).suffix[:12]
        base = base[: max_chars - len(suffix)] + suffix
    return base


def staging_path(recordings_dir: Path, original_name: str) -> Path:
    """A fresh path ``<recordings_dir>/.incoming/<random>/<name>`` for an upload.

    The name is the upload's own (made safe), so the readers dispatch on its suffix (``.csv``,
    ``.edf``, ``.bdf``, ``.zip``...) and their error sentences name the user's file. Remove it
    with :func:`discard_staged`.
    """
    stem, suffix = os.path.splitext(Path(original_name.replace("\\", "/")).name)
    if not suffix and stem.startswith("."):  # ".csv": a suffix alone
        stem, suffix = "", stem
    # the stem and the suffix each made safe: a name in another script (запись.csv) kept its
    # letters; before, ASCII alone was kept, and "_.csv" stripped to "csv" lost its suffix
    suffix = _SAFE_NAME.sub("_", suffix)[:12]
    stem = _SAFE_NAME.sub("_", stem).strip("._ ")
    # at most 120 bytes of UTF-8 in all (a file name's limit is 255 bytes, not characters:
    # 90 CJK characters made the upload's staging fail, a 500)
    room = 120 - len(suffix.encode())
    stem = stem.encode()[:room].decode("utf-8", "ignore").rstrip("._ ") or "upload"
    directory = recordings_dir / INCOMING_DIR / uuid.uuid4().hex
    directory.mkdir(parents=True)
    return directory / (stem + suffix)


def discard_staged(path: Path) -> None:
    """Remove a staged upload and its directory (a no-op once ingest moved it)."""
    path.unlink(missing_ok=True)
    if path.parent.parent.name == INCOMING_DIR:
        with contextlib.suppress(OSError):
            path.parent.rmdir()


def sweep_interrupted_uploads(db: Session, recordings_dir: Path) -> tuple[int, int]:
    """Remove what uploads cut short by a crash left behind; run once at server start.

    Two things can remain after a ``kill -9`` (or a power cut) mid-upload: a staging directory
    under ``.incoming/`` with a partial file (the upload was still arriving or being read), and
    a file already moved into ``recordings/`` under its stored name (``<32 hex>.<suffix>``)
    whose row was never committed. Both are deleted; files referenced by a row, the live
    recorder's ``live/`` directory and any other name are left alone. Assumes, as the live
    sessions' recovery does, one server process per data directory (none is mid-upload now).

    Returns
    -------
    (staged, orphans) : int, int
        Staging directories and unreferenced stored files removed.
    """
    staged = 0
    incoming = recordings_dir / INCOMING_DIR
    if incoming.is_dir():
        for entry in incoming.iterdir():
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)
            staged += 1
    orphans = 0
    if recordings_dir.is_dir():
        candidates = [
            p for p in recordings_dir.iterdir() if p.is_file() and _STORED_NAME.match(p.name)
        ]
        if candidates:
            known = set(db.scalars(select(Recording.path)).all())
            for path in candidates:
                if path.name not in known:
                    path.unlink(missing_ok=True)
                    orphans += 1
    return staged, orphans


READS_AT_ONCE = 2
"""Files read for storing at once in a process (uploads, a live session's recording): the
others wait. A reader holds its samples and a column at a time (an 87 MB EDF peaked at 494 MB;
1.2 GB before 2026-12-24), so four 200 MiB uploads at once no longer take the server's memory
with them (a review measured 3.1 GB for four of 87 MB)."""
_READS = threading.BoundedSemaphore(READS_AT_ONCE)

MAX_METADATA_DEPTH = 16
"""How deep a file's metadata is stored as structure; below that, as its JSON text. A comment
line of a CSV or a native header nesting 260 levels was stored, and every listing that showed
its row then answered 500 (the API's serialiser stops at a depth)."""


def _json_safe(value: Mapping[str, Any]) -> dict[str, Any]:
    """A file's metadata as the database keeps it: JSON values (anything else as its text),
    structures deeper than :data:`MAX_METADATA_DEPTH` as their JSON text."""

    def text(v: Any) -> str:
        try:
            return json.dumps(v, default=str, allow_nan=True)
        except (ValueError, RecursionError):  # (a reader keeps no deeper structure)
            return str(type(v).__name__)

    def bounded(v: Any, depth: int) -> Any:
        if isinstance(v, Mapping | list | tuple) and depth >= MAX_METADATA_DEPTH:
            return text(v)
        if isinstance(v, Mapping):
            return {str(k): bounded(x, depth + 1) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [bounded(x, depth + 1) for x in v]
        return v

    safe: dict[str, Any] = json.loads(
        json.dumps(bounded(dict(value), 0), default=str, allow_nan=True)
    )
    return safe


def _owners(
    db: Session, patient_id: int | None, session_id: int | None
) -> tuple[int | None, int | None]:
    """The (patient, session) of a recording, checked: a session implies its patient."""
    if patient_id is not None:  # first: a patient that does not exist is said as such
        fetch(db, Patient, patient_id, "patient")
    if session_id is not None:
        session = fetch(db, ClinicalSession, session_id, "session")
        if patient_id is not None and patient_id != session.patient_id:
            raise InvalidInputError(
                f"session {session_id} belongs to patient {session.patient_id}, "
                f"not to patient {patient_id}"
            )
        return session.patient_id, session_id
    return patient_id, None


def ingest_recording(
    db: Session,
    *,
    recordings_dir: Path,
    actor: User | None,
    file: Path,
    original_name: str,
    source: RecordingSource = RecordingSource.upload,
    patient_id: int | None = None,
    session_id: int | None = None,
    fs_hz: float | None = None,
    max_bytes: int | None = None,
    sha256: str | None = None,
    notes: str | None = None,
) -> Recording:
    """Validate ``file`` and store it as a recording.

    A file outside ``recordings_dir`` (an upload staged by the API) is moved into it; a file
    already inside (the live recorder's) is registered where it is. On any failure a moved file
    is removed again and nothing is committed; the caller removes its own staged file.

    Parameters
    ----------
    fs_hz : float, Hz, optional
        Sampling rate for CSV files without a time column.
    sha256 : str, optional
        The file's SHA-256 when the caller hashed it while receiving it.

    Raises
    ------
    RecordingError
        The file cannot be read as a recording, or holds infinite samples (or NaN ones,
        outside TremorLab's own format, where they mark a gap).
    NotFoundError, InvalidInputError
        No such patient or session, or a session of another patient.
    """
    patient_id, session_id = _owners(db, patient_id, session_id)
    if Path(original_name).name.lower().endswith(".json"):
        raise RecordingError(
            "upload a TSDF recording as a .zip of its files (the *_meta.json and its .bin "
            "files), not the metadata file alone"
        )
    with _READS:  # a reader holds several times the file's size while it works
        samples = read_recording(file, fs_hz=fs_hz, max_bytes=max_bytes)
    fmt = detect_format(file)
    # TremorLab's own format marks a gap (a sensor unplugged mid-session) with NaN samples:
    # kept, and the reports cover the longest stretch without one; elsewhere NaN is refused
    samples.check_finite(missing_ok=marks_gaps(file))
    try:
        relative: Path | None = file.resolve().relative_to(recordings_dir.resolve())
    except ValueError:
        relative = None
    inside = relative is not None and relative.parts[0] != INCOMING_DIR
    if relative is not None and inside:
        final, stored_as = file, relative.as_posix()
    else:
        final = recordings_dir / f"{uuid.uuid4().hex}{file.suffix.lower()}"
        stored_as = final.name
    recording = Recording(
        patient_id=patient_id,
        session_id=session_id,
        source=RecordingSource(source),
        format=fmt,
        original_name=clean_original_name(original_name) or final.name,
        path=stored_as,
        size_bytes=file.stat().st_size,
        sha256=sha256 or file_sha256(file),
        fs_hz=samples.fs_hz,
        n_samples=samples.n_samples,
        duration_s=samples.duration_s,
        channels=[c.to_dict() for c in samples.channels],
        start_time=as_utc(samples.start_time) if samples.start_time else None,
        read_options={"fs_hz": fs_hz} if fs_hz is not None and fmt == "csv" else {},
        file_metadata=_json_safe(samples.metadata),
        notes=notes,
        created_by_id=actor.id if actor is not None else None,
    )
    moved = False
    try:
        db.add(recording)
        db.flush()
        audit.record(
            db,
            actor=actor,
            action="create",
            entity="recording",
            entity_id=recording.id,
            detail={
                "name": recording.original_name,
                "sha256": recording.sha256,
                "size_bytes": recording.size_bytes,
                "source": recording.source,
                "patient_id": patient_id,
                "session_id": session_id,
            },
        )
        if not inside:
            os.replace(file, final)
            moved = True
        db.commit()
    except BaseException:
        db.rollback()
        if moved:
            final.unlink(missing_ok=True)
        raise
    return recording


def get_recording(db: Session, recording_id: int) -> Recording:
    return fetch(db, Recording, recording_id, "recording")


def list_recordings(
    db: Session,
    *,
    limit: int,
    offset: int,
    patient_id: int | None = None,
    session_id: int | None = None,
    source: RecordingSource | None = None,
    fmt: str | None = None,
    sha256: str | None = None,
    since: datetime | None = None,
    until: datetime | None = None,
) -> Page[Recording]:
    """Recordings, newest first, filtered (``since``/``until`` on the time they were stored)."""
    query: Select[Recording] = select(Recording)
    if patient_id is not None:
        query = query.where(Recording.patient_id == patient_id)
    if session_id is not None:
        query = query.where(Recording.session_id == session_id)
    if source is not None:
        query = query.where(Recording.source == source)
    if fmt is not None:
        query = query.where(Recording.format == fmt)
    if sha256 is not None:
        query = query.where(Recording.sha256 == sha256.lower())
    if since is not None:
        query = query.where(Recording.created_at >= as_utc(since))
    if until is not None:
        query = query.where(Recording.created_at < as_utc(until))
    query = query.order_by(Recording.created_at.desc(), Recording.id.desc())
    return paginate(db, query, limit=limit, offset=offset)


def update_recording(
    db: Session, *, actor: User | None, recording: Recording, changes: Mapping[str, Any]
) -> Recording:
    """Assign a recording to a patient or session, or change its notes (audited)."""
    changes = dict(changes)
    if "patient_id" in changes or "session_id" in changes:
        patient_id, session_id = _owners(
            db,
            changes.get("patient_id", recording.patient_id),
            changes.get("session_id", recording.session_id),
        )
        changes["patient_id"], changes["session_id"] = patient_id, session_id
        # (with no session given: every trial of it; "!= None" is IS NOT NULL)
        others = db.scalars(
            select(Trial)
            .where(Trial.recording_id == recording.id, Trial.session_id != session_id)
            .order_by(Trial.id)
        ).all()
        if others:  # they would hold another session's (or patient's) recording
            raise ConflictError(
                f"recording {recording.id} holds {len(others)} trial(s) of session "
                f"{others[0].session_id} (trial {', '.join(str(t.id) for t in others[:5])}): "
                "delete them, or give them another recording, before it moves"
            )
    apply_changes(
        db,
        recording,
        changes,
        allowed=("patient_id", "session_id", "notes"),
        actor=actor,
        entity="recording",
    )
    db.commit()
    return recording


def recording_path(recordings_dir: Path, recording: Recording) -> Path:
    """The file of ``recording``.

    Raises
    ------
    NotFoundError
        The file is missing from the data directory.
    """
    path = recordings_dir / recording.path
    if not path.is_file():
        raise NotFoundError(
            f"the file of recording {recording.id} ({recording.path}) is missing from "
            f"{recordings_dir}"
        )
    return path


def read_arguments(recordings_dir: Path, recording: Recording) -> tuple[Path, float | None]:
    """How ``recording`` is read again: its file and the sampling rate given at upload (a CSV
    without a time column), for :func:`tremorlab.recordings.read_recording` here or in a
    worker process.

    Raises
    ------
    NotFoundError
        The file is missing from the data directory.
    """
    fs_hz = recording.read_options.get("fs_hz")
    return recording_path(recordings_dir, recording), float(fs_hz) if fs_hz else None


def load_samples(recordings_dir: Path, recording: Recording) -> SampleRecording:
    """The samples of ``recording``, read again from its file."""
    path, fs_hz = read_arguments(recordings_dir, recording)
    return read_recording(path, fs_hz=fs_hz)


def export_recording(
    recordings_dir: Path, recording: Recording, fmt: ExportFormat, dest: Path
) -> Path:
    """Write ``recording`` as CSV, EDF+ or BDF+ to ``dest`` (a path with the right suffix)."""
    samples = load_samples(recordings_dir, recording)
    return write_recording(samples, dest, fmt=fmt)
