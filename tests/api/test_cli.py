"""The server's commands: ``users create``, ``tokens create``, and ``serve --demo`` for real."""

import io
import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from tremorlab.cli import main
from tremorlab.config import get_settings


def _run(argv: list[str], monkeypatch: pytest.MonkeyPatch, stdin: str = "") -> int:
    monkeypatch.setattr(sys, "stdin", io.StringIO(stdin))
    return main(argv)


def test_users_and_tokens_on_the_command_line(
    data_dir: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    assert (
        _run(
            ["users", "create", "root", "--role", "admin", "--password-stdin"],
            monkeypatch,
            "s3cret-enough\n",
        )
        == 0
    )
    assert "created admin 'root'" in capsys.readouterr().out
    assert (data_dir / "tremorlab.db").is_file()
    assert (
        _run(
            ["users", "create", "root", "--role", "viewer", "--password-stdin"],
            monkeypatch,
            "another-one\n",
        )
        == 2
    )
    assert capsys.readouterr().err == "tremorlab: the username 'root' is taken\n"
    assert (
        _run(
            ["users", "create", "bob", "--role", "viewer", "--password-stdin"],
            monkeypatch,
            "short\n",
        )
        == 2
    )
    assert "at least 8 characters" in capsys.readouterr().err
    assert _run(["tokens", "create", "--user", "root", "--label", "matlab"], monkeypatch) == 0
    token = capsys.readouterr().out.strip()
    assert re.fullmatch(r"tlk_[A-Za-z0-9_-]{40,}", token)
    assert _run(["tokens", "create", "--user", "nobody"], monkeypatch) == 2
    assert capsys.readouterr().err == "tremorlab: there is no user named 'nobody'\n"
    assert _run(["tokens", "list"], monkeypatch) == 0
    listing = capsys.readouterr().out
    assert "root" in listing and "matlab" in listing and token not in listing
    assert _run(["users", "list"], monkeypatch) == 0
    assert "root\tadmin\tactive" in capsys.readouterr().out


def test_tokens_list_says_expired_and_lists_every_token(
    data_dir: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """An expired token was listed as 'active' (the API refused it: 'the API token has
    expired'), and the listing stopped at 500 tokens."""
    from datetime import timedelta

    from tremorlab.config import get_settings as settings
    from tremorlab.store import Role, credentials, open_store, users
    from tremorlab.store.types import utcnow

    with open_store(settings()) as store, store.session() as db:
        user = users.create_user(
            db, actor=None, username="svc", password="long enough 1", role=Role.viewer
        )
        old, _ = credentials.create_api_token(db, actor=None, user=user, label="old")
        old.expires_at = utcnow() - timedelta(seconds=1)
        for k in range(501):
            credentials.create_api_token(db, actor=None, user=user, label=f"t{k}")
        db.commit()
    assert _run(["tokens", "list"], monkeypatch) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 502
    (line,) = [x for x in lines if "\told\t" in x]
    assert line.split("\t")[4] == "expired"


def test_a_refused_setting_is_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    monkeypatch.setenv("TREMORLAB_DATA_DIR", str(tmp_path))
    monkeypatch.setenv("TREMORLAB_ENVIRONMENT", "production")
    monkeypatch.delenv("TREMORLAB_SESSION_SECRET", raising=False)
    get_settings.cache_clear()
    try:
        assert _run(["users", "list"], monkeypatch) == 2
    finally:
        get_settings.cache_clear()
    err = capsys.readouterr().err
    assert err.startswith("tremorlab: TREMORLAB_SESSION_SECRET must be set outside development")
    assert err.count("\n") == 1


def test_an_unreachable_database_is_one_line_for_serve_and_the_other_commands(
    tmp_path: Path,
) -> None:
    # before: a traceback of some 145 lines, and for serve uvicorn's "startup failed"
    port = _free_port()  # nothing listens there
    env = {
        **os.environ,
        "TREMORLAB_DATA_DIR": str(tmp_path / "data"),
        "TREMORLAB_DATABASE_URL": f"postgresql+psycopg://clinic:s3cret@127.0.0.1:{port}/tl",
    }
    for command in (["serve", "--port", str(_free_port())], ["users", "list"]):
        out = subprocess.run(
            [sys.executable, "-m", "tremorlab", *command],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
        assert out.returncode == 2, (command, out.stderr)
        [line] = out.stderr.strip().splitlines()
        where = f"postgresql+psycopg://clinic:***@127.0.0.1:{port}/tl"
        assert line.startswith(f"tremorlab: cannot reach the database {where}: "), line
        assert "s3cret" not in line


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def test_serve_demo_runs_a_real_server(tmp_path: Path) -> None:
    port = _free_port()
    env = {**os.environ, "TREMORLAB_DATA_DIR": str(tmp_path / "data")}
    env.pop("TREMORLAB_DATABASE_URL", None)
    proc = subprocess.Popen(
        [sys.executable, "-m", "tremorlab", "serve", "--port", str(port), "--demo"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        match = re.search(r"user 'demo', password '([^']+)' \(a new one at every", first)
        assert match, first
        base = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 30
        while True:
            try:
                health = httpx.get(f"{base}/health", timeout=1)
                break
            except httpx.TransportError:
                assert proc.poll() is None and time.monotonic() < deadline, "server did not start"
                time.sleep(0.1)
        assert health.json()["status"] == "ok"
        with httpx.Client(base_url=base) as client:
            r = client.post(
                "/api/v1/auth/login", json={"username": "demo", "password": match.group(1)}
            )
            assert r.status_code == 200 and r.json()["user"]["role"] == "clinician"
            assert client.get("/api/v1/auth/me").json()["auth"] == "session"
            assert client.get("/openapi.json").json()["info"]["title"] == "TremorLab"
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    # a second start finds the demo clinician and gives it a new one-time password
    again = subprocess.run(
        [
            sys.executable,
            "-c",
            "from tremorlab.cli.serve import ensure_demo_clinician; print(ensure_demo_clinician())",
        ],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    renewed = again.stdout.strip()
    assert renewed and renewed != match.group(1)


def test_a_misspelt_setting_is_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], data_dir: Path
) -> None:
    # before: the misspelt URL was ignored and the command ran on a new SQLite database
    monkeypatch.setenv("TREMORLAB_DATABSE_URL", "postgresql://clinic@db.example:5432/tl")
    get_settings.cache_clear()
    assert _run(["users", "list"], monkeypatch) == 2
    err = capsys.readouterr().err
    assert err == (
        "tremorlab: TREMORLAB_DATABSE_URL: not a setting; did you mean TREMORLAB_DATABASE_URL? "
        "(a misspelt setting would be ignored)\n"
    )
    assert not data_dir.exists()


def _one_line_refusal(env: dict[str, str], command: list[str]) -> str:
    out = subprocess.run(
        [sys.executable, "-m", "tremorlab", *command],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert out.returncode == 2, (command, out.stderr)
    [line] = out.stderr.strip().splitlines()
    return line


@pytest.mark.parametrize(
    ("url", "said"),
    [
        # before: a ValueError traceback from SQLAlchemy's URL parser, exit code 1
        (
            "postgresql://clinic:s3cret@[::1:5432/tl",
            "tremorlab: TREMORLAB_DATABASE_URL is not a database URL: ",
        ),
        # before: psycopg's ProgrammingError as a traceback of some 120 lines, exit code 1
        (
            "postgresql://clinic:s3cret@127.0.0.1:5432/tl?sslmod=require",
            "tremorlab: cannot reach the database postgresql+psycopg://clinic:***@127.0.0.1:5432/"
            'tl?sslmod=require: invalid connection option "sslmod"',
        ),
    ],
)
def test_a_malformed_database_url_is_one_line(tmp_path: Path, url: str, said: str) -> None:
    env = {**os.environ, "TREMORLAB_DATA_DIR": str(tmp_path / "data")}
    env["TREMORLAB_DATABASE_URL"] = url
    for command in (["users", "list"], ["serve", "--port", str(_free_port())]):
        line = _one_line_refusal(env, command)
        assert line.startswith(said), (command, line)
        assert "s3cret" not in line


def test_a_search_path_naming_no_schema_is_one_line_for_the_other_commands(
    tmp_path: Path,
) -> None:
    # serve said so already; before, users and tokens printed a traceback of the migration's
    # "no schema has been selected to create in" and exited 1
    from tests.store.dbfixtures import POSTGRES_ENV, _with_search_path, postgres_url

    url = postgres_url()
    if url is None:
        pytest.skip(f"{POSTGRES_ENV} is not set: PostgreSQL tests skipped")
    env = {**os.environ, "TREMORLAB_DATA_DIR": str(tmp_path / "data")}
    env["TREMORLAB_DATABASE_URL"] = _with_search_path(url, "tl_no_such_schema")
    for command in (["users", "list"], ["tokens", "list"]):
        line = _one_line_refusal(env, command)
        assert line.endswith("has no schema to use: the search_path names none that exists"), line


def test_a_database_held_past_its_busy_timeout_is_one_sentence(
    data_dir: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Another writer holding SQLite past the busy timeout: a 24-frame traceback, exit 1."""
    import sqlite3

    from tremorlab.store import db as store_db

    create = ["users", "create", "ann", "--role", "viewer", "--password-stdin"]
    assert _run(create, monkeypatch, "long enough 1\n") == 0  # the database made
    capsys.readouterr()
    monkeypatch.setattr(store_db, "SQLITE_BUSY_TIMEOUT_MS", 50)
    holder = sqlite3.connect(data_dir / "tremorlab.db", isolation_level=None)
    try:
        holder.execute("BEGIN EXCLUSIVE")
        code = _run(
            ["users", "create", "bob", "--role", "viewer", "--password-stdin"],
            monkeypatch,
            "long enough 1\n",
        )
    finally:
        holder.close()
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err, err
    assert err.startswith("tremorlab: the database could not be used (database is locked)"), err


def test_a_command_beside_a_server_does_not_migrate_an_older_database(
    data_dir: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """After a package upgrade a routine 'tremorlab users list' (a cron job) migrated the
    database under the older server still running on it; serve migrates, the others refuse."""
    from tremorlab.store.db import make_engine
    from tremorlab.store.migrate import current_revision, head_revision, upgrade

    data_dir.mkdir(parents=True)
    engine = make_engine(f"sqlite:///{data_dir / 'tremorlab.db'}")
    try:
        upgrade(engine, "0002")
        for argv in (["users", "list"], ["tokens", "list"]):
            assert _run(argv, monkeypatch) == 2
            err = capsys.readouterr().err
            assert err.startswith(
                f"tremorlab: the database is at migration 0002, older than this TremorLab's "
                f"{head_revision()}: start this version's server (tremorlab serve)"
            ), err
        assert current_revision(engine) == "0002"
    finally:
        engine.dispose()
