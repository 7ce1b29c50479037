"""Helpers shared by the sub-commands."""

import contextlib
import signal
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import IO, Any, TextIO

from tremorlab.errors import TremorLabError

__all__ = [
    "ByteProgress",
    "StageProgress",
    "Terminated",
    "sigterm_as_interrupt",
    "take_data_dir",
    "take_for_restore",
    "write_output",
]


def write_output(path: Path, data: bytes) -> None:
    """Write a command's ``--out`` file: a regular file whole or not at all (written beside it,
    then renamed over it), anything else (``/dev/null``, a pipe, a symbolic link such as
    ``/dev/stdout``) written to as it is. Before, every ``--out`` was renamed over: ``--out
    /dev/null`` run as root replaced the device with a regular file, and every later writer to
    it (PostgreSQL's initdb, say) failed. A directory that does not exist is said, not made (a
    mistyped path made one).

    Raises
    ------
    TremorLabError
        The file cannot be written, in one sentence.
    """
    try:
        if path.is_dir():
            raise TremorLabError(f"cannot write {path}: it is a directory")
        # a link (/dev/stdout is one, to /proc/self/fd/1) or a device: through it, as it is (a
        # rename would replace the link itself: `--out /dev/stdout > report.json` left the file
        # empty, and as root replaced the link)
        if path.is_symlink() or (path.exists() and not path.is_file()):
            with path.open("wb") as out:
                out.write(data)
            return
        if not path.parent.is_dir():
            raise TremorLabError(f"cannot write {path}: there is no directory {path.parent}")
        tmp = path.with_name(path.name + ".part")
        try:
            tmp.write_bytes(data)
            tmp.replace(path)
        finally:
            tmp.unlink(missing_ok=True)
    except OSError as err:
        raise TremorLabError(f"cannot write {path}: {err.strerror or err}") from None


class Terminated(KeyboardInterrupt):
    """SIGTERM (a service manager's stop, ``docker stop``, ``kill``), raised as Ctrl-C raises
    :class:`KeyboardInterrupt`: the command cleans up on its way out, and ``main`` exits 143."""


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """While the block runs, SIGTERM raises :class:`Terminated` in the main thread (where
    Python runs signal handlers; elsewhere nothing changes), so that a command cut short by
    it removes what it wrote, as on Ctrl-C, rather than dying at once."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminated(_signum: int, _frame: FrameType | None) -> None:
        raise Terminated

    previous = signal.signal(signal.SIGTERM, terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


class StageProgress:
    """Prints ``stage... 0.4 s`` lines on stderr while long work advances (only on a terminal),
    the time counting on every half second of a stage (a long read is not a frozen line).
    Use it as a context manager: the count stops at ``done`` or when the block ends."""

    TICK_S = 0.5

    def __init__(self, label: str, *, stream: TextIO | None = None, force: bool = False) -> None:
        self.stream = stream or sys.stderr
        self.enabled = force or self.stream.isatty()
        self.label = label
        self.t0 = time.monotonic()
        self._stage: str | None = None
        self._lock = threading.Lock()
        self._ended = threading.Event()
        self._ticker: threading.Thread | None = None

    def __enter__(self) -> "StageProgress":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __call__(self, stage: str) -> None:
        if not self.enabled or self._ended.is_set():
            return
        with self._lock:
            self._stage = stage
            self._draw()
            if stage == "done":
                self._end_line()
                return
        if self._ticker is None:
            self._ticker = threading.Thread(target=self._tick, name="stage-progress", daemon=True)
            self._ticker.start()

    def close(self) -> None:
        """Stop counting; end the line if one is drawn (an error is then said below it)."""
        with self._lock:
            if self.enabled and not self._ended.is_set() and self._stage is not None:
                self._end_line()
            self._ended.set()
        if self._ticker is not None and self._ticker is not threading.current_thread():
            self._ticker.join()

    def _tick(self) -> None:
        while not self._ended.wait(self.TICK_S):
            with self._lock:
                if not self._ended.is_set():
                    self._draw()

    def _draw(self) -> None:  # under the lock
        elapsed = time.monotonic() - self.t0
        self.stream.write(f"\r{self.label}: {self._stage}... {elapsed:.1f} s\033[K")
        self.stream.flush()

    def _end_line(self) -> None:  # under the lock
        self._ended.set()
        self.stream.write("\n")
        self.stream.flush()


class ByteProgress:
    """A tqdm bar of bytes on stderr per stage of long file work, as ``tremorlab track``
    draws its samples (only on a terminal); a :class:`tremorlab.store.backup.Progress`."""

    def __init__(self, *, stream: TextIO | None = None) -> None:
        self.stream = stream or sys.stderr
        self._bar: Any = None

    def start(self, label: str, total_bytes: int) -> None:
        from tqdm import tqdm

        self.finish()
        self._bar = tqdm(
            total=total_bytes,
            desc=label,
            unit="B",
            unit_scale=True,
            file=self.stream,
            disable=not self.stream.isatty(),
        )

    def advance(self, n_bytes: int) -> None:
        if self._bar is not None:
            self._bar.update(n_bytes)

    def finish(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def take_data_dir(data_dir: Path) -> tuple[IO[str] | None, str]:
    """Take the data directory for this process: an exclusive ``flock`` on
    ``<data_dir>/.server.lock`` (the server's), held until the returned file is closed or the
    process ends. Returns ``(the file, "")``, or ``(None, why not)`` in one sentence.
    """
    from tremorlab.locks import hold_lock_file

    try:
        data_dir.mkdir(parents=True, exist_ok=True)
        f, holder = hold_lock_file(data_dir / ".server.lock")
    except OSError as err:
        return None, f"cannot use the data directory {data_dir}: {err.strerror or err}"
    if f is None:
        restoring = _restore_running(data_dir)
        if restoring is not None:
            return None, restoring
        return None, (
            f"another TremorLab server (pid {holder}) is running on the data directory "
            f"{data_dir}: stop it first, or give this one a TREMORLAB_DATA_DIR of its own"
        )
    return f, ""


def _restore_running(data_dir: Path) -> str | None:
    """The sentence of :class:`tremorlab.store.db.RestoreRunningError` if a restore holds the
    data directory (it holds its ``.server.lock`` too), else None."""
    from tremorlab.store.db import RestoreRunningError, share_data_dir

    try:
        probe = share_data_dir(data_dir)
    except RestoreRunningError as err:
        return str(err)
    except TremorLabError:
        return None
    if probe is not None:
        probe.close()
    return None


def take_for_restore(data_dir: Path) -> list[IO[str]]:
    """Take the data directory for a restore: the server's lock (``.server.lock``: no server
    runs on it, none starts) and the restore lock (``.restore.lock``, exclusively: no other
    command has a store of it open, as every open store holds it shared, and none opens one
    until the restore ends). Returns the open lock files (close them to release).

    Raises
    ------
    TremorLabError
        A server or another command holds the data directory (one sentence).
    """
    from tremorlab.locks import hold_lock_file
    from tremorlab.store.db import RESTORE_LOCK

    held, why = take_data_dir(data_dir)
    if held is None:
        raise TremorLabError(why)
    try:
        restore_lock, _holder = hold_lock_file(data_dir / RESTORE_LOCK)
    except OSError as err:
        held.close()
        raise TremorLabError(
            f"cannot open the data directory's lock file {data_dir / RESTORE_LOCK}: "
            f"{err.strerror or err}"
        ) from None
    if restore_lock is None:
        held.close()
        raise TremorLabError(
            f"TremorLab is in use on the data directory {data_dir} (a backup of it, or a "
            "command such as tremorlab users): wait for it to end, then restore"
        )
    return [held, restore_lock]
