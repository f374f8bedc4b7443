"""Job-end callbacks: allowlisted hosts only, HMAC-SHA256 signed, retried with backoff.

The body is the job's status document (as ``GET /v1/jobs/{id}`` returns it). Headers:
``X-Struct2Hair-Timestamp`` (unix seconds) and ``X-Struct2Hair-Signature:
sha256=<hex>``, the HMAC-SHA256 of ``"<timestamp>." + body`` under the callback secret,
so a receiver can check both origin and freshness.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import logging
import time
from urllib.parse import urlsplit

from struct2hair.errors import InputError

from .settings import Settings

__all__ = ["validate_callback_url", "sign", "verify", "deliver"]

logger = logging.getLogger("struct2hair.callbacks")
SIGNATURE_HEADER = "X-Struct2Hair-Signature"
TIMESTAMP_HEADER = "X-Struct2Hair-Timestamp"


def validate_callback_url(url: str, settings: Settings) -> str:
    """Check that ``url`` is http(s) to an allowlisted host; returns it.

    Raises
    ------
    InputError
        ``invalid_callback`` when the URL is malformed or its host is not allowed
        (no host is allowed unless ``STRUCT2HAIR_CALLBACK_ALLOWED_HOSTS`` names it).
    """
    try:
        parts = urlsplit(url)
        host = parts.hostname
        _ = parts.port
    except ValueError as exc:
        raise InputError(f"callback_url is not a valid URL: {exc}",
                         code="invalid_callback") from exc
    if parts.scheme not in ("http", "https") or not host:
        raise InputError("callback_url must be an http:// or https:// URL with a host",
                         code="invalid_callback")
    allowed = {h.lower() for h in settings.callback_allowed_hosts}
    if host.lower() not in allowed:
        raise InputError(
            f"callback host {host!r} is not on the allowlist "
            f"(STRUCT2HAIR_CALLBACK_ALLOWED_HOSTS: {', '.join(sorted(allowed)) or 'empty'})",
            code="invalid_callback",
        )
    if not settings.callback_secret:
        raise InputError("callbacks need STRUCT2HAIR_CALLBACK_SECRET to sign them",
                         code="invalid_callback")
    return url


def sign(body: bytes, secret: str, timestamp: int) -> str:
    """``sha256=<hex>`` HMAC of ``b"<timestamp>." + body``."""
    digest = hmac.new(secret.encode(), f"{timestamp}.".encode() + body, hashlib.sha256)
    return "sha256=" + digest.hexdigest()


def verify(body: bytes, secret: str, timestamp: str, signature: str) -> bool:
    """Whether ``signature`` signs ``body`` at ``timestamp`` (constant-time comparison)."""
    try:
        expected = sign(body, secret, int(timestamp))
    except ValueError:
        return False
    return hmac.compare_digest(expected, signature)


def deliver(url: str, payload: dict, settings: Settings) -> bool:
    """POST ``payload`` to ``url``, retrying with exponential backoff; whether it landed."""
    import httpx

    try:
        validate_callback_url(url, settings)
    except InputError as exc:
        logger.warning("callback refused", extra={"url": url, "reason": exc.message})
        return False
    body = json.dumps(payload, separators=(",", ":"), sort_keys=True).encode()
    delay = settings.callback_backoff_seconds
    for attempt in range(1, settings.callback_attempts + 1):
        timestamp = int(time.time())
        headers = {"Content-Type": "application/json", TIMESTAMP_HEADER: str(timestamp),
                   SIGNATURE_HEADER: sign(body, settings.callback_secret, timestamp)}
        try:
            response = httpx.post(url, content=body, headers=headers, timeout=10.0)
            if response.status_code < 300:
                logger.info("callback delivered", extra={"url": url, "attempt": attempt,
                                                         "job_id": payload.get("id")})
                return True
            reason = f"HTTP {response.status_code}"
        except httpx.HTTPError as exc:
            reason = f"{type(exc).__name__}: {exc}"
        logger.warning("callback failed", extra={"url": url, "attempt": attempt,
                                                 "reason": reason, "job_id": payload.get("id")})
        if attempt < settings.callback_attempts:
            time.sleep(delay)
            delay *= 2
    return False
