"""The names of the browser session's cookie, its CSRF header and the stop-key header (shared by
the API's dependencies and by the stop listener, whose process imports this and not the API)."""

__all__ = ["CSRF_COOKIE", "CSRF_HEADER", "SESSION_COOKIE", "STOP_KEY_HEADER"]

SESSION_COOKIE = "tremorlab_session"
CSRF_COOKIE = "tremorlab_csrf"
CSRF_HEADER = "X-CSRF-Token"
# a live session's stop key (POST /live/sessions/{id}/stop-key): its e-stop without a sign-in
STOP_KEY_HEADER = "X-TremorLab-Stop-Key"
