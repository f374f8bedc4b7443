"""HTTP errors of the API: every 4xx/5xx body is ``{"error": {code, message, details}}``."""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from struct2hair.errors import Struct2HairError

__all__ = ["ApiError", "STATUS_OF_CODE", "install_error_handlers", "error_response"]

logger = logging.getLogger("struct2hair.api")

#: HTTP status of each library error code raised while validating a request.
STATUS_OF_CODE = {
    "image_too_large": 413,
    "upload_too_large": 413,
    "unknown_job": 404,
    "unknown_source": 404,
    "duplicate_source": 409,
    "job_not_ready": 409,
    "job_finished": 409,
    "job_cancelling": 409,
    "idempotency_conflict": 409,
    "too_many_jobs": 429,
    "rate_limited": 429,
}


class ApiError(Exception):
    """An error answer: HTTP status, stable code and message."""

    def __init__(self, status: int, code: str, message: str, details=None, headers=None):
        super().__init__(message)
        self.status, self.code, self.message = status, code, message
        self.details = details
        self.headers = headers


def error_response(status: int, code: str, message: str, details=None,
                   headers=None) -> JSONResponse:
    body = {"error": {"code": code, "message": message}}
    if details is not None:
        body["error"]["details"] = details
    return JSONResponse(body, status_code=status, headers=headers)


def _clean_validation_errors(errors) -> list[dict]:
    out = []
    for err in errors:
        out.append({"loc": [str(p) for p in err.get("loc", ())], "msg": str(err.get("msg")),
                    "type": str(err.get("type"))})
    return out


def install_error_handlers(app: FastAPI) -> None:
    """JSON error bodies for API errors, library errors, validation errors and bugs."""

    @app.exception_handler(ApiError)
    async def _api_error(_request: Request, exc: ApiError):
        return error_response(exc.status, exc.code, exc.message, exc.details, exc.headers)

    @app.exception_handler(Struct2HairError)
    async def _library_error(_request: Request, exc: Struct2HairError):
        retry_after = getattr(exc, "retry_after", None)  # db.errors.QuotaExceeded
        headers = {"Retry-After": str(retry_after)} if retry_after is not None else None
        return error_response(STATUS_OF_CODE.get(exc.code, 422), exc.code, exc.message,
                              exc.details or None, headers)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(_request: Request, exc: RequestValidationError):
        details = _clean_validation_errors(exc.errors())
        first = details[0] if details else {"loc": [], "msg": "invalid request"}
        where = ".".join(p for p in first["loc"] if p not in ("body",)) or "request"
        return error_response(422, "invalid_request", f"{where}: {first['msg']}", details)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(_request: Request, exc: StarletteHTTPException):
        codes = {401: "unauthorized", 403: "forbidden", 404: "not_found",
                 405: "method_not_allowed", 413: "upload_too_large"}
        return error_response(exc.status_code, codes.get(exc.status_code, "http_error"),
                              str(exc.detail), headers=getattr(exc, "headers", None))

    @app.exception_handler(Exception)
    async def _bug(request: Request, exc: Exception):
        logger.exception("unhandled error", extra={"path": request.url.path})
        return error_response(500, "internal_error", "internal server error")
