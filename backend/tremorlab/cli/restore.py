"""``tremorlab restore DIR``: restore a backup into the empty installation the settings name.

Refused in one line (exit 2), with nothing changed, when the installation holds anything, a
server runs on it, or the backup does not verify (each problem said first, one line each).
"""

import argparse
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from tremorlab.cli._common import ByteProgress, sigterm_as_interrupt, take_for_restore
from tremorlab.cli.backup import describe_database, size_mb
from tremorlab.config import get_settings

__all__ = ["register", "run_restore"]


def register(sub: Any) -> None:
    p = sub.add_parser(
        "restore",
        help="restore a backup into an empty installation (stop the server first)",
        description=(
            "Restore the backup in DIR (made by tremorlab backup) into the installation the "
            "settings name (TREMORLAB_DATA_DIR, TREMORLAB_DATABASE_URL), which must be empty: "
            "no table in its database, no file in its recordings and reports directories. "
            "The backup is verified first. The schema is migrated when the server next starts."
        ),
    )
    p.add_argument("dir", type=Path, metavar="DIR", help="the backup (a directory)")
    p.add_argument(
        "--accept-listed-problems",
        action="store_true",
        help="restore a backup whose manifest lists files that were already missing or "
        "changed when it was taken (the installation then lacks them, as it did)",
    )
    p.set_defaults(handler=run_restore)


def run_restore(args: argparse.Namespace) -> int:
    with sigterm_as_interrupt():  # cut short by SIGTERM: what it wrote removed, as on Ctrl-C
        return _run_restore(args)


def _run_restore(args: argparse.Namespace) -> int:
    from tremorlab.store import open_store
    from tremorlab.store.backup import DamagedBackupError, read_manifest, restore_backup
    from tremorlab.store.backup.restore import no_schema_hint
    from tremorlab.store.db import NoSchemaError
    from tremorlab.store.migrate import head_revision

    settings = get_settings()
    t0 = time.monotonic()
    read_manifest(args.dir)  # not a backup: refused before the installation is touched
    # a data directory this restore makes is removed again if it fails (it left one with
    # its lock files and empty directories, which the next attempt found and used)
    made = not settings.data_dir.exists()
    # no server starts on it meanwhile, no other command has or opens a store of it
    held = take_for_restore(settings.data_dir)
    ok = False
    try:
        # held (PostgreSQL: the server's advisory lock; SQLite: the file's lock), not migrated
        with open_store(settings, migrate=False, hold=True, restoring=True) as store:
            try:
                restored = restore_backup(
                    store,
                    args.dir,
                    accept_listed_problems=args.accept_listed_problems,
                    progress=ByteProgress(),
                )
            except DamagedBackupError as err:
                for problem in err.problems:
                    print(f"tremorlab: {problem}", file=sys.stderr)
                raise
        ok = True
    except NoSchemaError as err:  # the search_path names none: say which to create
        manifest = read_manifest(args.dir)  # not a backup: that sentence instead
        if manifest.database.kind != "postgresql":
            raise
        raise NoSchemaError(f"{err}; {no_schema_hint(manifest)}") from None
    finally:
        for f in reversed(held):
            f.close()
        if made and not ok and _holds_nothing_restored(settings.data_dir):
            shutil.rmtree(settings.data_dir, ignore_errors=True)
    elapsed_s = time.monotonic() - t0
    database = restored.manifest.database
    summary = (
        f"restored {restored.n_files} file(s) ({size_mb(restored.n_bytes)} with the snapshot) "
        f"and {describe_database(database.kind, database.alembic_revision)} from {args.dir} "
        f"into {settings.data_dir} in {elapsed_s:.1f} s"
    )
    head = head_revision()
    if database.alembic_revision != head:
        summary += f"; the server migrates the schema to {head} when it next starts"
    print(summary, flush=True)
    return 0


def _holds_nothing_restored(data_dir: Path) -> bool:
    """Whether a data directory holds only what taking it made (its lock files, its empty
    recordings/ and reports/): a restore that failed after its database was in place keeps
    its files (``restore_backup``: never a restored database without them)."""
    for path in data_dir.rglob("*"):
        if path.is_file() and not path.name.endswith(".lock"):
            return False
    return True
