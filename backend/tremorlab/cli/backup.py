"""``tremorlab backup DIR``: back up the installation beside a running server;
``tremorlab backup --verify DIR``: check a backup.

Exit codes: 0 all well; 1 the backup was taken but some files could not be backed up, or the
backup checked has problems (each said in one line, and for a new backup listed in its
manifest), so that a cron job notices; 2 refused (one line).
"""

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tremorlab.cli._common import ByteProgress, sigterm_as_interrupt
from tremorlab.config import get_settings

if TYPE_CHECKING:
    from tremorlab.store.backup import Manifest

__all__ = ["describe_database", "describe_left_out", "register", "run_backup", "size_mb"]


def register(sub: Any) -> None:
    p = sub.add_parser(
        "backup",
        help="back up the database and its files (beside a running server); --verify checks one",
        description=(
            "Back up the installation the settings name (TREMORLAB_DATA_DIR, "
            "TREMORLAB_DATABASE_URL) into DIR, a new or empty directory: a consistent snapshot "
            "of the database (SQLite's online backup; pg_dump for PostgreSQL), then the "
            "recording files and rendered reports it names, each hashed (SHA-256) and listed "
            "in DIR/manifest.json. Safe while the server runs. Exit 1 if a file the database "
            "names is missing or changed (listed in the manifest; the backup is still written); "
            "a missing report rendering (a cache) and a recording deleted while the backup ran "
            "are left out and said, no problem."
        ),
    )
    p.add_argument("dir", type=Path, metavar="DIR", help="where to write the backup (new or empty)")
    p.add_argument(
        "--verify",
        action="store_true",
        help="check the backup in DIR instead: every file re-hashed against the manifest, the "
        "database snapshot checked, every recording row's file present; exit 0 only if all "
        "is well",
    )
    p.set_defaults(handler=run_backup)


def size_mb(n_bytes: int) -> str:
    """``12.3 MB`` (10⁶ bytes)."""
    return f"{n_bytes / 1e6:.1f} MB"


def describe_database(kind: str, revision: str | None) -> str:
    """``the database (SQLite, Alembic 0003)``."""
    name = "SQLite" if kind == "sqlite" else "PostgreSQL"
    return f"the database ({name}, Alembic {revision})"


def describe_left_out(manifest: "Manifest") -> str:
    """``; left out 1 report rendering(s) that were missing (made again when asked for)``
    and the recordings deleted while the backup ran, where there are any."""
    said = ""
    renderings = sum(1 for o in manifest.left_out if o.reason == "rendering_missing")
    if renderings:
        said += (
            f"; left out {renderings} report rendering(s) that were missing (made again when "
            "asked for)"
        )
    deleted = [o.belongs_to for o in manifest.left_out if o.reason == "deleted_meanwhile"]
    if deleted:
        said += (
            f"; left out the file(s) of {len(deleted)} recording(s) deleted while the backup "
            f"ran ({', '.join(deleted)})"
        )
    return said


def run_backup(args: argparse.Namespace) -> int:
    with sigterm_as_interrupt():  # cut short by SIGTERM: what it wrote removed, as on Ctrl-C
        if args.verify:
            return _run_verify(args.dir)
        return _run_backup(args.dir)


def _run_backup(directory: Path) -> int:
    from tremorlab.store import open_store
    from tremorlab.store.backup import take_backup
    from tremorlab.store.errors import BackupError

    settings = get_settings()
    if not settings.data_dir.is_dir():  # open_store would create it (and its directories)
        raise BackupError(
            f"there is no data directory at {settings.data_dir}: nothing to back up (does "
            "TREMORLAB_DATA_DIR name the installation?)"
        )
    t0 = time.monotonic()
    # not migrated: a backup changes nothing of what it copies
    with open_store(settings, migrate=False) as store:
        manifest = take_backup(store, directory, progress=ByteProgress())
    elapsed_s = time.monotonic() - t0
    for problem in manifest.problems:
        print(f"tremorlab: {problem.sentence}", file=sys.stderr)
    n_files = len(manifest.files)
    summary = (
        f"backed up {n_files} file(s) ({size_mb(manifest.total_bytes)} with the snapshot) and "
        f"{describe_database(manifest.database.kind, manifest.database.alembic_revision)} to "
        f"{directory} in {elapsed_s:.1f} s"
    )
    live = manifest.skipped.get("live", 0)
    if live:
        summary += f"; skipped {live} file(s) of live sessions still being written"
    other = manifest.skipped.get("unreferenced", 0)
    if other:
        summary += f"; left out {other} file(s) no row names"
    summary += describe_left_out(manifest)
    if manifest.problems:
        summary += f"; {len(manifest.problems)} problem(s), listed in manifest.json"
    print(summary, flush=True)
    return 1 if manifest.problems else 0


def _run_verify(directory: Path) -> int:
    from tremorlab.store.backup import verify_backup

    t0 = time.monotonic()
    found = verify_backup(directory, progress=ByteProgress())
    elapsed_s = time.monotonic() - t0
    problems = found.damage + found.listed
    for problem in problems:
        print(f"tremorlab: {problem}", file=sys.stderr)
    manifest = found.manifest
    if problems:
        print(
            f"tremorlab: the backup in {directory} has {len(problems)} problem(s)",
            file=sys.stderr,
        )
        return 1
    print(
        f"the backup in {directory} is whole: {len(manifest.files)} file(s) "
        f"({size_mb(manifest.total_bytes)} with the snapshot) and "
        f"{describe_database(manifest.database.kind, manifest.database.alembic_revision)} "
        f"checked in {elapsed_s:.1f} s{describe_left_out(manifest)}",
        flush=True,
    )
    return 0
