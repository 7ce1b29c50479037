"""Checking a backup: every file against its manifest, the snapshot against itself and its rows.

A backup is well when its snapshot reads whole (SQLite's ``PRAGMA integrity_check``;
``pg_restore --list`` and its table data for a dump), holds the revision and row counts the
manifest says, every file has the size and SHA-256 the manifest says, every recording row of
the snapshot has its file (with the row's SHA-256) and every report rendering its file (except
those the manifest says were left out: a rendering that was missing, a cache made again on
demand; a recording deleted while the backup ran), and the manifest lists no problem found when
the backup was taken.
"""

import sqlite3
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from tremorlab.store.backup.catalogue import Catalogue, open_sqlite_snapshot, sqlite_catalogue
from tremorlab.store.backup.files import Progress, not_a_regular_file, stream_file
from tremorlab.store.backup.manifest import Manifest, read_manifest
from tremorlab.store.backup.postgres import MissingToolError, dump_catalogue, list_dump
from tremorlab.store.errors import BackupError

__all__ = ["Verification", "verify_backup"]


@dataclass(frozen=True)
class Verification:
    """What :func:`verify_backup` found.

    Attributes
    ----------
    damage : list of str
        Where the backup differs from its manifest or its snapshot is broken, one sentence
        each: a damaged backup.
    listed : list of str
        The problems its manifest lists, found when it was taken (the installation's own: a
        recording's file already missing).
    """

    manifest: Manifest
    damage: list[str] = field(default_factory=list)
    listed: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.damage and not self.listed


def _short(sha256: str) -> str:
    return f"{sha256[:12]}…"


def _changed(what: str, size: int, sha256: str, want_size: int, want_sha256: str) -> str:
    """``<what> has changed since the backup was taken (...)``: the size where it differs,
    else the SHA-256."""
    if size != want_size:
        found = f"{size} bytes; the manifest says {want_size}"
    else:
        found = f"SHA-256 {_short(sha256)}; the manifest says {_short(want_sha256)}"
    return f"{what} has changed since the backup was taken ({found})"


def verify_backup(directory: Path, *, progress: Progress | None = None) -> Verification:
    """Check the backup in ``directory`` (see the module's docstring).

    Raises
    ------
    BackupError
        ``directory`` holds no readable manifest: it is not a backup.
    """
    manifest = read_manifest(directory)
    damage: list[str] = []
    if progress is not None:
        progress.start("verifying", manifest.total_bytes)
    advance = progress.advance if progress is not None else None
    snapshot = directory / manifest.database.file
    catalogue = None
    why = not_a_regular_file(directory, manifest.database.file)
    if why is not None and why != "is missing":  # never read through a link
        damage.append(f"the database snapshot {manifest.database.file} {why}")
    else:
        catalogue = _check_snapshot(snapshot, manifest, damage, advance)
    files = _check_files(directory, manifest, damage, advance)
    if progress is not None:
        progress.finish()
    if catalogue is not None:
        _check_catalogue(catalogue, manifest, files, damage)
    listed = [f"{p.sentence} (found when the backup was taken)" for p in manifest.problems]
    return Verification(manifest, damage, listed)


def _check_snapshot(
    snapshot: Path,
    manifest: Manifest,
    damage: list[str],
    advance: Callable[[int], None] | None,
) -> Catalogue | None:
    """Re-hash the snapshot and read it; its catalogue, or None where it is damaged."""
    try:
        size, sha256 = stream_file(snapshot, advance=advance, nofollow=True)
    except FileNotFoundError:
        damage.append(f"the database snapshot {manifest.database.file} is missing")
        return None
    except OSError as err:
        damage.append(f"cannot read {manifest.database.file}: {err.strerror or err}")
        return None
    if (size, sha256) != (manifest.database.size_bytes, manifest.database.sha256):
        damage.append(
            _changed(
                f"the database snapshot {manifest.database.file}",
                size,
                sha256,
                manifest.database.size_bytes,
                manifest.database.sha256,
            )
        )
    return _read_snapshot(snapshot, manifest, damage)


def _read_snapshot(snapshot: Path, manifest: Manifest, damage: list[str]) -> Catalogue | None:
    name = manifest.database.file
    if manifest.database.kind == "sqlite":
        try:
            conn = open_sqlite_snapshot(snapshot)
            try:
                found = [str(r[0]) for r in conn.execute("PRAGMA integrity_check").fetchall()]
                if found != ["ok"]:
                    damage.append(
                        f"the database snapshot {name} fails SQLite's integrity check "
                        f"({len(found)} finding(s), first: {found[0]})"
                    )
                    return None
                return sqlite_catalogue(conn)
            finally:
                conn.close()
        except sqlite3.Error as err:
            damage.append(f"the database snapshot {name} cannot be read by SQLite: {err}")
            return None
    try:
        list_dump(snapshot)
        return dump_catalogue(snapshot)
    except MissingToolError:
        raise
    except BackupError as err:
        damage.append(f"the database snapshot {name} is damaged: {err}")
        return None


def _check_files(
    directory: Path,
    manifest: Manifest,
    damage: list[str],
    advance: Callable[[int], None] | None,
) -> dict[str, str]:
    """Re-hash every file of the manifest; returns the SHA-256 of those that are whole."""
    whole: dict[str, str] = {}
    for entry in manifest.files:
        path = directory / entry.path
        why = not_a_regular_file(directory, entry.path)
        if why is not None and why != "is missing":
            damage.append(f"{entry.path} ({entry.belongs_to}) {why}")
            continue
        try:
            size, sha256 = stream_file(path, advance=advance, nofollow=True)
        except FileNotFoundError:
            damage.append(f"{entry.path} ({entry.belongs_to}) is missing from the backup")
            continue
        except OSError as err:
            damage.append(f"{entry.path} ({entry.belongs_to}) cannot be read: {err.strerror}")
            continue
        if (size, sha256) != (entry.size_bytes, entry.sha256):
            damage.append(
                _changed(
                    f"{entry.path} ({entry.belongs_to})",
                    size,
                    sha256,
                    entry.size_bytes,
                    entry.sha256,
                )
            )
            continue
        whole[entry.path] = sha256
    return whole


def _check_catalogue(
    catalogue: Catalogue, manifest: Manifest, whole: dict[str, str], damage: list[str]
) -> None:
    name = manifest.database.file
    if catalogue.revision != manifest.database.alembic_revision:
        damage.append(
            f"the database snapshot {name} is at Alembic revision {catalogue.revision} but the "
            f"manifest says {manifest.database.alembic_revision}"
        )
    for table, count in sorted(manifest.row_counts.items()):
        found = catalogue.row_counts.get(table)
        if found != count:
            damage.append(
                f"the database snapshot {name} holds {found if found is not None else 'no'} "
                f"rows of {table} but the manifest says {count}"
            )
    listed = {p.path for p in manifest.problems}
    left_out = {(o.path, o.belongs_to) for o in manifest.left_out}
    in_manifest = {f.path for f in manifest.files}
    for ref in catalogue.files:
        path = ref.backup_path
        if path in listed:
            continue  # said once, as the manifest lists it
        if (path, ref.belongs_to) in left_out:
            continue  # no problem: a rendering (a cache), a recording deleted meanwhile
        if path not in in_manifest:
            damage.append(f"{ref.belongs_to}'s file {path} is not in the backup")
        elif path in whole and ref.sha256 is not None and whole[path] != ref.sha256:
            damage.append(
                f"{path} ({ref.belongs_to}) has SHA-256 {_short(whole[path])} but its row says "
                f"{_short(ref.sha256)}"
            )
