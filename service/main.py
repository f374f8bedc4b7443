"""The FastAPI application: ``create_app()`` (uvicorn factory ``service.main:create_app``).

On start the app migrates the database (Alembic), seeds an empty CHS index in the
background (``/readyz`` says when it is there), and, when no API key is configured,
generates one admin key and prints it rather than running open.
"""

from __future__ import annotations

import logging
import secrets
import sys
import threading
from contextlib import asynccontextmanager
from functools import lru_cache
from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

from db.chs_store import seed_chs
from db.engine import Database
from db.logs import configure_logging
from db.settings import Settings, get_settings

from .deps import KeyTable, parse_keys
from .errors import install_error_handlers
from .middleware import AccessLogMiddleware, BodyLimitMiddleware
from .routers import admin, hairstyles, health, jobs, metrics

__all__ = ["create_app", "STATIC_DIR"]

logger = logging.getLogger("struct2hair.api")
STATIC_DIR = Path(__file__).resolve().parent / "static"


def _keys(settings: Settings) -> KeyTable:
    user, admin = list(settings.api_keys), list(settings.admin_keys)
    if not user and not admin:
        generated = secrets.token_urlsafe(24)
        admin = [generated]
        # Printed (not only logged) so that the operator of the embedded default sees it.
        print(f"struct2hair: no API key configured (STRUCT2HAIR_API_KEYS / "
              f"STRUCT2HAIR_ADMIN_KEYS); generated admin key for this run: {generated}",
              file=sys.stderr, flush=True)
    return parse_keys(user, admin)


def _head_loader(settings: Settings):
    @lru_cache(maxsize=1)
    def head():
        from struct2hair.head import load_head, standard_head

        return load_head(settings.head_dir) if settings.head_dir else standard_head()

    return head


def create_app(settings: Settings | None = None, *, seed: bool = True) -> FastAPI:
    """Build the API application.

    Parameters
    ----------
    settings : Settings, optional
        Default: from the environment.
    seed : bool
        Seed an empty CHS index on start, or replace the library hairstyles of one seeded
        from an older default library (in a background thread; ``db.chs_store.seed_chs``).

    Returns
    -------
    fastapi.FastAPI
    """
    settings = settings or get_settings()
    configure_logging(settings.log_level)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        database = Database(settings.database_url)
        app.state.db = database
        seeder = None
        if seed:
            seeder = threading.Thread(
                target=_seed, args=(database, settings), name="chs-seed", daemon=True)
            seeder.start()
        stopping = threading.Event()
        purger = threading.Thread(target=_purge_loop, args=(database, settings, stopping),
                                  name="retention-purge", daemon=True)
        purger.start()
        try:
            yield
        finally:
            stopping.set()
            purger.join(timeout=2)
            _end_seeding_processes()
            database.dispose()

    app = FastAPI(
        title="Struct2Hair",
        version=_version(),
        summary="A full-head 3D strand hairstyle from one portrait (jobs API).",
        lifespan=lifespan,
        docs_url="/docs",
        openapi_url="/openapi.json",
    )
    app.state.settings = settings
    app.state.keys = _keys(settings)
    app.state.head = _head_loader(settings)
    install_error_handlers(app)
    app.include_router(jobs.router)
    app.include_router(hairstyles.router)
    app.include_router(admin.router)
    app.include_router(health.router)
    app.include_router(metrics.router)

    @app.get("/", include_in_schema=False)
    def demo_page() -> FileResponse:
        return FileResponse(STATIC_DIR / "index.html", media_type="text/html")

    app.mount("/static", StaticFiles(directory=STATIC_DIR, check_dir=False), name="static")
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_upload_bytes)
    app.add_middleware(AccessLogMiddleware)
    return app


def _end_seeding_processes() -> None:
    """Kill the process pool of a CHS build still running in the seeding thread.

    The thread is a daemon and dies with the process; its pool's processes would not.
    """
    import multiprocessing

    for child in multiprocessing.active_children():
        child.kill()


def _purge_loop(database: Database, settings: Settings, stopping: threading.Event) -> None:
    """Apply the retention settings every ``purge_seconds`` (every node does; it is safe)."""
    from db.jobs import purge_expired

    while not stopping.wait(settings.purge_seconds):
        try:
            removed = purge_expired(database, upload_ttl=settings.upload_ttl,
                                    result_ttl=settings.result_ttl)
            if any(removed.values()):
                logger.info("retention purge", extra=removed)
        except Exception:
            logger.warning("retention purge failed", exc_info=True)


def _seed(database: Database, settings: Settings) -> None:
    try:
        version = seed_chs(database, seed_path=settings.chs_seed_path,
                           progress=lambda stage, fraction: logger.info(
                               "%s: %.0f%%", stage, 100 * fraction))
        logger.info("CHS index ready", extra={"chs_version": version})
    except Exception:
        logger.exception("seeding the CHS index failed")


def _version() -> str:
    try:
        from struct2hair import __version__

        return __version__
    except Exception:  # pragma: no cover
        return "0"
