"""Copying and hashing files for backups: one read of each file does both, with progress."""

import contextlib
import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

__all__ = ["BLOCK_BYTES", "Progress", "WriteError", "stream_file"]

BLOCK_BYTES = 1 << 20  # as tremorlab.store.recordings.file_sha256 reads


class Progress(Protocol):
    """Where long backup work says how far it is (the CLI draws a bar on stderr)."""

    def start(self, label: str, total_bytes: int) -> None:
        """A new stage of ``total_bytes`` bytes begins."""

    def advance(self, n_bytes: int) -> None:
        """``n_bytes`` more of the stage are done."""

    def finish(self) -> None:
        """The stage is done."""


class WriteError(OSError):
    """The copy could not be written (its disk full, its directory gone), as opposed to the
    source not being read: ``filename`` is the copy's path, ``strerror`` why."""


def _write_error(err: OSError, dst: Path) -> WriteError:
    return WriteError(err.errno, err.strerror or str(err), str(dst))


def stream_file(
    src: Path, dst: Path | None = None, *, advance: Callable[[int], None] | None = None
) -> tuple[int, str]:
    """Read ``src`` once: its size (bytes) and SHA-256 (hex), copied to ``dst`` on the way when
    given (a new file, never one written over; flushed to disk before it is closed, removed
    again if the copy fails).

    Raises
    ------
    WriteError
        ``dst`` cannot be written (``errno.EEXIST``: it exists already).
    OSError
        ``src`` cannot be read (``FileNotFoundError``: it does not exist).
    """
    digest = hashlib.sha256()
    size = 0
    with src.open("rb") as f:
        out = None
        if dst is not None:
            try:
                dst.parent.mkdir(parents=True, exist_ok=True)
                out = dst.open("xb")
            except OSError as err:
                raise _write_error(err, dst) from None
        done = False
        try:
            for block in iter(lambda: f.read(BLOCK_BYTES), b""):
                digest.update(block)
                size += len(block)
                if out is not None:
                    try:
                        out.write(block)
                    except OSError as err:
                        raise _write_error(err, dst or src) from None
                if advance is not None:
                    advance(len(block))
            if out is not None:
                try:
                    out.flush()
                    os.fsync(out.fileno())
                except OSError as err:
                    raise _write_error(err, dst or src) from None
            done = True
        finally:
            if out is not None:
                try:
                    out.close()
                except OSError as err:
                    if done:  # else the error on its way says why
                        done = False
                        raise _write_error(err, dst or src) from None
                finally:
                    if not done and dst is not None:  # a part copy is no copy (disk full, Ctrl-C)
                        with contextlib.suppress(OSError):
                            dst.unlink(missing_ok=True)
    return size, digest.hexdigest()
