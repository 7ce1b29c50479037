"""The server killed with SIGKILL in the middle of a streamed upload, and what a restart finds.

A real ``tremorlab serve`` receives a multipart upload over a raw socket; the test sends part of
the body, waits until the staging file holds data, and kills the server. Before the restart the
half file is there (so the test tests something); after it, the staging area is empty, every
file in ``recordings/`` belongs to a row and every row to a file with the right SHA-256, the
database passes its integrity and foreign-key checks, and the upload that had completed before
is intact. The sweep that does it (``sweep_interrupted_uploads``) is also tested in-process for
the other leftover, a stored file whose row was never committed.
"""

import hashlib
import socket
import sqlite3
import time
import uuid
from pathlib import Path

import httpx
from fastapi import FastAPI

from tests.api.conftest import Actor, TestClient, make_settings
from tests.server import Server, make_user_token
from tests.store.samples import sine_csv
from tremorlab.api.app import create_app
from tremorlab.store import Store
from tremorlab.store.recordings import INCOMING_DIR

API = "/api/v1"


def _wait(cond, timeout_s: float, what: str) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def _multipart(filename: str, content: bytes, boundary: str) -> bytes:
    return (
        (
            f"--{boundary}\r\n"
            f'Content-Disposition: form-data; name="notes"\r\n\r\n'
            "cut off by a crash\r\n"
            f"--{boundary}\r\n"
            f'Content-Disposition: form-data; name="file"; filename="{filename}"\r\n'
            "Content-Type: text/csv\r\n\r\n"
        ).encode()
        + content
        + f"\r\n--{boundary}--\r\n".encode()
    )


def _staged(recordings: Path) -> list[Path]:
    incoming = recordings / INCOMING_DIR
    return [p for p in incoming.rglob("*") if p.is_file()] if incoming.exists() else []


def _consistent(data: Path, c: httpx.Client) -> list[dict[str, object]]:
    """Rows and files agree one to one, each file has its row's SHA-256, the database is sound.
    Returns the recordings."""
    recordings = data / "recordings"
    with sqlite3.connect(data / "tremorlab.db") as db:
        assert db.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
        assert db.execute("PRAGMA foreign_key_check").fetchall() == []
        rows = db.execute("SELECT id, path, sha256, size_bytes FROM recordings").fetchall()
    assert sorted(p.name for p in recordings.iterdir() if p.is_file()) == sorted(
        path for _, path, _, _ in rows
    )
    for _, path, sha, size in rows:
        content = (recordings / path).read_bytes()
        assert hashlib.sha256(content).hexdigest() == sha and len(content) == size
    items: list[dict[str, object]] = c.get(f"{API}/recordings").json()["items"]
    assert sorted(int(str(r["id"])) for r in items) == sorted(i for i, _, _, _ in rows)
    return items


def test_sigkill_mid_upload_leaves_no_half_file_and_no_row(tmp_path: Path) -> None:
    data = tmp_path / "data"
    data.mkdir()
    token = make_user_token(data)
    headers = {"Authorization": f"Bearer {token}"}
    recordings = data / "recordings"
    server = Server(data).start()
    try:
        with httpx.Client(base_url=server.base, headers=headers, timeout=30) as c:
            done = c.post(f"{API}/recordings", files={"file": ("done.csv", sine_csv())})
            assert done.status_code == 201, done.text
        boundary = uuid.uuid4().hex
        body = _multipart("cut.csv", sine_csv(duration_s=600.0), boundary)
        head = (
            f"POST {API}/recordings HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n"
            f"Authorization: Bearer {token}\r\n"
            f"Content-Type: multipart/form-data; boundary={boundary}\r\n"
            f"Content-Length: {len(body)}\r\n\r\n"
        ).encode()
        with socket.create_connection(("127.0.0.1", server.port), timeout=30) as sock:
            sock.sendall(head + body[: len(body) // 3])
            _wait(
                lambda: any(p.stat().st_size > 100_000 for p in _staged(recordings)),
                20,
                "the staging file to fill",
            )
            server.kill9()
        half = _staged(recordings)
        assert len(half) == 1 and half[0].name == "cut.csv"
        assert 0 < half[0].stat().st_size < len(body)
    finally:
        server.stop()

    with Server(data) as again, httpx.Client(base_url=again.base, headers=headers) as c:
        assert _staged(recordings) == []
        assert not any((recordings / INCOMING_DIR).iterdir())
        items = _consistent(data, c)
        assert [r["original_name"] for r in items] == ["done.csv"]
        log = again.log.read_text()
        assert "removed 1 interrupted upload(s) from staging" in log


def test_the_start_up_sweep_removes_only_what_no_row_owns(
    store: Store, app: FastAPI, clinician: Actor
) -> None:
    recordings = store.recordings_dir
    with TestClient(app) as c:
        r = c.post(
            f"{API}/recordings", files={"file": ("kept.csv", sine_csv())}, headers=clinician.headers
        )
        assert r.status_code == 201
    kept = {p.name for p in recordings.iterdir() if p.is_file()}
    assert len(kept) == 1
    orphan = recordings / f"{uuid.uuid4().hex}.csv"  # moved into place, row never committed
    orphan.write_bytes(sine_csv())
    other = recordings / "README.txt"  # not a name ingest gives: never touched
    other.write_text("mine")
    staged = recordings / INCOMING_DIR / uuid.uuid4().hex / "half.edf"
    staged.parent.mkdir(parents=True)
    staged.write_bytes(b"0       " + b"\0" * 100)
    live = recordings / "live" / "7.tlrec"  # the live recorder's: recovered, not swept
    live.parent.mkdir()
    live.write_bytes(b"TLREC01\n")
    with TestClient(create_app(make_settings(store), store=store)):
        pass  # the lifespan runs the sweep
    assert {p.name for p in recordings.iterdir() if p.is_file()} == kept | {"README.txt"}
    assert not any((recordings / INCOMING_DIR).iterdir())
    assert live.exists()
