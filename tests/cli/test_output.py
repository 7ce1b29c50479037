"""A command's --out: a regular file whole or not at all; a device or a pipe written to as it is
(never renamed over: `--out /dev/null` run as root had replaced the device with a file, and
PostgreSQL's initdb then failed on this machine); a missing directory said, not made."""

import os
import threading
from pathlib import Path

import pytest

from tremorlab.cli._common import write_output
from tremorlab.errors import TremorLabError


def test_a_pipe_is_written_to_not_replaced(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()))
    reader.start()
    write_output(fifo, b"report")
    reader.join(timeout=10)
    assert got == [b"report"]
    assert fifo.is_fifo()  # still the pipe (before: renamed over, a regular file)
    assert not (tmp_path / "pipe.part").exists()


def test_a_regular_file_is_replaced_whole(tmp_path: Path) -> None:
    out = tmp_path / "r.json"
    out.write_bytes(b"old")
    write_output(out, b"new")
    assert out.read_bytes() == b"new" and sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]


def test_a_missing_directory_or_a_directory_is_one_sentence(tmp_path: Path) -> None:
    missing = tmp_path / "typo" / "r.json"
    with pytest.raises(TremorLabError) as err:
        write_output(missing, b"x")
    assert str(err.value) == f"cannot write {missing}: there is no directory {missing.parent}"
    assert not missing.parent.exists()  # (before: made)
    with pytest.raises(TremorLabError, match="it is a directory"):
        write_output(tmp_path, b"x")


def test_the_report_command_writes_into_a_pipe(tmp_path: Path) -> None:
    from tremorlab.cli import main
    from tremorlab.recordings import write_recording
    from tremorlab.recordings.synthetic import paper_shaped_recording

    rec, _ = paper_shaped_recording(seed=1, duration_s=20.0, fs_hz=1000.0)
    edf = write_recording(rec, tmp_path / "p.edf")
    fifo = tmp_path / "out"
    os.mkfifo(fifo)
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()))
    reader.start()
    assert main(["report", str(edf), "--out", str(fifo)]) == 0
    reader.join(timeout=30)
    assert got and got[0].startswith(b"{") and fifo.is_fifo()


def test_a_link_is_written_through_not_replaced(tmp_path: Path) -> None:
    # /dev/stdout is a link (to /proc/self/fd/1): renamed over, `--out /dev/stdout > f` left f
    # empty, and as root replaced the link with a regular file
    target = tmp_path / "captured.json"
    target.write_bytes(b"")
    link = tmp_path / "stdout"
    link.symlink_to(target)
    write_output(link, b"{}")
    assert link.is_symlink() and target.read_bytes() == b"{}"
