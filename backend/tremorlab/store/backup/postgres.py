"""PostgreSQL's own tools for backups: ``pg_dump``, ``pg_restore``, and reading a dump's data.

``pg_dump --format=custom`` is PostgreSQL's supported way to take a consistent copy of a live
database; writing one by hand (COPY of each table) would lose sequences, constraints and
indexes. The tools are run with the installation's URL turned into a libpq keyword/value
connection string (psycopg's ``make_conninfo``, from the URL's parts and its query, as psycopg
itself is given them), any password (of the URL's userinfo or its query) in ``PGPASSWORD``, not
on the command line, where ``ps`` would show it. Only the installation's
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
from urllib.parse import quote

import psycopg
from psycopg.conninfo import make_conninfo
from sqlalchemy import Connection, text
from sqlalchemy.engine import URL

from tremorlab.store.backup.catalogue import TABLES, Catalogue, catalogue_from_rows
from tremorlab.store.errors import BackupError

__all__ = [
    "MissingToolError",
    "dump_catalogue",
    "dump_database",
    "list_dump",
    "quoted_identifier",
    "restore_dump",
    "schema_objects",
    "search_path_query",
]

Tool = Literal["pg_dump", "pg_restore"]
# COPY schema.table (col, ...) FROM stdin; (names quoted where they need it)
_COPY = re.compile(
    r'^COPY (?:"(?:[^"]|"")*"|[^\s."]+)\.("(?:[^"]|"")*"|[^\s(]+) \((.*)\) FROM stdin;$'
)
_ESCAPES = {"b": "\b", "f": "\f", "n": "\n", "r": "\r", "t": "\t", "v": "\v"}


_INSTALL = (
    "install PostgreSQL's client programs of the server's major version or newer (Debian and "
    "Ubuntu: apt-get install postgresql-client)"
)


class MissingToolError(BackupError):
    """pg_dump or pg_restore is not installed (the sentence says what to install)."""


def _tool(name: Tool) -> str:
    found = shutil.which(name)
    if found is None:
        raise MissingToolError(
            f"{name} is not installed: {_INSTALL}, to back up or restore a PostgreSQL database"
        )
    return found


def _libpq(url: URL, *, application_name: str | None = None) -> tuple[str, dict[str, str]]:
    """``url`` as a libpq keyword/value connection string without any password, and the
    environment that gives the password (``PGPASSWORD``) to the tool.

    The query's parameters are libpq's, as SQLAlchemy hands them to psycopg (``options``,
    ``sslmode``, ``host`` for a socket directory; a repeated one, as ``host`` of several
    servers, joined with commas), already decoded: a URL rendered again would write a space as
    ``+``, which libpq reads as a ``+``.

    Raises
    ------
    BackupError
        The query names a parameter libpq does not know.
    """
    params: dict[str, str] = {}
    for key, value in (
        ("host", url.host),
        ("port", None if url.port is None else str(url.port)),
        ("user", url.username),
        ("dbname", url.database),
    ):
        if value:
            params[key] = value
    for key, given in url.query.items():  # as psycopg's dialect does: the query wins
        params[key] = ",".join(given) if isinstance(given, tuple) else str(given)
    if application_name is not None:
        params["application_name"] = application_name
    password = params.pop("password", None)
    if url.password is not None:
        password = str(url.password)
    try:
        conninfo = make_conninfo("", **params)
    except psycopg.ProgrammingError as err:
        raise BackupError(
            f"TREMORLAB_DATABASE_URL cannot be given to pg_dump and pg_restore: {err}"
        ) from None
    env = dict(os.environ)
    if password is not None:
        env["PGPASSWORD"] = password
    env.setdefault("PGCONNECT_TIMEOUT", "10")
    return conninfo, env


def quoted_identifier(name: str) -> str:
    """``name`` as a quoted SQL identifier (``"TL_Site"``: its case kept), which is also a
    pg_dump pattern that matches it alone (no wildcards)."""
    return '"' + name.replace('"', '""') + '"'


_quoted = quoted_identifier
_PLAIN_NAME = re.compile(r"[a-z_][a-z0-9_$]*")


def search_path_query(schema: str) -> str:
    """The query of a URL whose connections use ``schema``: ``?options=-csearch_path%3Dname``,
    the name quoted where an unquoted one would be folded to lower case or split (libpq's
    ``options`` are split at white space, which a backslash escapes)."""
    name = schema if _PLAIN_NAME.fullmatch(schema) else quoted_identifier(schema)
    option = "-csearch_path=" + re.sub(r"([\\\s])", r"\\\1", name)
    return "?options=" + quote(option, safe="")


# what a schema holds, from the catalogues (visible to every role, whatever its privileges,
# unlike information_schema): relations by kind, types that are no relation's row type nor
# another type's array, functions and procedures
_SCHEMA_OBJECTS = """
SELECT 'relkind:' || c.relkind::text, count(*) FROM pg_class c
WHERE c.relnamespace = (SELECT oid FROM pg_namespace WHERE nspname = current_schema())
GROUP BY c.relkind
UNION ALL
SELECT 'type', count(*) FROM pg_type t
WHERE t.typnamespace = (SELECT oid FROM pg_namespace WHERE nspname = current_schema())
AND t.typrelid = 0 AND NOT EXISTS (SELECT 1 FROM pg_type e WHERE e.typarray = t.oid)
UNION ALL
SELECT 'function', count(*) FROM pg_proc p
WHERE p.pronamespace = (SELECT oid FROM pg_namespace WHERE nspname = current_schema())
"""
_RELKINDS = {
    "r": "table",
    "p": "table",
    "f": "foreign table",
    "v": "view",
    "m": "materialized view",
    "S": "sequence",
    "i": "index",
    "I": "index",
    "c": "composite type",
}


def schema_objects(conn: Connection) -> dict[str, int]:
    """What the connection's schema (``current_schema()``) holds: the number of each kind of
    object (``table``, ``sequence``, ``index``, ``type``, ``function``, ...), those it has."""
    found: dict[str, int] = {}
    for key, n in conn.execute(text(_SCHEMA_OBJECTS)).all():
        kind = str(key)
        if kind.startswith("relkind:"):
            kind = _RELKINDS.get(kind.removeprefix("relkind:"), "relation")
        found[kind] = found.get(kind, 0) + int(n)
    return {k: n for k, n in found.items() if n}


def _run(args: Sequence[str], env: dict[str, str] | None, what: str) -> None:
    """Run a PostgreSQL client program; its failure is a :class:`BackupError` (see
    :func:`_failure`)."""
    done = subprocess.run(args, env=env, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise BackupError(_failure(Path(args[0]).name, what, done.stderr, done.returncode))


_VERSIONS = re.compile(r"server version: (\S+); \S+ version: (\S+)")


def _major(version: str) -> int | None:
    digits = re.match(r"\d+", version)
    return int(digits.group()) if digits else None


def _failure(tool: str, what: str, stderr: str, returncode: int) -> str:
    """The sentence of a client program's failure: its first "error:" line (pg_restore begins
    with "while PROCESSING TOC:" and "from TOC entry ...", which said nothing), or its first
    line, with the "detail:" line that follows it. A version mismatch (said by pg_dump 15 as an
    error and a detail, by 13 and 14 as two errors, by 11 and older without "error:") says
    which side is too old and what to do: before, "pg_dump failed: error: aborting because of
    server version mismatch" alone."""
    lines = [
        line.strip().removeprefix(f"{tool}: ")
        for line in stderr.strip().splitlines()
        if line.strip()
    ]
    if not lines:
        return f"{what} failed: exit status {returncode}"
    if any("server version mismatch" in line for line in lines):
        found = next((m for m in map(_VERSIONS.search, lines) if m), None)
        if found is None:
            return f"{what} failed: it is older than the database server; {_INSTALL}"
        server, client = found.groups()
        server_major, client_major = _major(server), _major(client)
        if server_major is not None and client_major is not None and server_major < client_major:
            return (
                f"{what} failed: the database server ({server}) is older than {tool} "
                f"{client} can read; use {tool} of the server's major version"
            )
        return (
            f"{what} failed: {tool} {client} is older than the database server ({server}); "
            f"{_INSTALL}"
        )
    at = next((k for k, line in enumerate(lines) if line.startswith("error:")), 0)
    after = lines[at + 1] if at + 1 < len(lines) else ""
    detail = f" ({after.removeprefix('detail: ')})" if after.startswith("detail: ") else ""
    return f"{what} failed: {lines[at]}{detail}"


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
    args += [f"--schema={_quoted(schema)}", f"--file={out}", f"--dbname={conninfo}"]
    _run(args, env, "pg_dump")


def list_dump(path: Path) -> None:
    """Check that ``pg_restore --list`` reads the archive ``path``.

    Raises
    ------
    BackupError
        pg_restore is missing or cannot read it.
    """
    _run([_tool("pg_restore"), "--list", str(path)], None, f"pg_restore --list of {path.name}")


def restore_dump(url: URL, path: Path, *, schema: str, application_name: str | None = None) -> None:
    """``pg_restore`` the archive into ``schema`` of the (empty) database at ``url``, in one
    transaction: all of it or nothing. Objects are owned by the connecting role (a backup
    taken elsewhere names roles this server may not have).

    ``--schema`` also leaves out the archive's ``CREATE SCHEMA``: the schema exists already
    (it is the connection's ``current_schema()``). ``application_name`` names its connection
    (in ``pg_stat_activity``: whether it still runs, after an interrupt).

    Raises
    ------
    BackupError
        pg_restore is missing, or fails: its first line of error, that nothing was restored
        (its one transaction is rolled back) and what to check.
    """
    conninfo, env = _libpq(url, application_name=application_name)
    args = [_tool("pg_restore"), "--single-transaction", "--no-owner", "--no-privileges"]
    args += ["--no-password", f"--schema={schema}", f"--dbname={conninfo}", str(path)]
    try:
        _run(args, env, "pg_restore")
    except BackupError as err:
        raise BackupError(
            f"{err}: nothing was restored (its one transaction was rolled back); check that "
            f"the schema {_quoted(schema)} is empty and that the role may create in it, and "
            "that pg_restore is of the server's major version or newer, then restore again"
        ) from None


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
