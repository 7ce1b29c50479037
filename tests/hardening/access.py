"""Which access checks apply to which route: the rules the tests apply and docs/security.md shows.

Every operation of ``app.openapi()`` and the live WebSocket gets the checks its kind calls for:
authenticated routes are refused without credentials and with expired or revoked ones; changes
need the CSRF token with a cookie and are refused to viewers (except stopping stimulation and a
user's own credentials); admin routes are refused to clinicians; routes that name a record by
id answer 404 for an id that does not exist; the upload has its size and file-name checks.
``python -m tests.hardening.access`` rewrites the table in docs/security.md.
"""

import re
import sys
from pathlib import Path
from typing import Any

__all__ = [
    "ADMIN_ONLY",
    "BODY_IDS",
    "CHECKS",
    "OPEN",
    "VIEWER_MAY",
    "WEBSOCKET",
    "checks_for",
    "operations",
    "security_table",
    "write_doc",
]

OPEN = {("GET", "/health"), ("POST", "/api/v1/auth/login")}
VIEWER_MAY = {
    ("POST", "/api/v1/auth/logout"),
    ("POST", "/api/v1/users/me/password"),
    ("DELETE", "/api/v1/tokens/{token_id}"),
    # anyone watching a patient must be able to stop the stimulation
    ("POST", "/api/v1/live/sessions/{session_id}/estop"),
    ("POST", "/api/v1/live/sessions/{session_id}/fes/disable"),
    # and keep the means to when the sign-in ends (a stop key)
    ("POST", "/api/v1/live/sessions/{session_id}/stop-key"),
}
ADMIN_ONLY = {
    ("GET", "/api/v1/users"),
    ("POST", "/api/v1/users"),
    ("GET", "/api/v1/users/{user_id}"),
    ("PATCH", "/api/v1/users/{user_id}"),
    ("GET", "/api/v1/audit"),
}
MISSING = 999_999
"""An id no test record has."""
BODY_IDS: dict[tuple[str, str], dict[str, Any]] = {
    # routes that take the id of another record in their body: a missing one is a 404 too
    ("POST", "/api/v1/sessions"): {"patient_id": MISSING},
    ("POST", "/api/v1/trials"): {"session_id": MISSING, "task": "rest"},
    ("POST", "/api/v1/tokens"): {"user_id": MISSING},
    ("POST", "/api/v1/live/sessions"): {"patient_id": MISSING},
}
UPLOAD = ("POST", "/api/v1/recordings")
WEBSOCKET = ("WS", "/api/v1/live/{session_id}/stream")

CHECKS: dict[str, str] = {
    "open": "answers without authentication",
    "no-auth": "401 without a token or a cookie",
    "expired": "401 with an expired API token and with an expired browser session",
    "revoked": "401 with a revoked API token and with a signed-out browser session",
    "csrf": "403 for a cookie-authenticated change without its CSRF token",
    "viewer-403": "403 for a viewer (viewers only read)",
    "viewer-ok": "allowed to a viewer (stopping stimulation, one's own credentials)",
    "clinician-403": "403 for a clinician (admins only)",
    "404": "404 with one sentence for an id that does not exist",
    "throttle": "429 with Retry-After after repeated failed sign-ins",
    "413": "413 over the size limit (declared, streamed, chunked); nothing left behind",
    "names": "path-like file names (../, absolute, NUL, backslashes) kept as a bare name",
    "cross-site": "a cookie sent from another site's page is refused",
    "503": "503 with Retry-After while the database is unavailable",
}
TESTS: dict[str, str] = {
    "open": "test_access.py::test_open_routes_need_no_credentials",
    "no-auth": "test_access.py::test_no_credentials",
    "expired": "test_access.py::test_expired_credentials",
    "revoked": (
        "test_access.py::test_revoked_credentials, "
        "::test_a_signed_out_session_is_refused_everywhere"
    ),
    "csrf": "test_access.py::test_cookie_changes_without_csrf",
    "viewer-403": "test_access.py::test_viewers_cannot_change_anything",
    "viewer-ok": "test_access.py::test_what_viewers_may_do",
    "clinician-403": "test_access.py::test_clinicians_cannot_do_admin_actions",
    "404": "test_access.py::test_ids_that_do_not_exist",
    "throttle": "test_throttle.py",
    "413": "test_access.py::test_oversize_uploads",
    "names": "test_access.py::test_path_like_file_names",
    "cross-site": "test_access.py::test_the_stream",
    "503": (
        "test_access.py::test_every_route_answers_503_without_a_database, test_database_outage.py"
    ),
}


def operations(app: Any) -> list[tuple[str, str]]:
    """Every (METHOD, path) of the app's OpenAPI, and the WebSocket route."""
    ops = [
        (method.upper(), path) for path, item in app.openapi()["paths"].items() for method in item
    ]
    ops += [("WS", p) for p in websocket_paths(app)]
    return sorted(ops, key=lambda op: (op[1], op[0]))


def websocket_paths(app: Any) -> list[str]:
    """The full paths of the app's WebSocket routes (not in the OpenAPI)."""
    from fastapi.routing import APIWebSocketRoute

    try:  # FastAPI >= 0.16x keeps included routers as contexts
        from fastapi.routing import iter_route_contexts  # type: ignore[attr-defined]
    except ImportError:
        return sorted(r.path for r in app.routes if isinstance(r, APIWebSocketRoute))
    return sorted(
        {c.path for c in iter_route_contexts(app.routes) if isinstance(c.route, APIWebSocketRoute)}
    )


def has_path_id(path: str) -> bool:
    return re.search(r"\{\w+_id\}", path) is not None


def checks_for(method: str, path: str) -> list[str]:
    """The checks that apply to one route, in the order of :data:`CHECKS`."""
    op = (method, path)
    if op == WEBSOCKET:
        return ["no-auth", "expired", "revoked", "cross-site", "404", "503"]
    if op in OPEN:
        return ["open", "throttle", "503"] if path.endswith("/login") else ["open", "503"]
    out = ["no-auth", "expired", "revoked"]
    if method != "GET":
        out.append("csrf")
        out.append("viewer-ok" if op in VIEWER_MAY else "viewer-403")
    if op in ADMIN_ONLY:
        out.append("clinician-403")
    if has_path_id(path) or op in BODY_IDS:
        out.append("404")
    if op == UPLOAD:
        out += ["413", "names"]
    out.append("503")
    return out


def _who(method: str, path: str) -> str:
    op = (method, path)
    if op in OPEN:
        return "anyone"
    if op in ADMIN_ONLY:
        return "admin"
    if op == WEBSOCKET or method == "GET" or op in VIEWER_MAY:
        return "any user"
    return "clinician, admin"


def security_table(app: Any) -> str:
    """The markdown table of every route, who may call it and the checks that cover it."""
    rows = ["| route | who | checked (see the legend) |", "|---|---|---|"]
    for method, path in operations(app):
        checks = ", ".join(checks_for(method, path))
        rows.append(f"| `{method} {path}` | {_who(method, path)} | {checks} |")
    legend = ["", "| check | what the test asserts | test (tests/hardening/) |", "|---|---|---|"]
    legend += [f"| {name} | {text} | `{TESTS[name]}` |" for name, text in CHECKS.items()]
    return "\n".join(rows + legend)


DOC = Path(__file__).resolve().parents[2] / "docs" / "security.md"
START, END = "<!-- routes:start -->", "<!-- routes:end -->"


def doc_section(text: str) -> str:
    """The table as it stands in docs/security.md (between the markers)."""
    if START not in text or END not in text:
        return ""
    return text.split(START, 1)[1].split(END, 1)[0].strip()


def write_doc(app: Any) -> None:
    text = DOC.read_text(encoding="utf-8")
    before, rest = text.split(START, 1)
    _, after = rest.split(END, 1)
    DOC.write_text(f"{before}{START}\n{security_table(app)}\n{END}{after}", encoding="utf-8")


if __name__ == "__main__":
    from tremorlab.api.app import create_app
    from tremorlab.config import Settings

    write_doc(create_app(Settings(data_dir=Path(sys.argv[1] if len(sys.argv) > 1 else "/tmp"))))
    print(f"wrote the route table of {DOC}")
