"""Real processes for the fault tests: a private PostgreSQL cluster, and ``tremorlab serve`` with
any environment (tests/server.py's ``Server`` always runs on SQLite).

The cluster is the test's own (``initdb`` into a temporary directory, ``pg_ctl`` on a free port),
so it can be stopped and started without touching the machine's shared PostgreSQL server. As
root (CI runs as root, and PostgreSQL refuses to), its commands run as the ``postgres`` user.
"""

import glob
import os
import pwd
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from types import TracebackType

from tests.server import Server, free_port, make_user_token

__all__ = ["EnvServer", "PrivatePostgres", "cli", "find_postgres_bin", "user_token"]


def find_postgres_bin() -> Path | None:
    """The newest ``/usr/lib/postgresql/<v>/bin`` with initdb, else initdb on PATH."""
    found = sorted(
        glob.glob("/usr/lib/postgresql/*/bin/initdb"),
        key=lambda p: int(Path(p).parts[-3]) if Path(p).parts[-3].isdigit() else 0,
    )
    if found:
        return Path(found[-1]).parent
    initdb = shutil.which("initdb")
    return Path(initdb).parent if initdb else None


class PrivatePostgres:
    """A throwaway PostgreSQL cluster on 127.0.0.1:<free port>; a context manager."""

    def __init__(self, bin_dir: Path) -> None:
        self.bin = bin_dir
        self.root = Path(tempfile.mkdtemp(prefix="tremorlab-pg-"))
        self.data = self.root / "data"
        self.log = self.root / "postgres.log"
        self.port = free_port()
        self.url = f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/postgres"
        self._as: list[str] = []
        if os.geteuid() == 0:
            pw = pwd.getpwnam("postgres")
            os.chown(self.root, pw.pw_uid, pw.pw_gid)
            self._as = ["runuser", "-u", "postgres", "--"]

    def _run(self, *args: str) -> None:
        subprocess.run([*self._as, *args], check=True, capture_output=True, timeout=120)

    def init(self) -> "PrivatePostgres":
        self._run(
            str(self.bin / "initdb"),
            "-D",
            str(self.data),
            "-U",
            "postgres",
            "--auth=trust",
            "-E",
            "UTF8",
            "--no-sync",
        )
        return self

    def start(self) -> None:
        options = (
            f"-p {self.port} -c listen_addresses=127.0.0.1 -k {self.root} "
            "-c fsync=off -c synchronous_commit=off -c full_page_writes=off"
        )
        self._run(
            str(self.bin / "pg_ctl"), "-D", str(self.data), "-l", str(self.log), "-o", options,
            "-w", "-t", "60", "start",
        )  # fmt: skip

    def stop(self) -> None:
        self._run(str(self.bin / "pg_ctl"), "-D", str(self.data), "-m", "fast", "-w", "stop")

    def running(self) -> bool:
        r = subprocess.run(
            [*self._as, str(self.bin / "pg_ctl"), "-D", str(self.data), "status"],
            capture_output=True,
            check=False,
        )
        return r.returncode == 0

    def __enter__(self) -> "PrivatePostgres":
        self.init().start()
        return self

    def __exit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        try:
            if self.running():
                self.stop()
        finally:
            shutil.rmtree(self.root, ignore_errors=True)


def _env(data_dir: Path, extra: dict[str, str]) -> dict[str, str]:
    env = {**os.environ, "TREMORLAB_DATA_DIR": str(data_dir)}
    env.pop("TREMORLAB_DATABASE_URL", None)
    env.update(extra)
    return env


def cli(data_dir: Path, *args: str, env: dict[str, str] | None = None, stdin: str = "") -> str:
    """Run ``tremorlab ARGS`` with this data directory (and environment); its stdout."""
    out = subprocess.run(
        [sys.executable, "-m", "tremorlab", *args],
        input=stdin,
        text=True,
        env=_env(data_dir, env or {}),
        check=True,
        capture_output=True,
        timeout=120,
    )
    return out.stdout


def user_token(
    data_dir: Path,
    *,
    username: str = "clin",
    role: str = "clinician",
    password: str = "correct horse battery",
    env: dict[str, str] | None = None,
) -> str:
    """Create a user with the CLI and return a new API token for it (both commands in one
    process: :func:`tests.server.make_user_token`)."""
    return make_user_token(data_dir, username, role, env=env, password=password)


class EnvServer(Server):
    """tests/server.py's ``Server`` with the environment as the second argument."""

    def __init__(self, data_dir: Path, env: dict[str, str] | None = None, *extra: str) -> None:
        super().__init__(data_dir, *extra, env=env)
