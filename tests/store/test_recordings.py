"""Ingesting recording files: validated, hashed, moved into place with their row, or nothing."""

import hashlib
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from tests.store.samples import G, pyedflib_edf, sine_csv
from tremorlab.errors import RecordingError
from tremorlab.recordings import read_recording
from tremorlab.store import (
    InvalidInputError,
    NotFoundError,
    RecordingSource,
    Store,
    patients,
    recordings,
    sessions,
)
from tremorlab.store.models import Recording


def _staged(store: Store, name: str, data: bytes) -> Path:
    path = recordings.staging_path(store.recordings_dir, name)
    path.write_bytes(data)
    return path


def _count(db: Session) -> int:
    return int(db.scalar(select(func.count()).select_from(Recording)) or 0)


def _stored_files(store: Store) -> list[Path]:
    return [p for p in store.recordings_dir.iterdir() if p.is_file()]


def test_a_csv_becomes_a_recording_with_its_file_and_hash(db: Session, store: Store) -> None:
    data = sine_csv(time_column=False)
    patient = patients.create_patient(db, actor=None, code="PD-1")
    staged = _staged(store, "wrist.csv", data)
    rec = recordings.ingest_recording(
        db,
        recordings_dir=store.recordings_dir,
        actor=None,
        file=staged,
        original_name="wrist.csv",
        patient_id=patient.id,
        fs_hz=100.0,
    )
    assert not staged.exists()
    assert rec.sha256 == hashlib.sha256(data).hexdigest() and rec.size_bytes == len(data)
    assert (rec.format, rec.fs_hz, rec.n_samples, rec.duration_s) == ("csv", 100.0, 2000, 20.0)
    assert [c["name"] for c in rec.channels] == ["acc_x", "acc_y", "acc_z"]
    assert rec.read_options == {"fs_hz": 100.0} and rec.source == RecordingSource.upload
    path = recordings.recording_path(store.recordings_dir, rec)
    assert path.read_bytes() == data
    samples = recordings.load_samples(store.recordings_dir, rec)
    # 5 Hz sampled at 100 Hz hits the crest: 0.1 g = 0.980665 m/s² in SI, plus noise (σ 1e-4 g)
    assert np.max(samples.channel("acc_x")) == pytest.approx(0.1 * G, abs=6e-4 * G)


@pytest.mark.parametrize(
    ("name", "data", "message"),
    [
        ("bad.csv", b"time_s,acc_x[g]\n0,1\n0.01,oops\n", "bad.csv line 3 holds 'oops'"),
        (
            "nan.csv",
            b"time_s,acc_x[g]\n" + b"".join(b"%.2f,nan\n" % (i / 100) for i in range(300)),
            "NaN",
        ),
        ("empty.csv", b"", "empty"),
        ("meta.json", b"{}", "as a .zip"),
        ("noise.bin", b"\x00\x01\x02\x03" * 100, "cannot tell the format"),
    ],
)
def test_a_bad_file_leaves_no_file_and_no_row(
    db: Session, store: Store, name: str, data: bytes, message: str
) -> None:
    staged = _staged(store, name, data)
    with pytest.raises(RecordingError, match=message):
        recordings.ingest_recording(
            db, recordings_dir=store.recordings_dir, actor=None, file=staged, original_name=name
        )
    assert _count(db) == 0 and _stored_files(store) == []


def test_a_failing_commit_removes_the_moved_file(db: Session, store: Store) -> None:
    staged = _staged(store, "wrist.csv", sine_csv())

    def broken_commit() -> None:
        raise RuntimeError("disk full")

    db.commit = broken_commit  # type: ignore[method-assign]
    with pytest.raises(RuntimeError, match="disk full"):
        recordings.ingest_recording(
            db, recordings_dir=store.recordings_dir, actor=None, file=staged, original_name="w.csv"
        )
    del db.commit
    assert _count(db) == 0 and _stored_files(store) == []


def test_session_and_patient_must_agree(db: Session, store: Store) -> None:
    a = patients.create_patient(db, actor=None, code="A")
    b = patients.create_patient(db, actor=None, code="B")
    s = sessions.create_session(db, actor=None, patient_id=a.id)
    staged = _staged(store, "w.csv", sine_csv())
    # a patient that does not exist is said as such (it was "belongs to patient 1, not to 99")
    with pytest.raises(NotFoundError, match="there is no patient 99"):
        recordings.ingest_recording(
            db,
            recordings_dir=store.recordings_dir,
            actor=None,
            file=staged,
            original_name="w.csv",
            patient_id=99,
            session_id=s.id,
        )
    with pytest.raises(
        InvalidInputError, match=f"belongs to patient {a.id}, not to patient {b.id}"
    ):
        recordings.ingest_recording(
            db,
            recordings_dir=store.recordings_dir,
            actor=None,
            file=staged,
            original_name="w.csv",
            patient_id=b.id,
            session_id=s.id,
        )
    rec = recordings.ingest_recording(
        db,
        recordings_dir=store.recordings_dir,
        actor=None,
        file=staged,
        original_name="w.csv",
        session_id=s.id,
    )
    assert rec.patient_id == a.id  # a session implies its patient


def test_a_live_file_is_registered_where_it_is(db: Session, store: Store) -> None:
    (store.recordings_dir / "live").mkdir()
    path = pyedflib_edf(store.recordings_dir / "live" / "0001.edf")
    rec = recordings.ingest_recording(
        db,
        recordings_dir=store.recordings_dir,
        actor=None,
        file=path,
        original_name=path.name,
        source=RecordingSource.live,
    )
    assert rec.path == "live/0001.edf" and path.is_file() and rec.format == "edf"
    assert recordings.recording_path(store.recordings_dir, rec) == path


def test_exports_read_back_as_the_same_samples(db: Session, store: Store, tmp_path: Path) -> None:
    rec = recordings.ingest_recording(
        db,
        recordings_dir=store.recordings_dir,
        actor=None,
        file=pyedflib_edf(tmp_path / "in.edf"),
        original_name="in.edf",
    )
    original = recordings.load_samples(store.recordings_dir, rec)
    for fmt in ("csv", "edf"):
        out = recordings.export_recording(store.recordings_dir, rec, fmt, tmp_path / f"o.{fmt}")  # type: ignore[arg-type]
        back = read_recording(out)
        assert back.channel_names == original.channel_names and back.fs_hz == pytest.approx(200)
        # EDF is 16-bit over ±500 deg/s: 0.015 deg/s steps
        np.testing.assert_allclose(back.samples, original.samples, atol=np.deg2rad(0.02))
