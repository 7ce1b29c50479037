"""The digests that tie a secret to what is kept of it: the SHA-256 an API token or a login
session is stored and looked up by, and the CSRF token bound to a browser session. Standard
library only, so that the stop listener's process can check credentials without importing the
store."""

import hashlib
import hmac

__all__ = ["csrf_matches", "csrf_token", "secret_hash"]


def secret_hash(secret: str) -> str:
    """The SHA-256 (hex) a token or session secret is stored and looked up by."""
    return hashlib.sha256(secret.encode("utf-8")).hexdigest()


def csrf_token(secret_key: str, session_secret: str) -> str:
    """The CSRF token bound to a browser session: ``HMAC-SHA256(secret_key, session_secret)``."""
    return hmac.new(
        secret_key.encode("utf-8"), session_secret.encode("utf-8"), hashlib.sha256
    ).hexdigest()


def csrf_matches(secret_key: str, session_secret: str, presented: str | None) -> bool:
    """Whether ``presented`` is the CSRF token of this session (constant-time comparison)."""
    if not presented:
        return False
    return hmac.compare_digest(csrf_token(secret_key, session_secret), presented)
