"""The store's settings: database URL, data directory, the session secret outside development."""

from pathlib import Path

import pytest

from tremorlab.config import DEVELOPMENT_SECRET, Settings, load_settings
from tremorlab.errors import ConfigError


def test_the_database_defaults_to_sqlite_in_the_data_directory(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path)
    assert settings.database_url is None
    assert settings.resolved_database_url == f"sqlite:///{tmp_path.resolve() / 'tremorlab.db'}"
    assert settings.recordings_dir == tmp_path / "recordings"
    assert settings.reports_dir == tmp_path / "reports"


@pytest.mark.parametrize(
    ("given", "used"),
    [
        ("postgres://u@db:5432/tl", "postgresql+psycopg://u@db:5432/tl"),
        ("postgresql://u@db/tl", "postgresql+psycopg://u@db/tl"),
        ("postgresql+psycopg://u@db/tl", "postgresql+psycopg://u@db/tl"),
        ("sqlite:////srv/tl.db", "sqlite:////srv/tl.db"),
    ],
)
def test_postgres_urls_are_read_as_psycopg(given: str, used: str) -> None:
    assert Settings(database_url=given).resolved_database_url == used


def test_other_databases_are_refused() -> None:
    with pytest.raises(ConfigError, match="TREMORLAB_DATABASE_URL: expected a sqlite"):
        load_settings(database_url="mysql://u@db/tl")


def test_production_refuses_the_development_secret() -> None:
    assert Settings().session_secret.get_secret_value() == DEVELOPMENT_SECRET
    with pytest.raises(ConfigError, match="TREMORLAB_SESSION_SECRET must be set outside"):
        load_settings(environment="production")
    with pytest.raises(ConfigError, match="at least 32 characters but has 5"):
        load_settings(environment="production", session_secret="short")
    prod = load_settings(environment="production", session_secret="k" * 40)
    assert prod.secure_cookies is True
    assert Settings().secure_cookies is False
    assert Settings(cookie_secure=True).secure_cookies is True


@pytest.mark.parametrize("value", ["inf", "nan", "1e400", "0", "-5"])
def test_a_site_ceiling_that_no_session_could_meet_stops_the_server_from_starting(
    value: str,
) -> None:
    # before, inf and 1e400 were accepted, and every live session was then refused (even one
    # without FES) with a sentence naming an attribute, not the setting
    with pytest.raises(ConfigError, match="^TREMORLAB_FES_MAX_CURRENT_MA: Input should be"):
        load_settings(fes_max_current_ma=value)
    assert load_settings(fes_max_charge_per_phase_uc="4.5").fes_max_charge_per_phase_uc == 4.5


def test_the_sites_frequency_ceiling_is_a_positive_number_of_hz() -> None:
    assert load_settings(fes_max_frequency_hz="45").fes_max_frequency_hz == 45.0
    assert load_settings().fes_max_frequency_hz is None
    with pytest.raises(ConfigError, match="^TREMORLAB_FES_MAX_FREQUENCY_HZ: Input should be"):
        load_settings(fes_max_frequency_hz=0)


@pytest.mark.parametrize(
    ("given", "meant"),
    [
        ("TREMORLAB_FES_MAX_CURENT_MA", "TREMORLAB_FES_MAX_CURRENT_MA"),
        ("TREMORLAB_DATABSE_URL", "TREMORLAB_DATABASE_URL"),
        ("tremorlab_session_secrets", "TREMORLAB_SESSION_SECRET"),
    ],
)
def test_a_misspelt_setting_is_refused_naming_the_one_meant(
    monkeypatch: pytest.MonkeyPatch, given: str, meant: str
) -> None:
    # before, it was ignored without a word: a site's current ceiling left unset, the
    # PostgreSQL database replaced by a new SQLite file in the data directory
    monkeypatch.setenv(given, "40")
    with pytest.raises(ConfigError, match=f"^{given}: not a setting; did you mean {meant}\\?"):
        load_settings()


def test_the_test_harness_variables_are_not_taken_for_misspelt_settings(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    for name in ("TREMORLAB_TEST_POSTGRES_URL", "TREMORLAB_BIN", "TREMORLAB_ATHERIS_RUNS"):
        monkeypatch.setenv(name, "x")
    assert load_settings().database_url is None


@pytest.mark.parametrize(
    ("variable", "message"),
    [
        ("TREMORLAB_DATABASE_URL", "is empty: unset it for SQLite in the data directory"),
        ("TREMORLAB_DATA_DIR", "is empty: unset it for ./sessions"),
    ],
)
def test_a_setting_present_but_empty_is_refused(
    monkeypatch: pytest.MonkeyPatch, variable: str, message: str
) -> None:
    """A compose file's ${DB_URL} unset: an empty database URL meant a new SQLite database in
    the data directory without a word, and an empty data directory the current one."""
    monkeypatch.setenv(variable, "")
    with pytest.raises(ConfigError, match=f"^{variable}: {message}"):
        load_settings()
