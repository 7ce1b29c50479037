"""Lock files held by processes: the server's data directory, its SQLite file, and a restore's.

A ``flock`` on an open file lasts as long as the file stays open, and ends with the process
however the process ends (no stale lock after a crash or SIGKILL). An exclusive holder writes
its pid into the file, so a refused second process can say whose it is. A shared hold
(:func:`share_lock_file`) is taken by every process that opens a store of a data directory, so
that a restore, which holds the same file exclusively, never starts under one of them, nor one
of them under a restore.
"""

import contextlib
import errno
import fcntl
import os
from pathlib import Path
from typing import IO

__all__ = ["hold_lock_file", "share_lock_file"]


def hold_lock_file(path: Path) -> tuple[IO[str] | None, str]:
    """Take ``path`` for this process: an exclusive, non-blocking ``flock``, this process's pid
    written into it. Returns ``(the open file, "")`` (keep it open for as long as the lock is
    to last), or ``(None, the holder's pid)`` ("?" where the file holds none, as a shared
    holder's does) if another process holds it.

    Raises
    ------
    OSError
        The file cannot be opened.
    """
    f = path.open("a+")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.seek(0)
        pid = f.read().strip() or "?"
        f.close()
        return None, pid
    f.seek(0)
    f.truncate()
    f.write(f"{os.getpid()}\n")
    f.flush()
    return f, ""


def share_lock_file(path: Path) -> tuple[IO[str] | None, str]:
    """Take ``path`` shared for this process: a shared, non-blocking ``flock`` (any number of
    processes hold it together; none while one holds it exclusively). Returns ``(the open
    file, "")`` (keep it open for as long as the hold is to last); ``(None, "")`` where the file
    neither exists nor can be created (a directory this process may only read: nobody holds it
    then); or ``(None, the exclusive holder's pid)`` ("?" where it wrote none).

    Raises
    ------
    OSError
        The file exists but cannot be opened, or the directory cannot be read.
    """
    try:
        f = path.open("a+")
    except OSError as err:  # a data directory this process may only read (a backup's user)
        if err.errno not in (errno.EACCES, errno.EPERM, errno.EROFS):
            raise
        try:
            f = path.open("r")
        except FileNotFoundError:
            return None, ""
    try:
        fcntl.flock(f, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        pid = ""
        with contextlib.suppress(OSError):
            f.seek(0)
            pid = f.read().strip()
        f.close()
        return None, pid or "?"
    return f, ""
