"""``tremorlab serve`` refusing to start: one line on stderr, exit code 2, nothing touched."""

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from tremorlab.cli import main


def _serve(
    data_dir: Path, *args: str, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    """``tremorlab serve ARGS``, which must end by itself (a refusal) within a minute."""
    environ = {k: v for k, v in os.environ.items() if k != "TREMORLAB_DATABASE_URL"}
    environ["TREMORLAB_DATA_DIR"] = str(data_dir)
    environ["TREMORLAB_VISER_ENABLED"] = "false"
    environ.update(env or {})
    return subprocess.run(
        [sys.executable, "-m", "tremorlab", "serve", *args],
        env=environ,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def test_a_port_in_use_is_one_line_before_the_database_is_touched(tmp_path: Path) -> None:
    # Before, the server opened and migrated the database, started its app (crash recovery,
    # the report workers, the stop listener), then uvicorn logged the bind error among its
    # start and shutdown lines and the command exited 3.
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        out = _serve(tmp_path / "data", "--port", str(port))
    assert out.returncode == 2, out.stderr
    (line,) = out.stderr.strip().splitlines()
    assert line.startswith("tremorlab: ") and f"127.0.0.1:{port}" in line
    assert "in use" in line
    assert not (tmp_path / "data" / "tremorlab.db").exists()


def test_the_environments_server_port_is_the_default_port(tmp_path: Path) -> None:
    # TREMORLAB_SERVER_PORT was a setting that serve overwrote with its own --port default
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        out = _serve(tmp_path / "data", env={"TREMORLAB_SERVER_PORT": str(port)})
    assert out.returncode == 2, out.stderr
    (line,) = out.stderr.strip().splitlines()
    assert f"127.0.0.1:{port}" in line and "in use" in line, line


def test_an_address_not_of_this_machine_is_one_line(tmp_path: Path) -> None:
    host = "192.0.2.1"  # TEST-NET-1: never an address of this machine
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    out = _serve(tmp_path / "data", "--host", host, "--port", str(port))
    assert out.returncode == 2, out.stderr
    (line,) = out.stderr.strip().splitlines()
    assert line.startswith("tremorlab: cannot listen on ") and host in line
    assert not (tmp_path / "data" / "tremorlab.db").exists()


@pytest.mark.parametrize("host", ["192.0.2.1", "nohost.invalid"])
def test_a_3d_view_address_not_of_this_machine_is_one_line(tmp_path: Path, host: str) -> None:
    """viser, given an address it cannot bind, tried a thousand ports and then waited for
    ever: the server hung at its start, deaf to SIGTERM and SIGINT."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    out = _serve(
        tmp_path / "data",
        "--port",
        str(port),
        env={"TREMORLAB_VISER_ENABLED": "true", "TREMORLAB_VISER_HOST": host},
    )
    assert out.returncode == 2, out.stderr
    (line,) = out.stderr.strip().splitlines()
    assert line.startswith(
        f"tremorlab: TREMORLAB_VISER_HOST: the 3D arm view cannot listen on {host}: "
    ), line
    assert not (tmp_path / "data" / "tremorlab.db").exists()


def test_a_dashboard_directory_without_the_built_dashboard_is_one_line(tmp_path: Path) -> None:
    # Before, the server started and answered / with a page saying to run `make run` (no
    # help in an installed package or an image), and nothing on the terminal said so.
    empty = tmp_path / "dist"
    empty.mkdir()
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    out = _serve(
        tmp_path / "data", "--port", str(port), env={"TREMORLAB_DASHBOARD_DIR": str(empty)}
    )
    assert out.returncode == 2, out.stderr
    (line,) = out.stderr.strip().splitlines()
    assert line == (
        f"tremorlab: TREMORLAB_DASHBOARD_DIR: {empty} holds no built dashboard (index.html); "
        "build it (cd frontend && npm ci && npm run build) or unset the setting"
    )
    assert not (tmp_path / "data" / "tremorlab.db").exists()


def test_the_help_says_demo_gives_a_new_password_at_every_start(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # before: "create the demo clinician 'demo' if absent and print its password once",
    # while an existing 'demo' gets a new password at every --demo start (docs/api.md)
    with pytest.raises(SystemExit):
        main(["serve", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "a new password at every start" in text


CREATE_ANN = ["users", "create", "ann", "--role", "viewer", "--password-stdin"]


def test_a_database_the_server_cannot_write_is_one_line(tmp_path: Path) -> None:
    """A read-only SQLite file (its owner or mode changed in a copy): the server started, said
    it was healthy, and answered every write 503 'try again in a few seconds' for ever."""
    import shutil

    data = tmp_path / "data"
    environ = {k: v for k, v in os.environ.items() if k != "TREMORLAB_DATABASE_URL"}
    environ.update(TREMORLAB_DATA_DIR=str(data), TREMORLAB_VISER_ENABLED="false")
    made = subprocess.run(
        [sys.executable, "-m", "tremorlab", *CREATE_ANN],
        input="a long enough password 1\n",
        text=True,
        env=environ,
        check=False,
    )
    assert made.returncode == 0
    (data / "tremorlab.db").chmod(0o444)
    # as root (CI), without the capability that lets root write any file
    prefix: list[str] = []
    if os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            pytest.skip("running as root without setpriv: a read-only file is writable")
        drop = "-dac_override,-dac_read_search"
        prefix = [setpriv, f"--inh-caps={drop}", f"--bounding-set={drop}"]
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    out = subprocess.run(
        [*prefix, sys.executable, "-m", "tremorlab", "serve", "--port", str(port)],
        env=environ,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert out.returncode == 2, out.stderr
    (line,) = out.stderr.strip().splitlines()
    assert line.startswith(f"tremorlab: the database {data / 'tremorlab.db'} can be read but not")
    assert "(attempt to write a readonly database)" in line
