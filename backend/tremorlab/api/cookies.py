"""The names of the browser session's cookie and CSRF header (shared by the API's dependencies and
by the stop listener, whose process imports this and not the API)."""

__all__ = ["CSRF_COOKIE", "CSRF_HEADER", "SESSION_COOKIE"]

SESSION_COOKIE = "tremorlab_session"
CSRF_COOKIE = "tremorlab_csrf"
CSRF_HEADER = "X-CSRF-Token"
