"""Security and caching headers on every HTTP answer of the server (a pure ASGI middleware:
WebSockets and streamed bodies pass untouched).

- ``X-Content-Type-Options: nosniff``: a download is never run as a page or a script.
- ``X-Frame-Options: DENY`` and ``Content-Security-Policy: frame-ancestors 'none'``: no other
  site can frame the dashboard (clickjacking of its controls, the e-stop's release included).
- ``Referrer-Policy: same-origin``: no address of a page leaves for another site.
- ``Cache-Control: no-store`` on the API (``/api/``): patient data, reports and recordings are
  not kept in the browser's cache of a shared clinic workstation after the sign-out. The
  dashboard's own files keep their caching.
"""

from typing import Any

__all__ = ["SecurityHeaders"]

_ALWAYS = [
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"DENY"),
    (b"content-security-policy", b"frame-ancestors 'none'"),
    (b"referrer-policy", b"same-origin"),
]
_NO_STORE = (b"cache-control", b"no-store")


class SecurityHeaders:
    def __init__(self, app: Any, *, no_store_prefix: str = "/api/") -> None:
        self.app = app
        self.no_store_prefix = no_store_prefix

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        extra = list(_ALWAYS)
        if scope["path"].startswith(self.no_store_prefix):
            extra.append(_NO_STORE)

        async def with_headers(message: dict[str, Any]) -> None:
            if message["type"] == "http.response.start":
                names = {k.lower() for k, _ in message.get("headers", [])}
                added = [(k, v) for k, v in extra if k not in names]
                message = {**message, "headers": [*message.get("headers", []), *added]}
            await send(message)

        await self.app(scope, receive, with_headers)
