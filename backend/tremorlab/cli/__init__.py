"""The ``tremorlab`` command.

Each sub-command lives in its own module ``tremorlab/cli/<name>.py`` with
``register(subparsers)``; modules are found automatically (no list to edit). This module builds
the parser and maps every :class:`~tremorlab.errors.TremorLabError` to one line on stderr and exit
code 2, so no traceback reaches a user.
"""

import argparse
import sys
from collections.abc import Callable, Sequence

from tremorlab import __version__
from tremorlab.errors import TremorLabError

__all__ = ["PRIVATE_UMASK_BITS", "main", "run"]

PRIVATE_UMASK_BITS = 0o077
"""Added to the umask of the ``tremorlab`` program: every file it writes (the database, the
recordings, the reports, the journals, an export) is its owner's only, the directories it
makes too. They hold patient data; a umask of 022 left them readable by every account of the
machine."""

Handler = Callable[[argparse.Namespace], int]


def _command_modules() -> list[str]:
    """Every ``tremorlab.cli.<name>`` module that defines ``register`` (one per sub-command)."""
    import pkgutil

    import tremorlab.cli as package

    return sorted(
        m.name for m in pkgutil.iter_modules(package.__path__) if not m.name.startswith("_")
    )


def _parser() -> argparse.ArgumentParser:
    import importlib

    parser = argparse.ArgumentParser(
        prog="tremorlab",
        description="Measure and treat pathological tremor: reports, tracking, devices, FES, TMDs.",
    )
    parser.add_argument("--version", action="version", version=f"tremorlab {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in _command_modules():
        module = importlib.import_module(f"tremorlab.cli.{name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def run() -> int:
    """The ``tremorlab`` program: :func:`main` with the umask's group and other bits set
    (:data:`PRIVATE_UMASK_BITS`; inherited by the server's session processes)."""
    import os

    os.umask(os.umask(PRIVATE_UMASK_BITS) | PRIVATE_UMASK_BITS)
    return main()


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (0 ok, 2 bad input, 130 interrupted, 143
    terminated by SIGTERM where the command handles it)."""
    parser = _parser()
    args = parser.parse_args(argv)
    handler: Handler = args.handler
    try:
        return handler(args)
    except TremorLabError as err:
        print(f"tremorlab: {err}", file=sys.stderr)
        return 2
    except FileNotFoundError as err:
        print(f"tremorlab: {err.filename or err}: no such file", file=sys.stderr)
        return 2
    except PermissionError as err:
        print(f"tremorlab: {err.filename or err}: permission denied", file=sys.stderr)
        return 2
    except Exception as err:
        # the database failing under a command (SQLite held by a long write past its busy
        # timeout, a server that went away): one sentence, not the driver's traceback
        # (the failures of the database itself, as the API's 503: another SQLAlchemy error,
        # an IntegrityError or a misuse, is a bug whose traceback must stay)
        if not type(err).__module__.startswith("sqlalchemy"):
            raise
        from tremorlab.errors import first_line
        from tremorlab.store.db import DATABASE_ERRORS

        if not isinstance(err, DATABASE_ERRORS):
            raise
        print(
            f"tremorlab: the database could not be used ({first_line(err)}): another program "
            "may hold it for the moment (a long write); try again",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt as err:
        from tremorlab.cli._common import Terminated

        if isinstance(err, Terminated):  # SIGTERM, where a command handles it as Ctrl-C
            print("tremorlab: terminated", file=sys.stderr)
            return 143
        print("tremorlab: interrupted", file=sys.stderr)
        return 130
