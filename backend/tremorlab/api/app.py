"""The FastAPI application factory.

``create_app()`` only builds the app: settings, error handlers, routers, and a lifespan that
opens the store (running the migrations) and closes it. The lifespan is where every long-lived
resource of the server starts and stops, in order, through one ``AsyncExitStack``; a later
piece adds its resource there with one line::

    app.state.live = await stack.enter_async_context(LiveHub(settings))

Routers live in :mod:`tremorlab.api.routes` (one line in ``ROUTERS`` adds one). The dashboard
is served at ``/`` from ``settings.dashboard_dir`` (``frontend/dist``) by one mount after the
routers, so that ``/api``, ``/health`` and ``/docs`` keep precedence. The 3D arm's viser server
(:class:`tremorlab.viz.VizServer`, on its own port) starts and stops in the lifespan.
"""

import asyncio
import logging
from collections.abc import AsyncIterator
from contextlib import AsyncExitStack, asynccontextmanager

from fastapi import FastAPI
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

from tremorlab import __version__
from tremorlab.api import compute
from tremorlab.api.errors import install_error_handlers
from tremorlab.api.headers import SecurityHeaders
from tremorlab.api.limits import RequestLimit, use_worker_threads
from tremorlab.api.live import LiveManager, running_manager
from tremorlab.api.redaction import install_log_redaction
from tremorlab.api.routes import api_router
from tremorlab.api.routes.health import router as health_router
from tremorlab.api.stopauth import StopCredentials
from tremorlab.api.stoplistener import StopListener
from tremorlab.api.throttle import LoginThrottle
from tremorlab.config import Settings, get_settings
from tremorlab.store import Store, open_store
from tremorlab.store.credentials import prepare_password_checks
from tremorlab.store.recordings import sweep_interrupted_uploads
from tremorlab.viz import VizServer

__all__ = ["API_PREFIX", "create_app"]

log = logging.getLogger(__name__)

API_PREFIX = "/api/v1"

_DESCRIPTION = """\
TremorLab's REST API: patients, sessions, trials, recordings (upload, download), spectral
reports (JSON, HTML, PDF), the longitudinal view, users, API tokens and the audit trail.

Authenticate with an API token (`Authorization: Bearer <token>`, from `tremorlab tokens create`)
or, in a browser, with the session cookie set by `POST /api/v1/auth/login` plus its CSRF token
in `X-CSRF-Token` on changes. Errors are `{"detail": "one sentence"}` with a 4xx status (503
while the database is unavailable).
"""


def create_app(settings: Settings | None = None, *, store: Store | None = None) -> FastAPI:
    """Build the TremorLab API.

    Parameters
    ----------
    settings : Settings, optional
        Defaults to :func:`tremorlab.config.get_settings` (the environment).
    store : Store, optional
        An open store to use (tests); by default the lifespan opens one from ``settings``, runs
        the migrations, and closes it at shutdown.
    """
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        async with AsyncExitStack() as stack:
            stack.callback(app.state.stop_credentials.close)
            install_log_redaction()  # after the server configured its logging
            use_worker_threads()  # more than the requests served at once (limits.py)
            if store is None:
                app.state.store = stack.enter_context(open_store(settings))
            _sweep_uploads(app.state.store)
            prepare_password_checks()
            compute.start(settings.report_isolation)  # the report workers, in the background
            # Long-lived resources start here (and stop in reverse order at shutdown).
            app.state.live = stack.enter_context(
                running_manager(
                    app.state.store,
                    settings,
                    asyncio.get_running_loop(),
                    stop_credentials=app.state.stop_credentials,
                )
            )
            app.state.stop_listener = listener = _stop_listener(
                settings, app.state.live, app.state.stop_credentials
            )
            if listener is not None:
                listener.start()  # listening a moment later; until then stops use this port
                stack.callback(listener.stop)
            # The 3D arm follows live sessions, so it stops before them.
            app.state.viz = None
            if settings.viser_enabled:
                viz = VizServer(host=settings.viser_host, port=settings.viser_port)
                app.state.viz = await stack.enter_async_context(viz)
            # First of all at shutdown, before the stop listener goes: no stimulation.
            stack.callback(app.state.live.stop_all_stimulation, "the server is shutting down")
            yield

    app = FastAPI(
        title="TremorLab",
        version=__version__,
        description=_DESCRIPTION,
        lifespan=lifespan,
        openapi_url="/openapi.json",
        docs_url=None,  # _mount_docs: Swagger UI from the dashboard's own files where built
        redoc_url=None,
    )
    app.state.settings = settings
    app.state.stop_credentials = StopCredentials()
    app.state.login_throttle = LoginThrottle(
        max_per_user=settings.login_max_failures,
        max_per_address=settings.login_max_failures_per_address,
        window_s=settings.login_window_s,
    )
    if store is not None:
        app.state.store = store
    install_error_handlers(app)
    app.add_middleware(RequestLimit)  # inside the headers: a waiting request gets them too
    app.add_middleware(SecurityHeaders)
    app.include_router(health_router)
    app.include_router(api_router, prefix=API_PREFIX)
    _mount_docs(app, settings)
    _mount_dashboard(app, settings)
    return app


def _stop_listener(
    settings: Settings, live: LiveManager, credentials: StopCredentials
) -> StopListener | None:
    """The stop listener the settings ask for (none without a port, or with sessions as
    threads of the server: they have no stop sockets)."""
    if not settings.stop_listener_port or live.stop_socket_dir is None:
        return None
    readers = live.reader_priority
    return StopListener(
        host=settings.stop_listener_host or "127.0.0.1",
        port=settings.stop_listener_port,
        socket_dir=live.stop_socket_dir,
        session_secret=settings.session_secret.get_secret_value(),
        # just below the readers: ahead of everything normal, never ahead of the sample work
        # (the stop sockets it talks to are served one above them)
        priority=readers - 1 if readers > 1 else 0,
        credentials=credentials,
        page_port=settings.server_port,
    )


def _sweep_uploads(store: Store) -> None:
    """Remove what uploads interrupted by a crash left behind (before serving any request)."""
    with store.session() as db:
        staged, orphans = sweep_interrupted_uploads(db, store.recordings_dir)
    if staged or orphans:
        log.warning(
            "removed %d interrupted upload(s) from staging and %d unregistered file(s)",
            staged,
            orphans,
        )


_NOT_BUILT = """<!doctype html><html lang="en"><meta charset="utf-8"><title>TremorLab</title>
<p>The TremorLab dashboard is not built. Run <code>make run</code>, or
<code>cd frontend &amp;&amp; npm ci &amp;&amp; npm run build</code>, then reload. The API is at
<a href="/docs">/docs</a>.</p></html>"""


SWAGGER_UI_JS, SWAGGER_UI_CSS, SWAGGER_UI_ICON = (
    "swagger-ui-bundle.js",
    "swagger-ui.css",
    "favicon-32x32.png",
)
"""Swagger UI's files in ``<dashboard_dir>/swagger/`` (the dashboard's build copies them there)."""


def _mount_docs(app: FastAPI, settings: Settings) -> None:
    """The interactive API docs at ``/docs``: Swagger UI from the built dashboard's
    ``swagger/`` (served by its mount at ``/``), so the page works on a network without
    internet access; without a built dashboard, from FastAPI's default CDN."""
    local = settings.dashboard_dir / "swagger"
    names = (SWAGGER_UI_JS, SWAGGER_UI_CSS, SWAGGER_UI_ICON)
    title = f"{app.title} API"
    if (settings.dashboard_dir / "index.html").is_file() and all(
        (local / name).is_file() for name in names
    ):
        page = get_swagger_ui_html(
            openapi_url=str(app.openapi_url),
            title=title,
            swagger_js_url=f"/swagger/{SWAGGER_UI_JS}",
            swagger_css_url=f"/swagger/{SWAGGER_UI_CSS}",
            swagger_favicon_url=f"/swagger/{SWAGGER_UI_ICON}",
        )
    else:
        page = get_swagger_ui_html(openapi_url=str(app.openapi_url), title=title)
    html = bytes(page.body)

    @app.get("/docs", include_in_schema=False)
    def docs() -> HTMLResponse:
        return HTMLResponse(html)


def _mount_dashboard(app: FastAPI, settings: Settings) -> None:
    """The dashboard at ``/`` (after the routers, so ``/api``, ``/health``, ``/docs`` win)."""
    if (settings.dashboard_dir / "index.html").is_file():
        app.mount("/", StaticFiles(directory=settings.dashboard_dir, html=True), name="dashboard")
        return

    @app.get("/", include_in_schema=False, response_class=HTMLResponse)
    def dashboard_not_built() -> str:
        return _NOT_BUILT
