"""The commands that read an installation refuse one that does not exist, creating nothing."""

import os
import secrets
from pathlib import Path
from urllib.parse import quote

import pytest
from sqlalchemy import create_engine, text

from tests.store.dbfixtures import POSTGRES_ENV, postgres_url
from tremorlab.cli import main
from tremorlab.store import open_store
from tremorlab.store.db import NoInstallationError

READERS = [
    ["users", "list"],
    ["tokens", "list"],
    ["tokens", "create", "--user", "ann"],
    ["tokens", "revoke", "1"],
    ["reports", "refresh", "--dry-run"],
]


@pytest.mark.parametrize("argv", READERS, ids=" ".join)
def test_a_mistyped_data_dir_is_refused_and_nothing_made(
    data_dir: Path, argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    # before: `users list` on a mistyped TREMORLAB_DATA_DIR made an empty installation there
    # and listed nothing, as if it had no users
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"tremorlab: there is no TremorLab installation at {data_dir / 'tremorlab.db'}: nothing "
        "was created. Check TREMORLAB_DATA_DIR (or TREMORLAB_DATABASE_URL); an installation "
        "begins with 'tremorlab users create' or 'tremorlab serve'"
    ], err
    assert not data_dir.exists()


def test_an_empty_database_file_is_no_installation(data_dir: Path) -> None:
    data_dir.mkdir()
    (data_dir / "tremorlab.db").touch()
    assert main(["users", "list"]) == 2
    assert (data_dir / "tremorlab.db").stat().st_size == 0  # not set up
    assert sorted(p.name for p in data_dir.iterdir()) == ["tremorlab.db"]


def test_an_installation_lists(data_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["users", "list"]) == 2  # none yet
    capsys.readouterr()
    from tremorlab.config import get_settings

    with open_store(get_settings()):  # set up (as `users create` or `serve` do)
        pass
    assert main(["users", "list"]) == 0
    assert capsys.readouterr().err == ""


@pytest.mark.skipif(postgres_url() is None, reason=f"{POSTGRES_ENV} is not set")
def test_an_empty_postgresql_schema_is_no_installation(tmp_path: Path) -> None:
    from tremorlab.config import Settings

    url = postgres_url()
    assert url is not None
    schema = f"tl_empty_{os.getpid()}_{secrets.token_hex(4)}"
    admin = create_engine(url, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    try:
        sep = "&" if "?" in url else "?"
        in_schema = f"{url}{sep}options={quote(f'-csearch_path={schema}')}"
        with (
            pytest.raises(NoInstallationError, match="^there is no TremorLab installation at"),
            open_store(Settings(data_dir=tmp_path / "d"), url=in_schema, existing=True),
        ):
            pass
        with admin.connect() as conn:
            tables = conn.execute(
                text("SELECT count(*) FROM pg_tables WHERE schemaname = :s"), {"s": schema}
            ).scalar_one()
        assert tables == 0  # nothing migrated
    finally:
        with admin.connect() as conn:
            conn.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()
