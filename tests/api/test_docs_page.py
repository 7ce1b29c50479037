"""The interactive API docs at /docs: Swagger UI from the built dashboard's own files, so the
page works on a clinic's network without internet access (before: FastAPI's default, a CDN, and
the page stayed blank there). The real page in Chromium, with every other host blocked:
frontend/e2e/docs.spec.ts."""

import warnings
from pathlib import Path

from tests.api.conftest import make_settings
from tremorlab.api.app import SWAGGER_UI_CSS, SWAGGER_UI_ICON, SWAGGER_UI_JS, create_app
from tremorlab.store import Store

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient


def _dashboard(tmp_path: Path, *, swagger: bool) -> Path:
    root = tmp_path / "dist"
    (root / "swagger").mkdir(parents=True)
    (root / "index.html").write_text("<!doctype html><title>TremorLab</title>")
    if swagger:
        for name in (SWAGGER_UI_JS, SWAGGER_UI_CSS, SWAGGER_UI_ICON):
            (root / "swagger" / name).write_bytes(b"/* " + name.encode() + b" */")
    return root


def _docs(store: Store, dashboard: Path) -> tuple[str, TestClient]:
    app = create_app(make_settings(store, dashboard_dir=dashboard), store=store)
    client = TestClient(app)
    r = client.get("/docs")
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/html")
    return r.text, client


def test_docs_use_the_dashboards_own_swagger_ui(store: Store, tmp_path: Path) -> None:
    page, client = _docs(store, _dashboard(tmp_path, swagger=True))
    assert "cdn.jsdelivr.net" not in page and "fastapi.tiangolo.com" not in page
    for name in (SWAGGER_UI_JS, SWAGGER_UI_CSS, SWAGGER_UI_ICON):
        assert f'"/swagger/{name}"' in page
        r = client.get(f"/swagger/{name}")
        assert r.status_code == 200 and r.content == b"/* " + name.encode() + b" */"
    assert "url: '/openapi.json'" in page
    assert "<title>TremorLab API</title>" in page
    assert client.get("/openapi.json").json()["info"]["title"] == "TremorLab"


def test_without_them_the_docs_fall_back_to_the_cdn(store: Store, tmp_path: Path) -> None:
    # a dashboard built before its build copied Swagger UI, or none at all: the default
    for dashboard in (_dashboard(tmp_path, swagger=False), tmp_path / "none"):
        page, _ = _docs(store, dashboard)
        assert "https://cdn.jsdelivr.net/npm/swagger-ui-dist@5/swagger-ui-bundle.js" in page
        assert "/swagger/" not in page
