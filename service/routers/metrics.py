"""``/metrics``: Prometheus text exposition, for admin keys only (see :mod:`db.metrics`).

Prometheus sends the key as ``Authorization: Bearer <admin key>`` (``authorization``
in its scrape config); ``X-API-Key`` works too.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header, Request, Response

from db.metrics import CONTENT_TYPE_LATEST, DatabaseCollector, render

from ..deps import require_admin, require_user
from ..schemas import ErrorResponse

__all__ = ["router"]

router = APIRouter(tags=["metrics"])


@router.get("/metrics", response_class=Response, summary="Prometheus metrics (admin)",
            responses={200: {"content": {CONTENT_TYPE_LATEST: {}}},
                       401: {"model": ErrorResponse}, 403: {"model": ErrorResponse}})
def metrics(request: Request,
            x_api_key: Annotated[str | None, Header()] = None,
            authorization: Annotated[str | None, Header()] = None) -> Response:
    key = x_api_key
    if key is None and authorization and authorization.lower().startswith("bearer "):
        key = authorization[7:].strip()
    require_admin(require_user(request, key))
    collector = DatabaseCollector(request.app.state.db, request.app.state.settings
                                  .worker_stale_seconds)
    return Response(render(collector), media_type=CONTENT_TYPE_LATEST)
