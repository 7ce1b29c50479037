"""The one settings class.

Every deployment-level setting lives here and is read from the environment with the prefix
``TREMORLAB_`` (``TREMORLAB_DATA_DIR=/srv/tremor``). No other module reads ``os.environ``.
Per-analysis parameters (window length, bands) are not settings: they travel with each request
(:class:`tremorlab.reports.ReportParams`).
"""

import difflib
import os
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal, Self

from pydantic import Field, SecretStr, ValidationError, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from tremorlab.errors import ConfigError

__all__ = [
    "DEVELOPMENT_SECRET",
    "Settings",
    "get_settings",
    "load_settings",
    "misspelt_setting",
]

MIB = 1024 * 1024
DEVELOPMENT_SECRET = "tremorlab-development-secret-do-not-use-in-production"
_MIN_SECRET_CHARS = 32
_REPO_DASHBOARD = Path(__file__).resolve().parents[2] / "frontend" / "dist"


class Settings(BaseSettings):
    """Deployment settings (environment variables ``TREMORLAB_<NAME>``)."""

    model_config = SettingsConfigDict(env_prefix="TREMORLAB_", extra="ignore")

    data_dir: Path = Field(
        default=Path("sessions"),
        description="Data directory: SQLite database and recordings/ (default ./sessions).",
    )
    max_recording_bytes: int = Field(
        default=200 * MIB,
        gt=0,
        description="Largest recording file accepted by readers and uploads, in bytes.",
    )
    database_url: str | None = Field(
        default=None,
        description=(
            "SQLAlchemy URL of the database; default SQLite at <data_dir>/tremorlab.db. "
            "PostgreSQL: postgresql+psycopg://user@host:5432/db (postgres:// and postgresql:// "
            "are read as psycopg)."
        ),
    )
    database_lock_check_s: float = Field(
        default=10.0,
        gt=0.0,
        le=3600.0,
        description=(
            "How often `tremorlab serve` checks, on PostgreSQL, that it still holds its "
            "database (the advisory lock that keeps a second server off it). A lock lost with "
            "its connection (a PostgreSQL restart, idle_session_timeout) is taken again; if "
            "another server took it meanwhile, this one stops its stimulation and exits."
        ),
    )
    environment: Literal["development", "production"] = Field(
        default="development",
        description="production refuses the development session secret and sets Secure cookies.",
    )
    session_secret: SecretStr = Field(
        default=SecretStr(DEVELOPMENT_SECRET),
        description="Server secret for the CSRF tokens of browser sessions (>= 32 characters).",
    )
    session_ttl_s: int = Field(
        default=8 * 3600,
        ge=60,
        description="Lifetime of a browser login session, s (default 8 h).",
    )
    cookie_secure: bool | None = Field(
        default=None,
        description="Mark cookies Secure (HTTPS only); default: true in production only.",
    )
    live_isolation: Literal["process", "thread"] = Field(
        default="process",
        description=(
            "Run each live session in its own process (its own interpreter: no session waits "
            "for another's, or for the API) or as threads of the server process."
        ),
    )
    live_realtime_priority: int = Field(
        default=10,
        ge=0,
        le=97,
        description=(
            "SCHED_FIFO priority of each live session's per-sample thread (frame -> tracker -> "
            "controller -> safety), with its stop paths one above; 0: the normal scheduler. It "
            "needs root, CAP_SYS_NICE or an RLIMIT_RTPRIO of at least the priority + 1; without "
            "them sessions run normally and their status says why; not used with "
            "live_isolation=thread. In bench/live.py on 2 cores (4 x 1 kHz and 16 x 100 Hz, "
            "20 viewers) the per-sample p99 was 0.5-1.8 ms in 18 of 18 runs with it, and "
            "1.2-71 ms without, 2 of 18 over 5 ms (docs/benchmarks.md)."
        ),
    )
    report_isolation: Literal["process", "thread"] = Field(
        default="process",
        description=(
            "Compute reports and TMD recommendations in worker processes (the server's event "
            "loop keeps its interpreter) or in the server's worker threads."
        ),
    )
    websocket_compression: bool = Field(
        default=False,
        description=(
            "Compress WebSocket messages (permessage-deflate). Off by default: compressing "
            "every update for every viewer took half of the server's CPU under bench/soak.py; "
            "turn it on for viewers on a slow link."
        ),
    )
    malloc_arena_max: int = Field(
        default=2,
        ge=0,
        le=64,
        description=(
            "glibc malloc arenas for the server and its child processes (0: glibc's default, "
            "up to 8 per core). With the default, the memory the server's threads free stays "
            "spread over many arenas: in 180 s of bench/soak.py the server's RSS grew "
            "+1.71 MiB/min with glibc's default and -0.14 with 2. MALLOC_ARENA_MAX or the "
            "glibc.malloc.arena_max tunable in the environment wins."
        ),
    )
    fes_max_current_ma: float | None = Field(
        default=None,
        gt=0,
        allow_inf_nan=False,
        description=(
            "The site's ceiling on a stimulation channel's current, mA, below the device's own "
            "(a clinical policy; unset: the device's limit, 130 mA on a RehaStim 2). A live "
            "session whose patient configuration asks more is refused in one sentence."
        ),
    )
    fes_max_charge_per_phase_uc: float | None = Field(
        default=None,
        gt=0,
        allow_inf_nan=False,
        description=(
            "The site's ceiling on the charge of one pulse phase, µC (mA × µs / 1000; unset: "
            "none below the device's). The safety layer shortens every pulse to respect it; a "
            "patient configuration whose shortest pulse would carry more is refused."
        ),
    )
    fes_max_frequency_hz: float | None = Field(
        default=None,
        gt=0,
        allow_inf_nan=False,
        description=(
            "The site's ceiling on the stimulation frequency, Hz (unset: the device's range). "
            "A live session that asks more is refused in one sentence, and so is one whose "
            "frequency the stimulator would give above it (a RehaStim 2's 0.5 ms period grid "
            "gives 45.45 Hz for 45)."
        ),
    )
    max_live_sessions: int = Field(
        default=16,
        ge=1,
        le=64,
        description="Live sessions this server runs at once.",
    )
    login_max_failures: int = Field(
        default=5,
        ge=1,
        le=1000,
        description=(
            "Failed sign-ins of one username within login_window_s before its sign-ins are "
            "refused with 429 until the window has passed."
        ),
    )
    login_max_failures_per_address: int = Field(
        default=20,
        ge=1,
        le=100_000,
        description=(
            "Failed sign-ins from one client address (any usernames) within login_window_s "
            "before sign-ins from it are refused with 429."
        ),
    )
    server_port: int | None = Field(
        default=None,
        ge=1,
        le=65535,
        description="The main port: `tremorlab serve` listens on it when no --port is given "
        "(else 8000), and sets it to the port it listens on (the stop listener's CORS answers "
        "are for pages served from it).",
    )
    stop_listener_port: int | None = Field(
        default=None,
        ge=0,
        le=65535,
        description=(
            "TCP port of the stop listener: e-stop and FES disable in a process of their own, "
            "under SCHED_FIFO just below the live readers, so a stop never waits for a busy "
            "server "
            "(docs/live.md). None: `tremorlab serve` uses its own port + 1 and an app embedded "
            "elsewhere (tests) runs none; 0: none."
        ),
    )
    stop_listener_host: str | None = Field(
        default=None,
        max_length=255,
        description="Interface of the stop listener; None: the server's (`serve --host`).",
    )
    stop_auth_wait_s: float = Field(
        default=0.02,
        gt=0.0,
        le=5.0,
        description=(
            "How long an e-stop or FES disable waits for the database to check its credential; "
            "after that, or at once if the database cannot be reached, a credential this "
            "server has verified before is accepted (a stop must work while the database is "
            "down). A credential never seen needs the database."
        ),
    )
    login_window_s: int = Field(
        default=300,
        ge=1,
        le=86_400,
        description="Window of the sign-in throttle, s: failures older than this are forgotten.",
    )

    viser_enabled: bool = Field(
        default=True,
        description="Serve the 3D arm (viser) beside the API; false leaves the 3D views empty.",
    )
    viser_host: str = Field(
        default="127.0.0.1",
        min_length=1,
        description="Interface of the 3D arm's viser server (default 127.0.0.1: this computer "
        "only; it has no authentication of its own).",
    )
    viser_port: int = Field(
        default=8081,
        ge=0,
        le=65535,
        description="TCP port of the 3D arm's viser server (the next free one when taken; 0: "
        "any free port).",
    )
    dashboard_dir: Path = Field(
        default=_REPO_DASHBOARD,
        description="The built dashboard served at / (default: frontend/dist of the source "
        "tree, built by make run and make test).",
    )

    @field_validator("data_dir", mode="before")
    @classmethod
    def _refuse_empty_data_dir(cls, value: Any) -> Any:
        if isinstance(value, str) and not value.strip():  # it became '.', the current directory
            raise ValueError("is empty: unset it for ./sessions, or give a directory")
        return value

    @field_validator("data_dir")
    @classmethod
    def _expand_data_dir(cls, value: Path) -> Path:
        return value.expanduser()

    @field_validator("database_url")
    @classmethod
    def _normalise_database_url(cls, value: str | None) -> str | None:
        if value is None:
            return None
        if not value.strip():
            # present but empty (a compose file's ${DB_URL} unset): it meant SQLite in the data
            # directory without a word, the switch the misspelt-setting check exists to prevent
            raise ValueError(
                "is empty: unset it for SQLite in the data directory, or give a "
                "postgresql+psycopg:// URL"
            )
        url = value.strip()
        for prefix in ("postgres://", "postgresql://"):
            if url.startswith(prefix):
                return "postgresql+psycopg://" + url.removeprefix(prefix)
        if not url.startswith(("sqlite:", "postgresql+psycopg:")):
            scheme = url.split(":")[0]
            raise ValueError(
                f"expected a sqlite:/// or postgresql+psycopg:// URL but found '{scheme}:'"
            )
        return url

    @model_validator(mode="after")
    def _refuse_insecure_secret(self) -> Self:
        if self.environment == "development":
            return self
        secret = self.session_secret.get_secret_value()
        if secret == DEVELOPMENT_SECRET:
            raise ValueError(
                "TREMORLAB_SESSION_SECRET must be set outside development: the built-in "
                "development secret is public"
            )
        if len(secret) < _MIN_SECRET_CHARS:
            raise ValueError(
                f"TREMORLAB_SESSION_SECRET must have at least {_MIN_SECRET_CHARS} characters "
                f"but has {len(secret)}"
            )
        return self

    @property
    def recordings_dir(self) -> Path:
        """Where recording files are stored: ``<data_dir>/recordings``."""
        return self.data_dir / "recordings"

    @property
    def reports_dir(self) -> Path:
        """Where rendered reports (HTML, PDF) are kept: ``<data_dir>/reports``."""
        return self.data_dir / "reports"

    @property
    def resolved_database_url(self) -> str:
        """The database URL to connect to: the setting, else SQLite in the data directory."""
        if self.database_url is not None:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'tremorlab.db').resolve()}"

    @property
    def secure_cookies(self) -> bool:
        """Whether cookies carry the Secure flag."""
        if self.cookie_secure is not None:
            return self.cookie_secure
        return self.environment == "production"


_PREFIX = "TREMORLAB_"


def misspelt_setting(environ: Mapping[str, str]) -> str | None:
    """Why a variable of ``environ`` looks like a misspelt setting (``TREMORLAB_DATABSE_URL``),
    in one sentence naming the one meant; None if none does.

    pydantic-settings ignores a ``TREMORLAB_`` name that is no field, so a typo would leave a
    site's FES ceiling unset or put the server on a new SQLite database instead of PostgreSQL
    without a word. Only a name close to a setting's is refused: other ``TREMORLAB_`` variables
    (the test harness's ``TREMORLAB_TEST_POSTGRES_URL``, ``TREMORLAB_BIN``) are not settings.
    """
    known = sorted(name.upper() for name in Settings.model_fields)
    for variable in sorted(environ):
        name = variable.upper().removeprefix(_PREFIX)
        if not variable.upper().startswith(_PREFIX) or name in known:
            continue
        close = difflib.get_close_matches(name, known, n=1, cutoff=0.8)
        if close:
            return (
                f"{variable}: not a setting; did you mean {_PREFIX}{close[0]}? "
                "(a misspelt setting would be ignored)"
            )
    return None


def load_settings(**overrides: object) -> Settings:
    """Settings from the environment (and ``overrides``), refusals as one :class:`ConfigError`
    (a misspelt ``TREMORLAB_`` variable too: :func:`misspelt_setting`)."""
    misspelt = misspelt_setting(os.environ)
    if misspelt is not None:
        raise ConfigError(misspelt)
    try:
        return Settings(**overrides)  # type: ignore[arg-type]
    except ValidationError as err:
        first = err.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        name = f"TREMORLAB_{where.upper()}: " if where else ""
        message = str(first["msg"]).removeprefix("Value error, ")
        raise ConfigError(f"{name}{message}") from None


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The process-wide settings, read once from the environment.

    Raises
    ------
    ConfigError
        A setting with a refused value (one sentence naming it).
    """
    return load_settings()
