"""Struct2Hair REST service: FastAPI app, routers, schemas, settings and the demo page.

``service.main:create_app`` is the uvicorn factory; see ``docs/service.md``.
"""
