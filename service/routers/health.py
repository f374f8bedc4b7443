"""``/healthz`` (the process is up) and ``/readyz`` (it can do work)."""

from __future__ import annotations

import datetime as dt

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse
from sqlalchemy import func, select

from db.chs_store import chs_version
from db.models import CHSSource, WorkerHeartbeat, utcnow

from ..schemas import Health, Ready

__all__ = ["router"]

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health, summary="The process is up")
def healthz() -> Health:
    return Health(status="ok")


@router.get("/readyz", response_model=Ready, responses={503: {"model": Ready}},
            summary="Database reachable, CHS index loaded, a worker alive")
def readyz(request: Request) -> JSONResponse:
    database = request.app.state.db
    settings = request.app.state.settings
    state = Ready(ready=False, database=False, chs_version=0, chs_centres=0, workers=0)
    try:
        with database.sessions() as session:
            state.chs_version = chs_version(session)
            state.chs_centres = int(session.scalar(select(func.coalesce(
                func.sum(CHSSource.n_centres), 0))) or 0)
            since = utcnow() - dt.timedelta(seconds=settings.worker_stale_seconds)
            state.workers = int(session.scalar(select(func.count()).select_from(
                WorkerHeartbeat).where(WorkerHeartbeat.last_seen >= since)) or 0)
        state.database = True
    except Exception:
        state.database = False
    state.ready = state.database and state.chs_centres > 0 and state.workers > 0
    return JSONResponse(state.model_dump(), status_code=200 if state.ready else 503)
