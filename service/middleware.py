"""ASGI middleware: a request-body cap (413) and one JSON access-log line per request."""

from __future__ import annotations

import json
import logging
import time
import uuid

__all__ = ["BodyLimitMiddleware", "AccessLogMiddleware"]

logger = logging.getLogger("struct2hair.api")


async def _send_json(send, status: int, body: dict) -> None:
    payload = json.dumps(body).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(payload)).encode()),
                            (b"connection", b"close")]})
    await send({"type": "http.response.body", "body": payload})


class BodyLimitMiddleware:
    """Refuse request bodies over ``max_bytes`` with 413, without reading past the cap.

    A declared ``Content-Length`` over the cap is refused before any byte is read; a
    chunked body is read up to the cap and refused as soon as it goes over. Bodies under
    the cap are buffered (at most ``max_bytes``) and replayed to the application.
    """

    def __init__(self, app, max_bytes: int):
        self.app = app
        self.max_bytes = int(max_bytes)

    def _too_large(self, received: int | None = None) -> dict:
        what = f"{received:,}-byte" if received is not None else "request"
        return {"error": {"code": "upload_too_large",
                          "message": f"the {what} body is over the limit of "
                                     f"{self.max_bytes:,} bytes",
                          "details": {"max_bytes": self.max_bytes}}}

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope["method"] in ("GET", "HEAD", "OPTIONS"):
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        declared = headers.get(b"content-length")
        if declared is not None:
            try:
                length = int(declared)
            except ValueError:
                await _send_json(send, 400, {"error": {"code": "bad_request", "message":
                                                       "Content-Length is not a number"}})
                return
            if length > self.max_bytes:
                await _send_json(send, 413, self._too_large(length))
                return
        chunks, total = [], 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            body = message.get("body", b"")
            total += len(body)
            if total > self.max_bytes:
                await _send_json(send, 413, self._too_large())
                return
            chunks.append(body)
            if not message.get("more_body", False):
                break
        replay = [{"type": "http.request", "body": b"".join(chunks), "more_body": False}]

        async def replay_receive():
            if replay:
                return replay.pop()
            return await receive()

        await self.app(scope, replay_receive, send)


class AccessLogMiddleware:
    """Log method, path, status and duration of each request (JSON via the log handler)."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        start = time.perf_counter()
        request_id = uuid.uuid4().hex[:12]
        status = {"code": 500}

        async def send_wrapper(message):
            if message["type"] == "http.response.start":
                status["code"] = message["status"]
                message.setdefault("headers", [])
                message["headers"] = [*message["headers"], (b"x-request-id", request_id.encode())]
            await send(message)

        try:
            await self.app(scope, receive, send_wrapper)
        finally:
            logger.info("request", extra={
                "request_id": request_id, "method": scope["method"], "path": scope["path"],
                "status": status["code"],
                "duration_ms": round(1000 * (time.perf_counter() - start), 2)})
