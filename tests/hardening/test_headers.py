"""Security and caching headers on the server's answers (before: none at all)."""

import pytest

from tests.api.conftest import Actor, TestClient

SECURITY = {
    "x-content-type-options": "nosniff",
    "x-frame-options": "DENY",
    "content-security-policy": "frame-ancestors 'none'",
    "referrer-policy": "same-origin",
}


@pytest.mark.usefixtures("actors")
def test_every_answer_has_the_security_headers_and_the_api_is_not_cached(
    client: TestClient, clinician: Actor
) -> None:
    for path, cached in [
        ("/health", True),
        ("/", True),  # the dashboard's own files keep their caching
        ("/api/v1/patients", False),  # patient data: not left in a shared browser's cache
        ("/api/v1/nothing-here", False),  # an error answer too
    ]:
        r = client.get(path, headers=clinician.headers)
        for name, value in SECURITY.items():
            assert r.headers.get(name) == value, (path, name, dict(r.headers))
        assert (r.headers.get("cache-control") == "no-store") is not cached, path
