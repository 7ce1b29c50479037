"""Copying and hashing files for backups: one read of each file does both, with progress.

What a backup or a restore creates is recorded (:class:`Created`) so that a failure removes that
and nothing else. A backup's files are created readable by their owner only (``0600``, its
directories ``0700``): they hold patient data and password hashes. Inside a backup, only regular
files are read, never through a symbolic link (:func:`not_a_regular_file`, ``nofollow``): a
doctored backup cannot make ``--verify`` or ``restore`` read a file elsewhere.
"""

import contextlib
import errno
import hashlib
import os
import stat
from collections.abc import Callable
from pathlib import Path, PurePosixPath
from typing import Protocol

__all__ = [
    "BLOCK_BYTES",
    "DIR_MODE",
    "FILE_MODE",
    "Created",
    "Progress",
    "WriteError",
    "not_a_regular_file",
    "stream_file",
]

BLOCK_BYTES = 1 << 20  # as tremorlab.store.recordings.file_sha256 reads
FILE_MODE = 0o600
"""A backup's files: its owner's only."""
DIR_MODE = 0o700
"""A backup's directories: its owner's only."""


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


class Created:
    """The files and directories one backup or restore created, removed again (newest first)
    by :meth:`remove` when it fails: never a file that was there before, nor one another
    process put beside them (a directory is removed only if it is empty).

    Parameters
    ----------
    file_mode, dir_mode : int or None
        The modes new files and directories are created with (before the umask); None: the
        process's defaults (``0o666``, ``0o777``).
    """

    def __init__(self, *, file_mode: int | None = None, dir_mode: int | None = None) -> None:
        self.file_mode = 0o666 if file_mode is None else file_mode
        self.dir_mode = 0o777 if dir_mode is None else dir_mode
        self._paths: list[Path] = []

    def add(self, path: Path) -> None:
        """``path`` was created by this work (it is removed by :meth:`remove`)."""
        self._paths.append(path)

    def makedirs(self, directory: Path) -> None:
        """Create ``directory`` and its missing parents, each recorded.

        Raises
        ------
        OSError
            One cannot be created.
        """
        missing: list[Path] = []
        at = directory
        while not at.is_dir():
            missing.append(at)
            if at.parent == at:
                break
            at = at.parent
        for path in reversed(missing):
            try:
                path.mkdir(mode=self.dir_mode)
            except FileExistsError:
                if not path.is_dir():
                    raise
                continue  # made meanwhile by another: not ours
            self.add(path)

    def new_file(self, path: Path) -> int:
        """Create ``path``, which must not exist, and its missing directories; its descriptor,
        open for writing.

        Raises
        ------
        OSError
            It exists already (``FileExistsError``) or cannot be created.
        """
        self.makedirs(path.parent)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, self.file_mode)
        self.add(path)
        return fd

    def remove(self) -> None:
        """Remove what was created, newest first (errors ignored: this runs on a failure)."""
        for path in reversed(self._paths):
            with contextlib.suppress(OSError):
                if path.is_dir() and not path.is_symlink():
                    path.rmdir()  # only if empty: what another put there stays
                else:
                    path.unlink(missing_ok=True)
        self._paths.clear()


def not_a_regular_file(directory: Path, relative: str) -> str | None:
    """Why ``directory/relative`` is not a regular file reached without a symbolic link, the
    end of a sentence (``is reached through a symbolic link ...``, ``is missing``, ...); None
    if it is one. ``directory`` itself may be a link (the operator's choice); nothing below it
    may."""
    at = directory
    parts = PurePosixPath(relative).parts
    for i, part in enumerate(parts):
        at = at / part
        try:
            st = os.lstat(at)
        except FileNotFoundError:
            return "is missing"
        except OSError as err:
            return f"cannot be read: {err.strerror or err}"
        last = i == len(parts) - 1
        shown = "" if last else f" ({'/'.join(parts[: i + 1])})"
        if stat.S_ISLNK(st.st_mode):
            return (
                f"is reached through a symbolic link{shown}: a backup holds only regular files, "
                "and a link could make it read a file elsewhere"
            )
        if last and not stat.S_ISREG(st.st_mode):
            return "is not a regular file: a backup holds only regular files"
        if not last and not stat.S_ISDIR(st.st_mode):
            return f"is missing ({'/'.join(parts[: i + 1])} is not a directory)"
    return None


def _open_source(src: Path, nofollow: bool) -> int:
    """A descriptor of ``src`` for reading; with ``nofollow``, refused (``ELOOP``) if it is a
    symbolic link and (``EINVAL``) if it is not a regular file (never waiting on a FIFO)."""
    if not nofollow:
        return os.open(src, os.O_RDONLY | os.O_CLOEXEC)
    fd = os.open(src, os.O_RDONLY | os.O_CLOEXEC | os.O_NOFOLLOW | os.O_NONBLOCK)
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise OSError(errno.EINVAL, "not a regular file", str(src))
    os.set_blocking(fd, True)
    return fd


def stream_file(
    src: Path,
    dst: Path | None = None,
    *,
    advance: Callable[[int], None] | None = None,
    created: Created | None = None,
    nofollow: bool = False,
) -> tuple[int, str]:
    """Read ``src`` once: its size (bytes) and SHA-256 (hex), copied to ``dst`` on the way when
    given (a new file, never one written over; flushed to disk before it is closed, removed
    again if the copy fails).

    Parameters
    ----------
    created : Created, optional
        Records ``dst`` and the directories made for it, and gives their modes.
    nofollow : bool
        Refuse a ``src`` that is a symbolic link or not a regular file (a backup's files).

    Raises
    ------
    WriteError
        ``dst`` cannot be written (``errno.EEXIST``: it exists already).
    OSError
        ``src`` cannot be read (``FileNotFoundError``: it does not exist).
    """
    digest = hashlib.sha256()
    size = 0
    made = created if created is not None else Created()
    with os.fdopen(_open_source(src, nofollow), "rb") as f:
        out = None
        if dst is not None:
            try:
                out = os.fdopen(made.new_file(dst), "wb")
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
