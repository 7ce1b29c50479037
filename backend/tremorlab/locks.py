"""An exclusive lock file held by one process: the server's data directory and its SQLite file.

A ``flock`` on an open file lasts as long as the file stays open, and ends with the process
however the process ends (no stale lock after a crash or SIGKILL). The holder writes its pid
into the file, so a refused second process can say whose it is.
"""

import fcntl
import os
from pathlib import Path
from typing import IO

__all__ = ["hold_lock_file"]


def hold_lock_file(path: Path) -> tuple[IO[str] | None, str]:
    """Take ``path`` for this process: an exclusive, non-blocking ``flock``, this process's pid
    written into it. Returns ``(the open file, "")`` (keep it open for as long as the lock is
    to last), or ``(None, the holder's pid)`` ("?" where the file holds none) if another
    process holds it.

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
