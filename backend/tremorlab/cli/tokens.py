"""``tremorlab tokens``: API tokens for other tools (create prints the token on stdout)."""

import argparse
from typing import Any

from tremorlab.config import get_settings

__all__ = ["register"]


def register(sub: Any) -> None:
    p = sub.add_parser("tokens", help="manage API tokens (create, list, revoke)")
    verbs = p.add_subparsers(dest="verb", metavar="VERB", required=True)
    create = verbs.add_parser("create", help="create a token; prints it (only time it is shown)")
    create.add_argument("--user", required=True, help="the user the token acts as")
    create.add_argument("--label", help="what the token is for")
    create.set_defaults(handler=run_create)
    listing = verbs.add_parser("list", help="list tokens")
    listing.add_argument("--user", help="only this user's tokens")
    listing.set_defaults(handler=run_list)
    revoke = verbs.add_parser("revoke", help="revoke a token by id")
    revoke.add_argument("id", type=int)
    revoke.set_defaults(handler=run_revoke)


def run_create(args: argparse.Namespace) -> int:
    from tremorlab.store import credentials, open_store, users

    with (
        open_store(get_settings(), migrate_older=False, existing=True) as store,
        store.session() as db,
    ):
        user = users.get_user_by_name(db, args.user)
        _token, secret = credentials.create_api_token(db, actor=None, user=user, label=args.label)
    print(secret)
    return 0


def run_list(args: argparse.Namespace) -> int:
    from tremorlab.clock import as_utc, utcnow
    from tremorlab.store import credentials, open_store, users

    with (
        open_store(get_settings(), migrate_older=False, existing=True) as store,
        store.session() as db,
    ):
        user_id = users.get_user_by_name(db, args.user).id if args.user else None
        offset, now = 0, utcnow()
        while True:  # every token, 500 at a time (it stopped at the first 500)
            page = credentials.list_api_tokens(db, user_id=user_id, limit=500, offset=offset)
            for t in page.items:
                expired = t.expires_at is not None and as_utc(t.expires_at) <= now
                state = "revoked" if t.revoked_at else "expired" if expired else "active"
                used = t.last_used_at.isoformat(timespec="seconds") if t.last_used_at else "never"
                print(f"{t.id}\t{t.user.username}\t{t.prefix}...\t{t.label or ''}\t{state}\t{used}")
            offset += len(page.items)
            if offset >= page.total or not page.items:
                break
    return 0


def run_revoke(args: argparse.Namespace) -> int:
    from tremorlab.store import credentials, open_store

    with (
        open_store(get_settings(), migrate_older=False, existing=True) as store,
        store.session() as db,
    ):
        token = credentials.get_api_token(db, args.id)
        credentials.revoke_api_token(db, actor=None, token=token)
        print(f"revoked token {token.id} ({token.prefix}...) of '{token.user.username}'")
    return 0
