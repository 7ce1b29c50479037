"""Backups of an installation (its database and the files its rows name), and their restore.

:func:`take_backup` works beside a running server (a consistent snapshot of the database,
then the files that snapshot names); :func:`verify_backup` checks one; :func:`restore_backup`
puts one into an empty installation. A backup directory holds ``manifest.json``, the snapshot
(``tremorlab.db`` or ``database.pgdump``), ``recordings/`` and ``reports/``, laid out as in the
data directory. The commands are ``tremorlab backup`` and ``tremorlab restore``
(:mod:`tremorlab.cli.backup`, :mod:`tremorlab.cli.restore`).
"""

from tremorlab.store.backup.files import Progress
from tremorlab.store.backup.manifest import (
    MANIFEST_NAME,
    DatabaseEntry,
    FileEntry,
    LeftOut,
    Manifest,
    Problem,
    read_manifest,
)
from tremorlab.store.backup.postgres import MissingToolError
from tremorlab.store.backup.restore import DamagedBackupError, Restored, restore_backup
from tremorlab.store.backup.take import PGDUMP_FILE, SQLITE_FILE, take_backup
from tremorlab.store.backup.verify import Verification, verify_backup

__all__ = [
    "MANIFEST_NAME",
    "PGDUMP_FILE",
    "SQLITE_FILE",
    "DamagedBackupError",
    "DatabaseEntry",
    "FileEntry",
    "LeftOut",
    "Manifest",
    "MissingToolError",
    "Problem",
    "Progress",
    "Restored",
    "Verification",
    "read_manifest",
    "restore_backup",
    "take_backup",
    "verify_backup",
]
