"""``tremorlab users``: create and list users on the command line."""

import argparse
import getpass
import sys
from typing import Any

from tremorlab.config import get_settings
from tremorlab.errors import TremorLabError

__all__ = ["read_password", "register"]


def register(sub: Any) -> None:
    p = sub.add_parser("users", help="manage users (create, list)")
    verbs = p.add_subparsers(dest="verb", metavar="VERB", required=True)
    create = verbs.add_parser("create", help="create a user")
    create.add_argument("name", help="username (2-64 letters, digits, _ . @ -)")
    create.add_argument("--role", choices=("admin", "clinician", "viewer"), required=True)
    create.add_argument(
        "--password-stdin",
        action="store_true",
        help="read the password from the first line of stdin (else prompt on a terminal)",
    )
    create.add_argument("--full-name", help="the user's full name")
    create.set_defaults(handler=run_create)
    listing = verbs.add_parser("list", help="list users")
    listing.set_defaults(handler=run_list)


def read_password(from_stdin: bool) -> str:
    """The new password: the first line of stdin, or typed twice on a terminal."""
    if from_stdin:
        line = sys.stdin.readline()
        return line.rstrip("\r\n")
    if not sys.stdin.isatty():
        raise TremorLabError("give --password-stdin to read the password from a pipe")
    try:
        first = getpass.getpass("Password: ")
        again = getpass.getpass("Again: ")
    except EOFError:  # Ctrl-D at the prompt
        if sys.stderr.isatty():
            print(file=sys.stderr)  # end the prompt's line
        raise TremorLabError("no password given (end of input at the prompt)") from None
    if again != first:
        raise TremorLabError("the two passwords differ")
    return first


def run_create(args: argparse.Namespace) -> int:
    from tremorlab.store import Role, open_store, users

    password = read_password(args.password_stdin)
    with open_store(get_settings(), migrate_older=False) as store, store.session() as db:
        user = users.create_user(
            db,
            actor=None,
            username=args.name,
            password=password,
            role=Role(args.role),
            full_name=args.full_name,
        )
        print(f"created {user.role.value} '{user.username}' (id {user.id})")
    return 0


def run_list(_args: argparse.Namespace) -> int:
    from tremorlab.store import open_store, users

    with (
        open_store(get_settings(), migrate_older=False, existing=True) as store,
        store.session() as db,
    ):
        offset = 0
        while True:
            page = users.list_users(db, limit=500, offset=offset)
            for u in page.items:
                state = "active" if u.is_active else "deactivated"
                print(f"{u.id}\t{u.username}\t{u.role.value}\t{state}")
            offset += len(page.items)
            if offset >= page.total or not page.items:
                break
    return 0
