"""``tremorlab backup`` and ``tremorlab restore``: round trips on SQLite and PostgreSQL, a backup
taken while another connection writes, and damage (a missing file, a flipped byte, a target
that is not empty, an output directory that is not empty).

The installations are filled through the API the dashboard uses (uploads, a report and its
HTML rendering), and the restored one is served again by the real app.
"""

import errno
import json
import os
import secrets
import shutil
import sqlite3
import stat
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import pytest
from psycopg.conninfo import conninfo_to_dict
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

import tremorlab.store.backup.postgres as postgres_mod
import tremorlab.store.backup.restore as restore_mod
import tremorlab.store.backup.take as take_mod
from tests.server import Server, free_port
from tests.store.dbfixtures import (  # noqa: F401  (fixtures)
    POSTGRES_ENV,
    _cheap_password_hashing,
    _with_search_path,
    postgres_url,
)
from tests.store.samples import paradigma_zip, pyedflib_edf, sine_csv
from tremorlab.api.app import create_app
from tremorlab.cli import main
from tremorlab.config import Settings, get_settings
from tremorlab.store import Role, credentials, open_store, patients, users
from tremorlab.store.backup import take_backup, verify_backup
from tremorlab.store.backup.catalogue import TABLES
from tremorlab.store.errors import BackupError
from tremorlab.store.migrate import current_revision, head_revision, upgrade

with warnings.catch_warnings():  # starlette asks for httpx2, which is not a dependency
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

API = "/api/v1"
SECRET = "test-secret-" + "x" * 32


def _settings(data_dir: Path, url: str | None = None) -> Settings:
    return Settings(
        data_dir=data_dir,
        database_url=url,
        session_secret=SECRET,  # type: ignore[arg-type]
        viser_enabled=False,
        report_isolation="thread",
        live_isolation="thread",
    )


@dataclass
class Ran:
    rc: int
    out: str
    err: str

    @property
    def err_lines(self) -> list[str]:
        return self.err.splitlines()


@pytest.fixture
def cli(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> Iterator[Any]:
    """``cli(data_dir, *argv, url=None)``: ``tremorlab ARGV`` in this process, on that
    installation."""

    def run(data_dir: Path, *argv: str, url: str | None = None) -> Ran:
        monkeypatch.setenv("TREMORLAB_DATA_DIR", str(data_dir))
        if url is None:
            monkeypatch.delenv("TREMORLAB_DATABASE_URL", raising=False)
        else:
            monkeypatch.setenv("TREMORLAB_DATABASE_URL", url)
        get_settings.cache_clear()
        capsys.readouterr()
        try:
            rc = main(list(argv))
        finally:
            get_settings.cache_clear()
        captured = capsys.readouterr()
        return Ran(rc, captured.out, captured.err)

    yield run
    get_settings.cache_clear()


@dataclass
class Installation:
    data_dir: Path
    url: str | None
    token: str
    uploads: dict[int, bytes] = field(default_factory=dict)  # recording id -> bytes sent
    report_id: int = 0

    @property
    def headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"}


def _populate(data_dir: Path, scratch: Path, url: str | None = None) -> Installation:
    """Patients, a session with a trial, three uploads (CSV, EDF+, TSDF), a report rendered as
    HTML, all through the API; and a live session's recording still being written."""
    settings = _settings(data_dir, url)
    with open_store(settings) as store:
        with store.session() as db:
            user = users.create_user(
                db, actor=None, username="ann", password="a long password", role=Role.clinician
            )
            _, token = credentials.create_api_token(db, actor=None, user=user, label="tests")
        inst = Installation(data_dir, url, token)
        h = inst.headers
        with TestClient(create_app(settings, store=store)) as client:
            p1 = client.post(f"{API}/patients", json={"code": "P-001"}, headers=h).json()
            p2 = client.post(f"{API}/patients", json={"code": "P-002"}, headers=h).json()
            s = client.post(f"{API}/sessions", json={"patient_id": p1["id"]}, headers=h).json()
            edf = pyedflib_edf(scratch / "g.edf").read_bytes()
            for name, data, form in (
                ("wrist.csv", sine_csv(freq_hz=5.0), {"session_id": s["id"]}),
                ("g.edf", edf, {"patient_id": p2["id"]}),
                ("imu.zip", paradigma_zip(), {"patient_id": p1["id"]}),
            ):
                r = client.post(
                    f"{API}/recordings",
                    files={"file": (name, data, "application/octet-stream")},
                    data={k: str(v) for k, v in form.items()},
                    headers=h,
                )
                assert r.status_code == 201, r.text
                inst.uploads[r.json()["id"]] = data
            first = min(inst.uploads)
            r = client.post(
                f"{API}/trials",
                json={"session_id": s["id"], "task": "rest", "recording_id": first},
                headers=h,
            )
            assert r.status_code == 201, r.text
            r = client.post(f"{API}/recordings/{first}/reports", json={}, headers=h)
            assert r.status_code == 201, r.text
            inst.report_id = r.json()["id"]
            r = client.get(f"{API}/reports/{inst.report_id}.html", headers=h)
            assert r.status_code == 200, r.text
    live = data_dir / "recordings" / "live"
    live.mkdir(parents=True, exist_ok=True)
    (live / "99.tlrec").write_bytes(b"a live session's recording, still being written")
    return inst


def _rows(engine_url: str) -> dict[str, list[tuple[Any, ...]]]:
    """Every row of every TremorLab table, in id order."""
    engine = create_engine(engine_url)
    try:
        with engine.connect() as conn:
            return {
                t: [tuple(r) for r in conn.execute(text(f'SELECT * FROM "{t}" ORDER BY id'))]
                for t in TABLES
            }
    finally:
        engine.dispose()


def _files(data_dir: Path) -> dict[str, bytes]:
    """The recordings' and reports' files of an installation (not the live one)."""
    out = {}
    for area in ("recordings", "reports"):
        for p in sorted((data_dir / area).rglob("*")):
            rel = p.relative_to(data_dir).as_posix()
            if p.is_file() and not rel.startswith("recordings/live/"):
                out[rel] = p.read_bytes()
    return out


def _serves_its_recordings(inst: Installation, target: Path, url: str | None) -> None:
    """The real app, started on the restored installation (its lifespan opens the store and
    migrates it), serves every recording's file as it was uploaded."""
    with TestClient(create_app(_settings(target, url))) as client:
        for rid, data in inst.uploads.items():
            r = client.get(f"{API}/recordings/{rid}/file", headers=inst.headers)
            assert r.status_code == 200, r.text
            assert r.content == data
        r = client.get(f"{API}/reports/{inst.report_id}.html", headers=inst.headers)
        assert r.status_code == 200 and "<html" in r.text.lower()


def _round_trip(
    cli: Any, tmp_path: Path, inst: Installation, target: Path, target_url: str | None
) -> dict[str, Any]:
    out = tmp_path / "backup"
    ran = cli(inst.data_dir, "backup", str(out), url=inst.url)
    assert ran.rc == 0, ran.err
    assert ran.out.startswith("backed up 4 file(s) (")  # 3 recordings and the report's HTML
    assert "skipped 1 file(s) of live sessions still being written" in ran.out
    assert ran.out.count("\n") == 1
    manifest: dict[str, Any] = json.loads((out / "manifest.json").read_text())
    assert manifest["created_at"].endswith("Z")
    assert manifest["database"]["alembic_revision"] == head_revision()
    assert manifest["skipped"] == {"live": 1, "unreferenced": 0}
    assert manifest["row_counts"]["recordings"] == 3
    assert manifest["row_counts"]["patients"] == 2
    assert manifest["problems"] == []
    assert not (out / "recordings" / "live").exists()

    ran = cli(inst.data_dir, "backup", "--verify", str(out), url=inst.url)
    assert (ran.rc, ran.err) == (0, ""), ran.err
    assert ran.out.startswith(f"the backup in {out} is whole: 4 file(s)")

    ran = cli(target, "restore", str(out), url=target_url)
    assert (ran.rc, ran.err) == (0, ""), ran.err
    assert ran.out.startswith("restored 4 file(s)")
    assert _files(target) == _files(inst.data_dir)
    return manifest


def test_sqlite_round_trip(cli: Any, tmp_path: Path) -> None:
    inst = _populate(tmp_path / "site", tmp_path)
    target = tmp_path / "restored"
    manifest = _round_trip(cli, tmp_path, inst, target, None)
    assert manifest["database"]["kind"] == "sqlite"
    source_url = _settings(inst.data_dir).resolved_database_url
    restored_url = _settings(target).resolved_database_url
    assert _rows(restored_url) == _rows(source_url)
    assert {t: len(rows) for t, rows in _rows(restored_url).items()} == manifest["row_counts"]
    _serves_its_recordings(inst, target, None)


def test_a_backup_while_another_connection_writes_is_consistent(tmp_path: Path) -> None:
    settings = _settings(tmp_path / "site")
    stop = threading.Event()
    written = [0]
    failures: list[BaseException] = []
    with open_store(settings) as store:

        def writer() -> None:  # one patient per transaction, with its audit event
            try:
                with store.session() as db:
                    while not stop.is_set():
                        patients.create_patient(db, actor=None, code=f"W-{written[0]:06d}")
                        written[0] += 1
            except BaseException as err:  # reported by the test
                failures.append(err)

        thread = threading.Thread(target=writer)
        thread.start()
        try:
            while written[0] < 50 and thread.is_alive():
                time.sleep(0.01)
            before = written[0]

            class WaitForWrites:  # after the snapshot, the writer commits more before the end
                def start(self, label: str, total_bytes: int) -> None:
                    if label == "copying files":
                        target = written[0] + 20
                        while written[0] < target and thread.is_alive():
                            time.sleep(0.005)

                def advance(self, n_bytes: int) -> None:
                    pass

                def finish(self) -> None:
                    pass

            manifest = take_backup(store, tmp_path / "backup", progress=WaitForWrites())
            during = written[0]
        finally:
            stop.set()
            thread.join(timeout=60)
    assert not failures, failures
    assert during >= before + 20  # the writer went on while the backup ran
    snapshot = sqlite3.connect(tmp_path / "backup" / "tremorlab.db")
    try:
        assert snapshot.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
        counts = {t: snapshot.execute(f'SELECT count(*) FROM "{t}"').fetchone()[0] for t in TABLES}
        audited = snapshot.execute(
            "SELECT count(*) FROM audit_events WHERE entity = 'patient' AND action = 'create'"
        ).fetchone()[0]
    finally:
        snapshot.close()
    assert counts == manifest.row_counts
    assert before <= counts["patients"] < during  # a snapshot of a moment inside the backup
    assert audited == counts["patients"]  # each transaction wholly in, or wholly out
    assert verify_backup(tmp_path / "backup").ok


def test_a_backup_beside_a_running_server(cli: Any, tmp_path: Path) -> None:
    # the server holds its data directory and database file; the backup needs neither lock,
    # and a restore into the server's installation is refused before anything else
    inst = _populate(tmp_path / "site", tmp_path)
    with Server(inst.data_dir, env={"TREMORLAB_VISER_ENABLED": "false"}) as server:
        r = httpx.get(f"{server.base}{API}/recordings", headers=inst.headers)
        assert r.status_code == 200 and r.json()["total"] == 3
        ran = cli(inst.data_dir, "backup", str(tmp_path / "backup"))
        assert ran.rc == 0, ran.err
        assert verify_backup(tmp_path / "backup").ok
        ran = cli(inst.data_dir, "restore", str(tmp_path / "backup"))
        assert server.proc is not None
        assert (ran.rc, ran.err_lines) == (
            2,
            [
                f"tremorlab: another TremorLab server (pid {server.proc.pid}) is running on the "
                f"data directory {inst.data_dir}: stop it first, or give this one a "
                "TREMORLAB_DATA_DIR of its own"
            ],
        )
        assert httpx.get(f"{server.base}/health").status_code == 200


def test_a_missing_recording_file_is_reported_and_listed(cli: Any, tmp_path: Path) -> None:
    inst = _populate(tmp_path / "site", tmp_path)
    gone_id = max(inst.uploads)
    conn = sqlite3.connect(inst.data_dir / "tremorlab.db")
    (gone,) = conn.execute("SELECT path FROM recordings WHERE id = ?", (gone_id,)).fetchone()
    conn.close()
    (inst.data_dir / "recordings" / gone).unlink()
    out = tmp_path / "backup"
    ran = cli(inst.data_dir, "backup", str(out))
    assert ran.rc == 1
    assert ran.err_lines == [
        f"tremorlab: recordings/{gone} (recording {gone_id}) is missing from "
        f"{inst.data_dir / 'recordings'}"
    ]
    assert "1 problem(s), listed in manifest.json" in ran.out
    manifest = json.loads((out / "manifest.json").read_text())
    assert [(p["path"], p["kind"]) for p in manifest["problems"]] == [
        (f"recordings/{gone}", "missing")
    ]
    assert f"recordings/{gone}" not in {f["path"] for f in manifest["files"]}

    ran = cli(inst.data_dir, "backup", "--verify", str(out))
    assert ran.rc == 1
    assert ran.err_lines[0].endswith("(found when the backup was taken)")
    assert len(ran.err_lines) == 2  # the problem, once, and the count

    target = tmp_path / "restored"
    ran = cli(target, "restore", str(out))
    assert ran.rc == 2
    assert "give --accept-listed-problems" in ran.err_lines[-1]
    assert not (target / "tremorlab.db").exists()
    ran = cli(target, "restore", "--accept-listed-problems", str(out))
    assert ran.rc == 0, ran.err
    assert not (target / "recordings" / gone).exists()
    assert len(list((target / "recordings").iterdir())) == 2


def test_a_flipped_byte_fails_verify_and_restore(cli: Any, tmp_path: Path) -> None:
    inst = _populate(tmp_path / "site", tmp_path)
    out = tmp_path / "backup"
    assert cli(inst.data_dir, "backup", str(out)).rc == 0
    manifest = json.loads((out / "manifest.json").read_text())
    victim = next(f["path"] for f in manifest["files"] if f["path"].endswith(".edf"))
    data = bytearray((out / victim).read_bytes())
    data[len(data) // 2] ^= 0x01
    (out / victim).write_bytes(bytes(data))

    ran = cli(inst.data_dir, "backup", "--verify", str(out))
    assert ran.rc == 1
    assert len(ran.err_lines) == 2, ran.err
    assert ran.err_lines[0].startswith(f"tremorlab: {victim} (recording ")
    assert "has changed since the backup was taken (SHA-256 " in ran.err_lines[0]

    target = tmp_path / "restored"
    ran = cli(target, "restore", str(out))
    assert ran.rc == 2
    assert ran.err_lines[0].startswith(f"tremorlab: {victim} (recording ")
    assert ran.err_lines[-1] == (
        f"tremorlab: the backup in {out} is damaged (1 problem(s), above): nothing was restored"
    )
    # a data directory the restore made is gone again (before: its lock files and empty
    # directories stayed, and were found by the next attempt)
    assert not target.exists()
    # one that existed keeps what it held
    target.mkdir()
    (target / "keep.txt").write_text("mine")
    assert cli(target, "restore", str(out)).rc == 2
    assert (target / "keep.txt").read_text() == "mine"
    assert not (target / "tremorlab.db").exists()


def test_a_damaged_snapshot_fails_verify(cli: Any, tmp_path: Path) -> None:
    inst = _populate(tmp_path / "site", tmp_path)
    out = tmp_path / "backup"
    assert cli(inst.data_dir, "backup", str(out)).rc == 0
    with (out / "tremorlab.db").open("r+b") as f:  # page 2 onwards: the tables' b-trees
        f.seek(4096 + 100)
        f.write(b"\xff" * 64)
    ran = cli(inst.data_dir, "backup", "--verify", str(out))
    assert ran.rc == 1
    assert ran.err_lines[0].startswith(
        "tremorlab: the database snapshot tremorlab.db has changed since the backup was taken"
    )


def test_restore_refuses_an_installation_that_is_not_empty(cli: Any, tmp_path: Path) -> None:
    inst = _populate(tmp_path / "site", tmp_path)
    out = tmp_path / "backup"
    assert cli(inst.data_dir, "backup", str(out)).rc == 0
    other = tmp_path / "other"
    with open_store(_settings(other)) as store, store.session() as db:
        patients.create_patient(db, actor=None, code="KEEP-1")
    (other / "recordings" / "kept.csv").write_bytes(b"x")
    before = {p: p.read_bytes() for p in other.rglob("*") if p.is_file()}
    ran = cli(other, "restore", str(out))
    assert ran.rc == 2
    assert len(ran.err_lines) == 1
    assert ran.err_lines[0].startswith(
        f"tremorlab: the installation is not empty: the database {other / 'tremorlab.db'} has "
    )
    assert "(1 patients, 0 recordings)" in ran.err_lines[0]
    assert f"{other / 'recordings'} holds 1 file(s)" in ran.err_lines[0]
    after = {p: p.read_bytes() for p in other.rglob("*") if p.is_file()}
    assert {p: b for p, b in after.items() if "lock" not in p.name} == {
        p: b for p, b in before.items() if "lock" not in p.name
    }


def test_backup_refuses_an_output_directory_that_is_not_empty(cli: Any, tmp_path: Path) -> None:
    inst = _populate(tmp_path / "site", tmp_path)
    out = tmp_path / "backup"
    out.mkdir()
    (out / "older-backup.txt").write_text("keep me")
    ran = cli(inst.data_dir, "backup", str(out))
    assert ran.rc == 2
    assert ran.err_lines == [
        f"tremorlab: {out} is not empty (it holds 1 entries: older-backup.txt): a backup goes "
        "into a new or empty directory, never over another"
    ]
    assert [p.name for p in out.iterdir()] == ["older-backup.txt"]
    assert (out / "older-backup.txt").read_text() == "keep me"


def test_a_backup_of_an_older_schema_is_migrated_at_the_next_start(
    cli: Any, tmp_path: Path
) -> None:
    settings = _settings(tmp_path / "site")
    with open_store(settings, migrate=False) as store:
        upgrade(store.engine, "0002")
        with store.engine.begin() as conn:
            conn.execute(
                text(
                    "INSERT INTO patients (code, sex, dominant_hand, created_at, updated_at) "
                    "VALUES ('OLD-1', 'unknown', 'unknown', '2026-01-01', '2026-01-01')"
                )
            )
    out = tmp_path / "backup"
    assert cli(settings.data_dir, "backup", str(out)).rc == 0
    target = tmp_path / "restored"
    ran = cli(target, "restore", str(out))
    assert ran.rc == 0, ran.err
    assert f"the server migrates the schema to {head_revision()} when it next starts" in ran.out
    with open_store(_settings(target)) as store:  # as tremorlab serve opens it
        assert current_revision(store.engine) == head_revision()
        with store.session() as db:
            assert patients.get_patient(db, 1).code == "OLD-1"


def test_a_manifest_naming_a_path_outside_the_backup_is_refused(cli: Any, tmp_path: Path) -> None:
    # a doctored manifest must not make restore write outside the data directory
    inst = _populate(tmp_path / "site", tmp_path)
    out = tmp_path / "backup"
    assert cli(inst.data_dir, "backup", str(out)).rc == 0
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["files"][0]["path"] = "recordings/../../escaped.csv"
    (out / "manifest.json").write_text(json.dumps(manifest))
    target = tmp_path / "restored"
    ran = cli(target, "restore", str(out))
    assert ran.rc == 2
    assert ran.err_lines == [
        f"tremorlab: {out / 'manifest.json'} is not a TremorLab backup manifest: the file path "
        "'recordings/../../escaped.csv' is not a path inside recordings/ or reports/"
    ]
    assert not (tmp_path / "escaped.csv").exists()
    assert not (target / "tremorlab.db").exists()


def test_restore_refuses_a_directory_that_is_no_backup(cli: Any, tmp_path: Path) -> None:
    ran = cli(tmp_path / "target", "restore", str(tmp_path))
    assert ran.rc == 2
    assert ran.err_lines == [
        f"tremorlab: {tmp_path} holds no manifest.json: it is not a TremorLab backup, or one "
        "cut short before it was finished"
    ]
    assert not (tmp_path / "target").exists()  # refused before the installation is touched


# --- PostgreSQL -------------------------------------------------------------------------------
def _admin_url() -> str:
    url = postgres_url()
    if url is None:
        pytest.skip(f"{POSTGRES_ENV} is not set: PostgreSQL tests skipped")
    return url


@pytest.fixture
def schema() -> Iterator[str]:
    """A schema of its own in the test database, for one installation (dropped afterwards);
    its name (the URL: :func:`_schema_url`)."""
    url = _admin_url()
    name = f"tl_backup_{secrets.token_hex(4)}"
    admin = create_engine(url, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE SCHEMA "{name}"'))
    try:
        yield name
    finally:
        with admin.connect() as conn:
            conn.execute(text(f'DROP SCHEMA "{name}" CASCADE'))
        admin.dispose()


def _schema_url(schema: str) -> str:
    return _with_search_path(_admin_url(), schema)


@pytest.fixture
def scratch_database() -> Iterator[str]:
    """A new, empty PostgreSQL database (dropped afterwards); its URL."""
    url = _admin_url()
    name = f"tl_restore_{secrets.token_hex(4)}"
    admin = create_engine(url, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    base = url.rsplit("/", 1)[0]
    try:
        yield f"{base}/{name}"
    finally:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE "{name}" WITH (FORCE)'))
        admin.dispose()


def test_postgres_round_trip(cli: Any, tmp_path: Path, schema: str, scratch_database: str) -> None:
    # the installation on a schema of its own (as the tests' servers are), restored into a
    # new database under the same schema name
    source_url = _schema_url(schema)
    inst = _populate(tmp_path / "site", tmp_path, source_url)
    admin = create_engine(scratch_database)
    with admin.begin() as conn:
        conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    admin.dispose()
    target_url = _with_search_path(scratch_database, schema)
    target = tmp_path / "restored"
    manifest = _round_trip(cli, tmp_path, inst, target, target_url)
    assert manifest["database"]["kind"] == "postgresql"
    assert manifest["database"]["schema"] == schema
    assert _rows(target_url) == _rows(source_url)
    assert {t: len(rows) for t, rows in _rows(target_url).items()} == manifest["row_counts"]
    _serves_its_recordings(inst, target, target_url)
    with open_store(_settings(target, target_url)) as store, store.session() as db:
        # the sequences came too: a new row takes the next id
        made = patients.create_patient(db, actor=None, code="P-NEW")
        assert made.id == manifest["row_counts"]["patients"] + 1

    # a second restore into it is refused, naming what is there
    ran = cli(tmp_path / "again", "restore", str(tmp_path / "backup"), url=target_url)
    assert ran.rc == 2
    assert len(ran.err_lines) == 1
    assert ran.err_lines[0].startswith("tremorlab: the installation is not empty: the database")
    assert " table(s), " in ran.err_lines[0] and f" in schema {schema};" in ran.err_lines[0]


def test_postgres_without_pg_dump_is_one_sentence(
    cli: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, schema: str
) -> None:
    url = _schema_url(schema)
    with open_store(_settings(tmp_path / "site", url)):
        pass  # migrated: a TremorLab database
    monkeypatch.setenv("PATH", str(tmp_path / "no-tools"))
    out = tmp_path / "backup"
    ran = cli(tmp_path / "site", "backup", str(out), url=url)
    assert ran.rc == 2
    assert ran.err_lines == [
        "tremorlab: pg_dump is not installed: install PostgreSQL's client programs of the "
        "server's major version or newer (Debian and Ubuntu: apt-get install "
        "postgresql-client), to back up or restore a PostgreSQL database"
    ]
    assert not out.exists()  # nothing left behind


# --- review: nothing written to the target during a restore is lost --------------------------
def _tremorlab(data_dir: Path, *argv: str, stdin: str = "") -> subprocess.CompletedProcess[str]:
    """``tremorlab ARGV`` in a process of its own, on ``data_dir`` (SQLite there)."""
    env = {k: v for k, v in os.environ.items() if k != "TREMORLAB_DATABASE_URL"}
    env.update(
        TREMORLAB_DATA_DIR=str(data_dir),
        TREMORLAB_SESSION_SECRET=SECRET,
        TREMORLAB_VISER_ENABLED="false",
    )
    return subprocess.run(
        [sys.executable, "-m", "tremorlab", *argv],
        input=stdin,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_a_command_on_the_target_during_a_restore_is_refused(
    cli: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the verify of a large backup takes minutes; meanwhile an operator creates a user on the
    # target and starts a server there: before, the user was created (users create takes no
    # lock) and then lost when the restore moved the snapshot in
    inst = _populate(tmp_path / "site", tmp_path)
    assert cli(inst.data_dir, "backup", str(tmp_path / "bk")).rc == 0
    target = tmp_path / "target"
    real_verify = restore_mod.verify_backup
    during: list[subprocess.CompletedProcess[str]] = []

    def verify_while_someone_writes(directory: Path, **kw: Any) -> Any:
        during.append(
            _tremorlab(
                target, "users", "create", "bob", "--role", "admin", "--password-stdin",
                stdin="a long password\n",
            )
        )  # fmt: skip
        during.append(_tremorlab(target, "serve", "--port", str(free_port())))
        return real_verify(directory, **kw)

    monkeypatch.setattr(restore_mod, "verify_backup", verify_while_someone_writes)
    ran = cli(target, "restore", str(tmp_path / "bk"))
    assert (ran.rc, ran.err) == (0, ""), ran.err
    refused = (
        f"tremorlab: a restore is running into {target} (pid {os.getpid()}): wait for it to end"
    )
    assert [(d.returncode, d.stderr.strip()) for d in during] == [(2, refused), (2, refused)]
    conn = sqlite3.connect(target / "tremorlab.db")
    try:
        assert ("bob",) not in conn.execute("SELECT username FROM users").fetchall()
    finally:
        conn.close()
    # and once the restore has ended, the same command works
    done = _tremorlab(
        target, "users", "create", "bob", "--role", "admin", "--password-stdin",
        stdin="a long password\n",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr


def test_a_restore_beside_an_open_store_of_the_target_is_refused(cli: Any, tmp_path: Path) -> None:
    # a command that opened the target before the restore (tremorlab users, a backup) holds it
    inst = _populate(tmp_path / "site", tmp_path)
    assert cli(inst.data_dir, "backup", str(tmp_path / "bk")).rc == 0
    target = tmp_path / "target"
    with open_store(_settings(target), migrate=False):  # as a command about to write
        ran = cli(target, "restore", str(tmp_path / "bk"))
    assert (ran.rc, ran.err_lines) == (
        2,
        [
            f"tremorlab: TremorLab is in use on the data directory {target} (a backup of it, or "
            "a command such as tremorlab users): wait for it to end, then restore"
        ],
    )
    assert not (target / "tremorlab.db").exists()
    assert cli(target, "restore", str(tmp_path / "bk")).rc == 0


def _create_user(data_dir: Path, db_file: Path, username: str) -> None:
    """A user created in ``db_file`` by a store of another data directory (migrated first)."""
    with open_store(_settings(data_dir, f"sqlite:///{db_file}")) as store, store.session() as db:
        users.create_user(
            db, actor=None, username=username, password="a long password", role=Role.admin
        )


def _usernames(db_file: Path) -> list[str]:
    conn = sqlite3.connect(db_file)
    try:
        return [r[0] for r in conn.execute("SELECT username FROM users ORDER BY id")]
    finally:
        conn.close()


def test_a_database_written_to_while_the_backup_is_verified_is_kept(
    cli: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the database file named by TREMORLAB_DATABASE_URL, shared with another data directory,
    # whose store the target's lock does not see
    inst = _populate(tmp_path / "site", tmp_path)
    assert cli(inst.data_dir, "backup", str(tmp_path / "bk")).rc == 0
    target, db_file = tmp_path / "target", tmp_path / "shared" / "tremorlab.db"
    real_verify = restore_mod.verify_backup

    def verify_while_another_writes(directory: Path, **kw: Any) -> Any:
        _create_user(tmp_path / "other", db_file, "bob")
        return real_verify(directory, **kw)

    monkeypatch.setattr(restore_mod, "verify_backup", verify_while_another_writes)
    ran = cli(target, "restore", str(tmp_path / "bk"), url=f"sqlite:///{db_file}")
    assert ran.rc == 2
    assert ran.err_lines[0].startswith(
        f"tremorlab: the installation is not empty: the database {db_file} has "
    )
    assert _usernames(db_file) == ["bob"]
    assert _files(target) == {}


def test_a_database_written_to_while_the_files_are_restored_is_kept(
    cli: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    inst = _populate(tmp_path / "site", tmp_path)
    assert cli(inst.data_dir, "backup", str(tmp_path / "bk")).rc == 0
    target, db_file = tmp_path / "target", tmp_path / "shared" / "tremorlab.db"
    real_copy = restore_mod._copy_files

    def copy_while_another_writes(*args: Any, **kw: Any) -> Any:
        n_bytes = real_copy(*args, **kw)
        _create_user(tmp_path / "other", db_file, "bob")
        return n_bytes

    monkeypatch.setattr(restore_mod, "_copy_files", copy_while_another_writes)
    ran = cli(target, "restore", str(tmp_path / "bk"), url=f"sqlite:///{db_file}")
    assert ran.rc == 2
    assert ran.err_lines == [
        "tremorlab: the database was written to while the backup was being restored: the "
        f"database {db_file} has {ran.err.split(' has ', 1)[1].split(' (')[0]} (0 patients, 0 "
        "recordings); nothing was restored, and what it holds was left as it is"
    ]
    assert _usernames(db_file) == ["bob"]
    assert _files(target) == {}  # the files it had copied were removed again
    assert not (tmp_path / "shared" / "tremorlab.db.restore.part").exists()


@pytest.mark.parametrize(
    "ddl",
    [
        "CREATE TABLE sqlite3_measurements (x)",  # `_` in LIKE 'sqlite_%' is any character
        "CREATE VIEW v AS SELECT 1",  # an object that is no table
    ],
)
def test_a_database_with_any_object_is_not_empty(cli: Any, tmp_path: Path, ddl: str) -> None:
    inst = _populate(tmp_path / "site", tmp_path)
    assert cli(inst.data_dir, "backup", str(tmp_path / "bk")).rc == 0
    target = tmp_path / "target"
    target.mkdir()
    conn = sqlite3.connect(target / "tremorlab.db")
    conn.execute(ddl)
    conn.commit()
    conn.close()
    before = (target / "tremorlab.db").read_bytes()
    ran = cli(target, "restore", str(tmp_path / "bk"))
    assert ran.rc == 2
    assert ran.err_lines[0].startswith(
        f"tremorlab: the installation is not empty: the database {target / 'tremorlab.db'} has 1 "
    )
    assert (target / "tremorlab.db").read_bytes() == before


def test_a_restore_part_it_did_not_create_is_left_alone(cli: Any, tmp_path: Path) -> None:
    inst = _populate(tmp_path / "site", tmp_path)
    assert cli(inst.data_dir, "backup", str(tmp_path / "bk")).rc == 0
    target = tmp_path / "target"
    target.mkdir()
    part = target / "tremorlab.db.restore.part"
    part.write_bytes(b"someone's file")
    ran = cli(target, "restore", str(tmp_path / "bk"))
    assert ran.rc == 2
    assert ran.err_lines == [
        f"tremorlab: the installation is not empty: {part} exists (left by a restore that was "
        "killed, or another's file: remove it if nothing needs it); a backup is restored only "
        "into an empty installation (a new TREMORLAB_DATA_DIR and database), so that nothing "
        "already stored is lost"
    ]
    assert part.read_bytes() == b"someone's file"
    assert not (target / "tremorlab.db").exists()


# --- review: a full disk, and manifests that are not what they say ---------------------------
def _fsync_fails_under(monkeypatch: pytest.MonkeyPatch, directory: Path) -> None:
    """``os.fsync`` fails with ENOSPC for files under ``directory`` (a full disk there)."""
    real_fsync = os.fsync

    def fsync(fd: int) -> None:
        if os.readlink(f"/proc/self/fd/{fd}").startswith(f"{directory}/"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads Linux's /proc")
def test_a_full_backup_disk_abandons_the_backup(
    cli: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # before, a failed write of the copy was listed as the installation's problem (exit 1)
    inst = _populate(tmp_path / "site", tmp_path)
    out = tmp_path / "backup"
    _fsync_fails_under(monkeypatch, out / "recordings")
    ran = cli(inst.data_dir, "backup", str(out))
    assert (ran.rc, ran.err_lines) == (
        2,
        [f"tremorlab: cannot write the backup to {out}: No space left on device"],
    )
    assert not out.exists()  # what it wrote, discarded


def test_a_source_file_that_cannot_be_read_stays_a_listed_problem(cli: Any, tmp_path: Path) -> None:
    inst = _populate(tmp_path / "site", tmp_path)
    conn = sqlite3.connect(inst.data_dir / "tremorlab.db")
    (path,) = conn.execute(
        "SELECT path FROM recordings WHERE id = ?", (max(inst.uploads),)
    ).fetchone()
    conn.close()
    (inst.data_dir / "recordings" / path).unlink()
    (inst.data_dir / "recordings" / path).mkdir()  # opening it fails: EISDIR, a read failure
    ran = cli(inst.data_dir, "backup", str(tmp_path / "backup"))
    assert ran.rc == 1
    assert ran.err_lines == [
        f"tremorlab: recordings/{path} (recording {max(inst.uploads)}) cannot be read from "
        f"{inst.data_dir / 'recordings'}: Is a directory"
    ]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads Linux's /proc")
def test_a_full_disk_during_a_restore_is_one_sentence(
    cli: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    inst = _populate(tmp_path / "site", tmp_path)
    out = tmp_path / "backup"
    assert cli(inst.data_dir, "backup", str(out)).rc == 0
    manifest = json.loads((out / "manifest.json").read_text())
    target = tmp_path / "target"
    _fsync_fails_under(monkeypatch, target / "recordings")
    ran = cli(target, "restore", str(out))
    first = manifest["files"][0]["path"]
    assert (ran.rc, ran.err_lines) == (
        2,
        [
            f"tremorlab: cannot write {target / first}: No space left on device: nothing was "
            "restored"
        ],
    )
    assert not target.exists()


def _doctor(out: Path, change: Any) -> None:
    manifest = json.loads((out / "manifest.json").read_text())
    change(manifest)
    (out / "manifest.json").write_text(json.dumps(manifest))


def test_a_manifest_field_of_the_wrong_type_is_one_sentence(cli: Any, tmp_path: Path) -> None:
    inst = _populate(tmp_path / "site", tmp_path)
    out = tmp_path / "backup"
    assert cli(inst.data_dir, "backup", str(out)).rc == 0
    _doctor(out, lambda m: m["files"][0].update(size_bytes="71055"))
    expected = [
        f"tremorlab: {out / 'manifest.json'} is not a TremorLab backup manifest: file entry 1: "
        "size_bytes is '71055', expected a whole number"
    ]
    ran = cli(inst.data_dir, "backup", "--verify", str(out))
    assert (ran.rc, ran.err_lines) == (2, expected)
    ran = cli(tmp_path / "target", "restore", str(out))
    assert (ran.rc, ran.err_lines) == (2, expected)


@pytest.mark.parametrize("spelt", ["{path}", "{area}/./{rest}"])
def test_a_file_listed_twice_is_refused(cli: Any, tmp_path: Path, spelt: str) -> None:
    # before, a duplicated entry passed --verify, and restore raised FileExistsError
    inst = _populate(tmp_path / "site", tmp_path)
    out = tmp_path / "backup"
    assert cli(inst.data_dir, "backup", str(out)).rc == 0
    manifest = json.loads((out / "manifest.json").read_text())
    first = manifest["files"][0]
    area, _, rest = first["path"].partition("/")
    twice = {**first, "path": spelt.format(path=first["path"], area=area, rest=rest)}
    _doctor(out, lambda m: m["files"].append(twice))
    expected = [
        f"tremorlab: {out / 'manifest.json'} is not a TremorLab backup manifest: the file path "
        f"{twice['path']!r} is listed twice (as {first['path']!r})"
    ]
    ran = cli(inst.data_dir, "backup", "--verify", str(out))
    assert (ran.rc, ran.err_lines) == (2, expected)
    target = tmp_path / "target"
    ran = cli(target, "restore", str(out))
    assert (ran.rc, ran.err_lines) == (2, expected)
    assert _files(target) == {}


# --- review: PostgreSQL URLs, emptiness and messages -----------------------------------------
def test_a_postgres_url_is_given_to_the_tools_as_libpq_reads_it() -> None:
    # before: the URL rendered again, a space of the query as '+' (libpq keeps the '+') and a
    # password of the query on the command line, where ps shows it
    conninfo, env = postgres_mod._libpq(
        make_url(
            "postgresql+psycopg://ann:p%40ss@db.example:5433/tl"
            "?options=-c%20search_path%3Dpublic&sslmode=require"
        )
    )
    assert conninfo_to_dict(conninfo) == {
        "host": "db.example",
        "port": "5433",
        "user": "ann",
        "dbname": "tl",
        "options": "-c search_path=public",
        "sslmode": "require",
    }
    assert env["PGPASSWORD"] == "p@ss" and "p@ss" not in conninfo
    conninfo, env = postgres_mod._libpq(
        make_url("postgresql+psycopg://ann@db.example/tl?password=s3cret")
    )
    assert conninfo_to_dict(conninfo) == {"host": "db.example", "user": "ann", "dbname": "tl"}
    assert env["PGPASSWORD"] == "s3cret"


def test_postgres_a_url_with_a_space_and_a_query_password(
    cli: Any,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    schema: str,
    scratch_database: str,
) -> None:
    secret = "not-on-a-command-line"
    source_url = f"{_admin_url()}?options=-c%20search_path%3D{schema}&password={secret}"
    inst = _populate(tmp_path / "site", tmp_path, source_url)
    commands: list[list[str]] = []
    real_run, real_popen = postgres_mod.subprocess.run, postgres_mod.subprocess.Popen

    def run(args: list[str], **kw: Any) -> Any:
        commands.append(list(args))
        return real_run(args, **kw)

    def popen(args: list[str], **kw: Any) -> Any:
        commands.append(list(args))
        return real_popen(args, **kw)

    monkeypatch.setattr(postgres_mod.subprocess, "run", run)
    monkeypatch.setattr(postgres_mod.subprocess, "Popen", popen)
    out = tmp_path / "backup"
    ran = cli(inst.data_dir, "backup", str(out), url=source_url)
    assert ran.rc == 0, ran.err
    assert json.loads((out / "manifest.json").read_text())["database"]["schema"] == schema
    admin = create_engine(scratch_database)
    with admin.begin() as conn:
        conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    admin.dispose()
    target_url = f"{scratch_database}?options=-c%20search_path%3D{schema}&password={secret}"
    ran = cli(tmp_path / "restored", "restore", str(out), url=target_url)
    assert (ran.rc, ran.err) == (0, ""), ran.err
    assert _rows(target_url) == _rows(source_url)
    assert {Path(c[0]).name for c in commands} == {"pg_dump", "pg_restore"}
    assert not [c for c in commands if any(secret in arg for arg in c)]


def test_postgres_a_schema_holding_any_object_is_not_empty(
    cli: Any, tmp_path: Path, schema: str, scratch_database: str
) -> None:
    # before, only information_schema.tables was counted (the tables the role may see): a
    # schema holding a sequence and a function was restored into
    inst = _populate(tmp_path / "site", tmp_path, _schema_url(schema))
    out = tmp_path / "backup"
    assert cli(inst.data_dir, "backup", str(out), url=inst.url).rc == 0
    admin = create_engine(scratch_database)
    with admin.begin() as conn:
        conn.execute(text(f'CREATE SCHEMA "{schema}"'))
        conn.execute(text(f'CREATE SEQUENCE "{schema}".kept_seq'))
        conn.execute(
            text(f'CREATE FUNCTION "{schema}".kept() RETURNS int LANGUAGE sql AS $$ SELECT 1 $$')
        )
    admin.dispose()
    target_url = _with_search_path(scratch_database, schema)
    ran = cli(tmp_path / "restored", "restore", str(out), url=target_url)
    assert ran.rc == 2
    assert len(ran.err_lines) == 1
    assert f"has 1 sequence(s), 1 function(s) in schema {schema};" in ran.err_lines[0]
    with create_engine(target_url).connect() as conn:
        assert conn.execute(text("SELECT kept()")).scalar() == 1
        assert conn.execute(text("SELECT to_regclass('patients')")).scalar() is None


def test_postgres_a_failed_pg_restore_says_nothing_was_restored(
    cli: Any,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    schema: str,
    scratch_database: str,
) -> None:
    inst = _populate(tmp_path / "site", tmp_path, _schema_url(schema))
    out = tmp_path / "backup"
    assert cli(inst.data_dir, "backup", str(out), url=inst.url).rc == 0
    admin = create_engine(scratch_database)
    with admin.begin() as conn:
        conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    admin.dispose()
    real = shutil.which("pg_restore")
    tools = tmp_path / "bin"
    tools.mkdir()
    (tools / "pg_restore").write_text(  # fails as a role without CREATE on the schema does
        "#!/bin/sh\n"
        'case "$*" in *--single-transaction*)\n'
        f"  echo 'pg_restore: error: could not execute query: ERROR:  permission denied for "
        f"schema {schema}' >&2; exit 1;;\n"
        "esac\n"
        f'exec {real} "$@"\n'
    )
    (tools / "pg_restore").chmod(0o755)
    monkeypatch.setenv("PATH", f"{tools}{os.pathsep}{os.environ['PATH']}")
    target = tmp_path / "restored"
    ran = cli(target, "restore", str(out), url=_with_search_path(scratch_database, schema))
    assert (ran.rc, ran.err_lines) == (
        2,
        [
            "tremorlab: pg_restore failed: error: could not execute query: ERROR:  permission "
            f"denied for schema {schema}: nothing was restored (its one transaction was rolled "
            f'back); check that the schema "{schema}" is empty and that the role may create in '
            "it, and that pg_restore is of the server's major version or newer, then restore "
            "again"
        ],
    )
    assert _files(target) == {}


@pytest.fixture
def mixed_case_schema() -> Iterator[str]:
    """A schema whose name has capitals (folded to lower case where it is not quoted)."""
    url = _admin_url()
    name = f"TL_Site_{secrets.token_hex(4)}"
    admin = create_engine(url, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE SCHEMA "{name}"'))
    try:
        yield name
    finally:
        with admin.connect() as conn:
            conn.execute(text(f'DROP SCHEMA "{name}" CASCADE'))
        admin.dispose()


def test_postgres_the_schema_hints_name_the_schema_as_postgres_reads_them(
    cli: Any, tmp_path: Path, mixed_case_schema: str, scratch_database: str
) -> None:
    name = mixed_case_schema
    source_url = _with_search_path(_admin_url(), f'"{name}"')
    inst = _populate(tmp_path / "site", tmp_path, source_url)
    out = tmp_path / "backup"
    ran = cli(inst.data_dir, "backup", str(out), url=source_url)
    assert ran.rc == 0, ran.err
    target = tmp_path / "restored"
    where = make_url(scratch_database).render_as_string(hide_password=True)
    query = f"?options=-csearch_path%3D%22{name}%22"  # quoted: unquoted, the name would fold

    # into the public schema of a new database: not where a backup of another schema goes
    ran = cli(target, "restore", str(out), url=scratch_database)
    assert (ran.rc, ran.err_lines) == (
        2,
        [
            f"tremorlab: the backup holds the schema {name} but the database {where} uses "
            f"public: restore it where the search_path gives {name} (CREATE SCHEMA "
            f'"{name}" there first, then a URL ending in {query})'
        ],
    )
    # the URL the hint gives, before the schema exists
    ran = cli(target, "restore", str(out), url=scratch_database + query)
    assert (ran.rc, ran.err_lines) == (
        2,
        [
            f"tremorlab: the database {make_url(scratch_database + query).render_as_string()} "
            "has no schema to use: the search_path names none that exists; the backup holds "
            f'the schema {name}: create it there (CREATE SCHEMA "{name}") and give '
            f"TREMORLAB_DATABASE_URL a query of {query}"
        ],
    )
    # as the hints say
    admin = create_engine(scratch_database)
    with admin.begin() as conn:
        conn.execute(text(f'CREATE SCHEMA "{name}"'))
    admin.dispose()
    ran = cli(target, "restore", str(out), url=scratch_database + query)
    assert (ran.rc, ran.err) == (0, ""), ran.err
    assert _rows(scratch_database + query) == _rows(source_url)


# --- review: renderings are a cache; a recording deleted while the backup ran ----------------
def test_a_missing_rendering_is_left_out_and_made_again(cli: Any, tmp_path: Path) -> None:
    # a report rendered anew after the snapshot removes the file the snapshot names (as
    # reports.keep_rendering does); before, that was a problem: exit 1, and restore refused
    inst = _populate(tmp_path / "site", tmp_path)
    conn = sqlite3.connect(inst.data_dir / "tremorlab.db")
    (html,) = conn.execute(
        "SELECT html_path FROM reports WHERE id = ?", (inst.report_id,)
    ).fetchone()
    conn.close()
    (inst.data_dir / "reports" / html).unlink()
    out = tmp_path / "backup"
    ran = cli(inst.data_dir, "backup", str(out))
    assert (ran.rc, ran.err) == (0, ""), ran.err
    assert "; left out 1 report rendering(s) that were missing (made again when asked for)" in (
        ran.out
    )
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["problems"] == []
    assert [(o["path"], o["reason"]) for o in manifest["left_out"]] == [
        (f"reports/{html}", "rendering_missing")
    ]
    ran = cli(inst.data_dir, "backup", "--verify", str(out))
    assert (ran.rc, ran.err) == (0, ""), ran.err
    target = tmp_path / "restored"
    ran = cli(target, "restore", str(out))
    assert (ran.rc, ran.err) == (0, ""), ran.err
    assert not (target / "reports" / html).exists()
    _serves_its_recordings(inst, target, None)  # the report's HTML, rendered again
    assert (target / "reports" / html).is_file()


def _a_recording_deleted_while_the_backup_runs(
    cli: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, url: str | None
) -> None:
    inst = _populate(tmp_path / "site", tmp_path, url)
    real_copy = take_mod._copy_files
    victim = max(inst.uploads)  # no report names it

    def copy_after_a_delete(*args: Any) -> Any:
        # the snapshot is taken; a clinician deletes a recording through the API meanwhile
        with TestClient(create_app(_settings(inst.data_dir, url))) as client:
            r = client.delete(f"{API}/recordings/{victim}", headers=inst.headers)
            assert r.status_code in (200, 204), r.text
        return real_copy(*args)

    monkeypatch.setattr(take_mod, "_copy_files", copy_after_a_delete)
    out = tmp_path / "backup"
    ran = cli(inst.data_dir, "backup", str(out), url=url)
    assert (ran.rc, ran.err) == (0, ""), ran.err
    assert (
        f"; left out the file(s) of 1 recording(s) deleted while the backup ran (recording "
        f"{victim})" in ran.out
    )
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["problems"] == []
    assert [(o["belongs_to"], o["reason"]) for o in manifest["left_out"]] == [
        (f"recording {victim}", "deleted_meanwhile")
    ]
    assert "was deleted while the backup ran" in manifest["left_out"][0]["sentence"]
    monkeypatch.undo()
    ran = cli(inst.data_dir, "backup", "--verify", str(out), url=url)
    assert (ran.rc, ran.err) == (0, ""), ran.err


def test_a_recording_deleted_while_the_backup_ran_is_no_problem(
    cli: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _a_recording_deleted_while_the_backup_runs(cli, tmp_path, monkeypatch, None)
    ran = cli(tmp_path / "restored", "restore", str(tmp_path / "backup"))
    assert (ran.rc, ran.err) == (0, ""), ran.err


def test_postgres_a_recording_deleted_while_the_backup_ran_is_no_problem(
    cli: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, schema: str
) -> None:
    _a_recording_deleted_while_the_backup_runs(cli, tmp_path, monkeypatch, _schema_url(schema))


# --- review: cleanup, leftovers and SIGTERM ---------------------------------------------------
def test_a_backup_of_a_data_directory_that_does_not_exist_creates_nothing(
    cli: Any, tmp_path: Path
) -> None:
    nowhere, out = tmp_path / "nowhere", tmp_path / "backup"
    ran = cli(nowhere, "backup", str(out))
    assert (ran.rc, ran.err_lines) == (
        2,
        [
            f"tremorlab: there is no data directory at {nowhere}: nothing to back up (does "
            "TREMORLAB_DATA_DIR name the installation?)"
        ],
    )
    assert not nowhere.exists()  # before, open_store made it, its recordings/ and reports/
    assert not out.exists()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads Linux's /proc")
def test_a_failed_backup_removes_only_what_it_wrote(
    cli: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    inst = _populate(tmp_path / "site", tmp_path)
    out = tmp_path / "backup"
    real_copy = take_mod._copy_files

    def copy_beside_another(*args: Any) -> Any:
        (out / "someone-else.txt").write_text("not the backup's")  # put there meanwhile
        return real_copy(*args)

    monkeypatch.setattr(take_mod, "_copy_files", copy_beside_another)
    _fsync_fails_under(monkeypatch, out / "recordings")
    ran = cli(inst.data_dir, "backup", str(out))
    assert ran.rc == 2
    assert [p.name for p in out.iterdir()] == ["someone-else.txt"]
    assert (out / "someone-else.txt").read_text() == "not the backup's"


# SIGTERM sent by the command to itself at the first bytes of a stage (as a service manager's
# stop or docker stop would, there), in a process of its own
_TERMINATED_IN_STAGE = """
import os, signal, sys
from tremorlab.cli import _common, main
stage = sys.argv[1]
real_start = _common.ByteProgress.start
def start(self, label, total_bytes):
    self.label = label
    real_start(self, label, total_bytes)
def advance(self, n_bytes):
    if getattr(self, "label", None) == stage:
        os.kill(os.getpid(), signal.SIGTERM)
_common.ByteProgress.start = start
_common.ByteProgress.advance = advance
sys.exit(main(sys.argv[2:]))
"""


def _terminated_in(data_dir: Path, stage: str, *argv: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "TREMORLAB_DATABASE_URL"}
    env.update(TREMORLAB_DATA_DIR=str(data_dir), TREMORLAB_SESSION_SECRET=SECRET)
    return subprocess.run(
        [sys.executable, "-c", _TERMINATED_IN_STAGE, stage, *argv],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_a_backup_ended_by_sigterm_removes_what_it_wrote(tmp_path: Path) -> None:
    # before, SIGTERM ended it at once, a backup without manifest left in DIR
    inst = _populate(tmp_path / "site", tmp_path)
    out = tmp_path / "backup"
    done = _terminated_in(inst.data_dir, "copying files", "backup", str(out))
    assert (done.returncode, done.stderr) == (143, "tremorlab: terminated\n")
    assert not out.exists()


def test_a_restore_ended_by_sigterm_removes_what_it_wrote(cli: Any, tmp_path: Path) -> None:
    inst = _populate(tmp_path / "site", tmp_path)
    # the first recording under a directory of its own, which the restore creates
    conn = sqlite3.connect(inst.data_dir / "tremorlab.db")
    first = min(inst.uploads)
    (path,) = conn.execute("SELECT path FROM recordings WHERE id = ?", (first,)).fetchone()
    (inst.data_dir / "recordings" / "2026").mkdir()
    (inst.data_dir / "recordings" / path).rename(inst.data_dir / "recordings" / "2026" / path)
    conn.execute("UPDATE recordings SET path = ? WHERE id = ?", (f"2026/{path}", first))
    conn.commit()
    conn.close()
    out = tmp_path / "backup"
    assert cli(inst.data_dir, "backup", str(out)).rc == 0
    target = tmp_path / "target"
    done = _terminated_in(target, "restoring files", "restore", str(out))
    assert (done.returncode, done.stderr) == (143, "tremorlab: terminated\n")
    assert not target.exists()  # made by the restore: removed, its directories with it
    assert cli(target, "restore", str(out)).rc == 0  # nothing left in the way


# --- review: crafted backups and permissions -------------------------------------------------
@pytest.mark.parametrize("linked", ["a file", "the recordings directory", "the snapshot"])
def test_a_symbolic_link_in_a_backup_is_refused(cli: Any, tmp_path: Path, linked: str) -> None:
    # before, verify and restore read through it: a crafted backup could read files elsewhere
    inst = _populate(tmp_path / "site", tmp_path)
    out = tmp_path / "backup"
    assert cli(inst.data_dir, "backup", str(out)).rc == 0
    manifest = json.loads((out / "manifest.json").read_text())
    elsewhere = tmp_path / "elsewhere"
    name = {
        "a file": manifest["files"][0]["path"],
        "the recordings directory": "recordings",
        "the snapshot": "tremorlab.db",
    }[linked]
    (out / name).rename(elsewhere)  # the same bytes: only the link is wrong
    (out / name).symlink_to(elsewhere)
    ran = cli(inst.data_dir, "backup", "--verify", str(out))
    assert ran.rc == 1
    why = "a backup holds only regular files, and a link could make it read a file elsewhere"
    if linked == "a file":
        entry = manifest["files"][0]
        assert ran.err_lines[0] == (
            f"tremorlab: {entry['path']} ({entry['belongs_to']}) is reached through a symbolic "
            f"link: {why}"
        )
    elif linked == "the snapshot":
        assert ran.err_lines[0] == (
            f"tremorlab: the database snapshot tremorlab.db is reached through a symbolic link: "
            f"{why}"
        )
    else:
        recordings = [f for f in manifest["files"] if f["path"].startswith("recordings/")]
        assert ran.err_lines[: len(recordings)] == [
            f"tremorlab: {f['path']} ({f['belongs_to']}) is reached through a symbolic link "
            f"(recordings): {why}"
            for f in recordings
        ]
    n = len(ran.err_lines) - 1  # each problem, then the count
    target = tmp_path / "target"
    ran = cli(target, "restore", str(out))
    assert ran.rc == 2
    assert ran.err_lines[-1] == (
        f"tremorlab: the backup in {out} is damaged ({n} problem(s), above): nothing was restored"
    )
    assert _files(target) == {} and not (target / "tremorlab.db").exists()


def test_a_manifest_that_is_a_symbolic_link_is_refused(cli: Any, tmp_path: Path) -> None:
    inst = _populate(tmp_path / "site", tmp_path)
    out = tmp_path / "backup"
    assert cli(inst.data_dir, "backup", str(out)).rc == 0
    (out / "manifest.json").rename(tmp_path / "manifest.json")
    (out / "manifest.json").symlink_to(tmp_path / "manifest.json")
    expected = [
        f"tremorlab: {out / 'manifest.json'} is reached through a symbolic link: a backup "
        "holds only regular files, and a link could make it read a file elsewhere"
    ]
    ran = cli(inst.data_dir, "backup", "--verify", str(out))
    assert (ran.rc, ran.err_lines) == (2, expected)
    ran = cli(tmp_path / "target", "restore", str(out))
    assert (ran.rc, ran.err_lines) == (2, expected)


def _readable_by_its_owner_only(out: Path) -> None:
    modes = {
        p.relative_to(out.parent).as_posix(): stat.S_IMODE(p.stat().st_mode)
        for p in [out, *out.rglob("*")]
    }
    expected = {name: 0o700 if (out.parent / name).is_dir() else 0o600 for name in modes}
    assert modes == expected


def test_a_backup_is_readable_by_its_owner_only(cli: Any, tmp_path: Path) -> None:
    # it holds patient data and password hashes; before, the files had the umask's modes
    inst = _populate(tmp_path / "site", tmp_path)
    out = tmp_path / "backup" / "nightly"
    old = os.umask(0o022)
    try:
        assert cli(inst.data_dir, "backup", str(out)).rc == 0
    finally:
        os.umask(old)
    _readable_by_its_owner_only(tmp_path / "backup")


def test_postgres_a_backup_is_readable_by_its_owner_only(
    cli: Any, tmp_path: Path, schema: str
) -> None:
    inst = _populate(tmp_path / "site", tmp_path, _schema_url(schema))
    out = tmp_path / "backup"
    old = os.umask(0o022)
    try:
        assert cli(inst.data_dir, "backup", str(out), url=inst.url).rc == 0
    finally:
        os.umask(old)
    assert (out / "database.pgdump").is_file()
    _readable_by_its_owner_only(out)


def test_a_restore_that_fails_after_placing_data_keeps_the_new_directory(
    cli: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # a failed restore into a new data directory removes it, but only when it holds nothing
    # restored: a pg_restore interrupted after its commit keeps its files (never a restored
    # database without them), and the cleanup must not take them (a review of the change)
    from tremorlab.store import backup as backup_pkg

    inst = _populate(tmp_path / "site", tmp_path)
    out = tmp_path / "backup"
    assert cli(inst.data_dir, "backup", str(out)).rc == 0
    target = tmp_path / "target"

    def placed_then_interrupted(store: Any, *_a: Any, **_k: Any) -> Any:
        (store.recordings_dir / "kept.edf").write_bytes(b"restored")
        raise KeyboardInterrupt

    monkeypatch.setattr(backup_pkg, "restore_backup", placed_then_interrupted)
    assert cli(target, "restore", str(out)).rc == 130
    assert (target / "recordings" / "kept.edf").read_bytes() == b"restored"


@pytest.mark.parametrize(
    ("stderr", "said"),
    [
        # pg_dump 15 against a server 16: an error and its detail
        (
            "pg_dump: error: aborting because of server version mismatch\n"
            "pg_dump: detail: server version: 16.1; pg_dump version: 15.20\n",
            "pg_dump failed: pg_dump 15.20 is older than the database server (16.1); "
            + postgres_mod._INSTALL,
        ),
        # pg_dump 13 and 14: the versions first, as an error of their own
        (
            "pg_dump: error: server version: 16.1; pg_dump version: 14.10\n"
            "pg_dump: error: aborting because of server version mismatch\n",
            "pg_dump failed: pg_dump 14.10 is older than the database server (16.1); "
            + postgres_mod._INSTALL,
        ),
        # pg_dump 11 and older: no "error:"
        (
            "pg_dump: server version: 16.1; pg_dump version: 11.22\n"
            "pg_dump: aborting because of server version mismatch\n",
            "pg_dump failed: pg_dump 11.22 is older than the database server (16.1); "
            + postgres_mod._INSTALL,
        ),
        # a server older than pg_dump can read (15 reads 9.2 and newer)
        (
            "pg_dump: error: aborting because of server version mismatch\n"
            "pg_dump: detail: server version: 9.1.24; pg_dump version: 15.20\n",
            "pg_dump failed: the database server (9.1.24) is older than pg_dump 15.20 can "
            "read; use pg_dump of the server's major version",
        ),
        # any other failure: its first error line and the detail that follows it
        (
            "pg_dump: error: connection to server failed\npg_dump: detail: Connection refused\n",
            "pg_dump failed: error: connection to server failed (Connection refused)",
        ),
        # pg_restore's context lines first: the error line is said, not "while PROCESSING TOC:"
        (
            "pg_dump: while PROCESSING TOC:\n"
            "pg_dump: from TOC entry 215; 1259 16386 TABLE t postgres\n"
            'pg_dump: error: could not execute query: ERROR:  relation "t" already exists\n'
            "Command was: CREATE TABLE t ();\n",
            'pg_dump failed: error: could not execute query: ERROR:  relation "t" already exists',
        ),
        ("", "pg_dump failed: exit status 1"),
    ],
)
def test_a_client_programs_failure_is_said_in_one_sentence(
    tmp_path: Path, stderr: str, said: str
) -> None:
    # a program that prints those lines (each the output of a pg_dump or pg_restore version
    # as it prints them) and fails: before, the first line alone, so a version mismatch named
    # neither version nor what to do, and pg_restore said "while PROCESSING TOC:"
    tool = tmp_path / "pg_dump"
    (tmp_path / "stderr.txt").write_text(stderr)
    tool.write_text(f"#!/bin/sh\ncat '{tmp_path / 'stderr.txt'}' >&2\nexit 1\n")
    tool.chmod(0o755)
    with pytest.raises(BackupError) as err:
        postgres_mod._run([str(tool)], None, "pg_dump")
    assert str(err.value) == said
