"""``tremorlab users`` at a terminal: the password typed at its prompt."""

import os
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest


def _read_until(fd: int, wanted: bytes, timeout_s: float = 60.0) -> bytes:
    seen = b""
    deadline = time.monotonic() + timeout_s
    while wanted not in seen and time.monotonic() < deadline:
        if select.select([fd], [], [], 0.2)[0]:
            try:
                chunk = os.read(fd, 4096)
            except OSError:  # EIO: the other end closed
                break
            if not chunk:
                break
            seen += chunk
    return seen


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="a Linux pseudo-terminal")
def test_end_of_input_at_the_password_prompt_is_one_line(tmp_path: Path) -> None:
    # Ctrl-D at "Password: " (end of input on the terminal); before: getpass's EOFError as a
    # traceback and exit code 1.
    env = {k: v for k, v in os.environ.items() if k != "TREMORLAB_DATABASE_URL"}
    env["TREMORLAB_DATA_DIR"] = str(tmp_path / "data")
    master, slave = os.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "tremorlab", "users", "create", "ann", "--role", "viewer"],
        stdin=slave,
        stdout=slave,
        stderr=slave,
        env=env,
        start_new_session=True,  # the pty becomes its controlling terminal, as in a shell
    )
    os.close(slave)
    try:
        assert b"Password: " in _read_until(master, b"Password: ")
        os.write(master, b"\x04")  # VEOF: read() returns nothing
        rc = proc.wait(timeout=60)
        rest = _read_until(master, b"\n", timeout_s=5.0).decode()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(master)
    lines = [line for line in rest.replace("\r", "").split("\n") if line.strip()]
    assert rc == 2, rest
    assert lines == ["tremorlab: no password given (end of input at the prompt)"], rest
    assert not (tmp_path / "data" / "tremorlab.db").exists()
