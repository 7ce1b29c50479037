"""The ``tremorlab`` program writes its files for its owner only, whatever the umask."""

import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from tremorlab.cli import PRIVATE_UMASK_BITS

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="POSIX modes")


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def _tremorlab(
    args: list[str], data_dir: Path, *, stdin: str = ""
) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "TREMORLAB_DATABASE_URL"}
    env["TREMORLAB_DATA_DIR"] = str(data_dir)
    # the program itself as a shell starts it (the console script's entry), under the
    # common umask 022 that left the data readable by every account
    script = Path(sys.executable).with_name("tremorlab")
    return subprocess.run(
        [str(script), *args],
        input=stdin,
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        preexec_fn=lambda: os.umask(0o022),
        check=False,
    )


def test_the_installation_and_an_export_are_the_owners_only(tmp_path: Path) -> None:
    data = tmp_path / "data"
    r = _tremorlab(
        ["users", "create", "ann", "--role", "viewer", "--password-stdin"],
        data,
        stdin="a long enough password 1\n",
    )
    assert r.returncode == 0, r.stderr
    made = [data, *data.rglob("*")]
    assert any(p.name == "tremorlab.db" for p in made)
    for path in made:
        want = 0o700 if path.is_dir() else 0o600
        assert _mode(path) & ~want == 0, f"{path}: {oct(_mode(path))}"

    csv = tmp_path / "in.csv"
    csv.write_text(
        "time[s],gyro_x[rad/s]\n" + "".join(f"{i / 100},{0.1 * (i % 7)}\n" for i in range(400))
    )
    out = tmp_path / "track.csv"
    r = _tremorlab(["track", str(csv), "--out", str(out)], data)
    assert r.returncode == 0, r.stderr
    assert _mode(out) == 0o600, oct(_mode(out))


def test_the_bits_are_the_group_and_the_others() -> None:
    assert PRIVATE_UMASK_BITS == stat.S_IRWXG | stat.S_IRWXO
