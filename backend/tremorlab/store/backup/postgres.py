"""PostgreSQL's own tools for backups: ``pg_dump``, ``pg_restore``, and reading a dump's data.

``pg_dump --format=custom`` is PostgreSQL's supported way to take a consistent copy of a live
database; writing one by hand (COPY of each table) would lose sequences, constraints and
indexes. The tools are run with the installation's URL turned into a libpq one (the password
in ``PGPASSWORD``, not on the command line, where ``ps`` would show it). Only the installation's
schema (its ``current_schema()``) is dumped and restored: servers on other schemas of the same
database are other installations.
"""

import os
import re
import shutil
import subprocess
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Literal

from sqlalchemy.engine import URL

from tremorlab.store.backup.catalogue import TABLES, Catalogue, catalogue_from_rows
from tremorlab.store.errors import BackupError

__all__ = ["MissingToolError", "dump_catalogue", "dump_database", "list_dump", "restore_dump"]

Tool = Literal["pg_dump", "pg_restore"]
# COPY schema.table (col, ...) FROM stdin; (names quoted where they need it)
_COPY = re.compile(
    r'^COPY (?:"(?:[^"]|"")*"|[^\s."]+)\.("(?:[^"]|"")*"|[^\s(]+) \((.*)\) FROM stdin;$'
)
_ESCAPES = {"b": "\b", "f": "\f", "n": "\n", "r": "\r", "t": "\t", "v": "\v"}


class MissingToolError(BackupError):
    """pg_dump or pg_restore is not installed (the sentence says what to install)."""


def _tool(name: Tool) -> str:
    found = shutil.which(name)
    if found is None:
        raise MissingToolError(
            f"{name} is not installed: install PostgreSQL's client programs, of the server's "
            "major version or newer (Debian and Ubuntu: apt-get install postgresql-client), "
            "to back up or restore a PostgreSQL database"
        )
    return found


def _libpq(url: URL) -> tuple[str, dict[str, str]]:
    """``url`` as a libpq connection URI without its password, and the environment that
    gives the password (``PGPASSWORD``) to the tool."""
    env = dict(os.environ)
    if url.password is not None:
        env["PGPASSWORD"] = str(url.password)
    env.setdefault("PGCONNECT_TIMEOUT", "10")
    plain = url._replace(drivername="postgresql", password=None)
    return plain.render_as_string(hide_password=False), env


def _quoted(schema: str) -> str:
    """A schema name as a pg_dump pattern that matches it alone (no wildcards, case kept)."""
    return '"' + schema.replace('"', '""') + '"'


def _run(args: Sequence[str], env: dict[str, str] | None, what: str) -> None:
    done = subprocess.run(args, env=env, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        lines = [line for line in done.stderr.strip().splitlines() if line.strip()]
        why = lines[0] if lines else f"exit status {done.returncode}"
        raise BackupError(f"{what} failed: {why.removeprefix(f'{Path(args[0]).name}: ')}")


def dump_database(url: URL, *, schema: str, snapshot: str, out: Path) -> None:
    """``pg_dump --format=custom`` of ``schema`` as seen by the exported ``snapshot`` (the
    transaction that exported it must stay open until this returns).

    Raises
    ------
    BackupError
        pg_dump is missing or fails (its first line of error said).
    """
    conninfo, env = _libpq(url)
    args = [_tool("pg_dump"), "--format=custom", "--no-password", f"--snapshot={snapshot}"]
    args += [f"--schema={_quoted(schema)}", f"--file={out}", conninfo]
    _run(args, env, "pg_dump")


def list_dump(path: Path) -> None:
    """Check that ``pg_restore --list`` reads the archive ``path``.

    Raises
    ------
    BackupError
        pg_restore is missing or cannot read it.
    """
    _run([_tool("pg_restore"), "--list", str(path)], None, f"pg_restore --list of {path.name}")


def restore_dump(url: URL, path: Path, *, schema: str) -> None:
    """``pg_restore`` the archive into ``schema`` of the (empty) database at ``url``, in one
    transaction: all of it or nothing. Objects are owned by the connecting role (a backup
    taken elsewhere names roles this server may not have).

    ``--schema`` also leaves out the archive's ``CREATE SCHEMA``: the schema exists already
    (it is the connection's ``current_schema()``; ``public`` always does).
    """
    conninfo, env = _libpq(url)
    args = [_tool("pg_restore"), "--single-transaction", "--no-owner", "--no-privileges"]
    args += ["--no-password", f"--schema={schema}", f"--dbname={conninfo}", str(path)]
    _run(args, env, "pg_restore")


def _field(raw: str) -> str | None:
    """A field of COPY's text format, decoded (``\\N`` is NULL)."""
    if raw == "\\N":
        return None
    if "\\" not in raw:
        return raw
    out: list[str] = []
    i = 0
    while i < len(raw):
        c = raw[i]
        if c != "\\" or i + 1 == len(raw):
            out.append(c)
            i += 1
            continue
        nxt = raw[i + 1]
        octal = re.match(r"[0-7]{1,3}", raw[i + 1 :])
        hexa = re.match(r"x([0-9a-fA-F]{1,2})", raw[i + 1 :])
        if octal:
            out.append(chr(int(octal.group(0), 8)))
            i += 1 + len(octal.group(0))
        elif hexa:
            out.append(chr(int(hexa.group(1), 16)))
            i += 1 + len(hexa.group(0))
        else:
            out.append(_ESCAPES.get(nxt, nxt))
            i += 2
    return "".join(out)


def _unquote(name: str) -> str:
    name = name.strip()
    if name.startswith('"') and name.endswith('"'):
        return name[1:-1].replace('""', '"')
    return name


def _copy_blocks(lines: Iterator[str]) -> Iterator[tuple[str, list[str], list[list[str | None]]]]:
    """``(table, columns, rows)`` of each COPY block of a data-only SQL script (rows only for
    the tables the catalogue reads; the others' are counted as empty lists of fields)."""
    for line in lines:
        match = _COPY.match(line.rstrip("\n"))
        if match is None:
            continue
        table = _unquote(match.group(1))
        columns = [_unquote(c) for c in match.group(2).split(",")]
        keep = table in ("recordings", "reports", "alembic_version")
        rows: list[list[str | None]] = []
        for row in lines:
            row = row.rstrip("\n")
            if row == "\\.":
                break
            rows.append([_field(f) for f in row.split("\t")] if keep else [])
        yield table, columns, rows


def dump_catalogue(path: Path) -> Catalogue:
    """The catalogue of a ``pg_dump`` archive, read from its table data (``pg_restore
    --data-only`` to a pipe: no database needed).

    Raises
    ------
    BackupError
        pg_restore is missing or cannot read the archive.
    """
    counts: dict[str, int] = {}
    picked: dict[str, list[tuple[str | None, ...]]] = {}
    revision: str | None = None
    wanted = {"recordings": ("id", "path", "sha256"), "reports": ("id", "html_path", "pdf_path")}
    with tempfile.TemporaryFile("w+") as errors:
        with subprocess.Popen(
            [_tool("pg_restore"), "--data-only", "--file=-", str(path)],
            stdout=subprocess.PIPE,
            stderr=errors,
            text=True,
            encoding="utf-8",
            errors="replace",
        ) as proc:
            assert proc.stdout is not None  # stdout=PIPE
            for table, columns, rows in _copy_blocks(iter(proc.stdout)):
                if table in TABLES:
                    counts[table] = len(rows)
                if table == "alembic_version" and rows:
                    revision = rows[0][columns.index("version_num")]
                if table in wanted:
                    at = [columns.index(c) for c in wanted[table]]
                    picked[table] = [tuple(r[i] for i in at) for r in rows]
        if proc.returncode != 0:
            errors.seek(0)
            lines = [line for line in errors.read().splitlines() if line.strip()]
            why = lines[0] if lines else f"exit status {proc.returncode}"
            raise BackupError(f"pg_restore cannot read the data of {path.name}: {why}")
    return catalogue_from_rows(
        revision, counts, picked.get("recordings", []), picked.get("reports", [])
    )
