"""FastAPI dependencies: settings, database sessions and API-key authentication."""

from __future__ import annotations

import hashlib
import hmac
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, Header, Request, Security
from fastapi.security import APIKeyHeader
from sqlalchemy.orm import Session

from db.engine import Database

from .errors import ApiError
from .settings import Settings

__all__ = ["Principal", "get_settings_dep", "get_database", "get_session", "require_user",
           "require_admin", "key_hash", "SessionDep", "WriteSessionDep", "UserDep", "AdminDep",
           "IdempotencyKey"]

_api_key_header = APIKeyHeader(name="X-API-Key", auto_error=False,
                               description="A user or admin API key.")


@dataclass(frozen=True)
class Principal:
    """Who is calling: a hash of the key (never the key itself) and whether it is admin."""

    key_hash: str
    admin: bool


def key_hash(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


def _matches(candidate: str, keys: list[str]) -> bool:
    # Compare against every key (no early exit), each in constant time.
    found = False
    for key in keys:
        found |= hmac.compare_digest(candidate.encode(), key.encode())
    return found


def get_settings_dep(request: Request) -> Settings:
    return request.app.state.settings


def get_database(request: Request) -> Database:
    return request.app.state.db


def get_session(database: Annotated[Database, Depends(get_database)]) -> Iterator[Session]:
    with database.sessions() as session:
        yield session


def get_write_session(database: Annotated[Database, Depends(get_database)]
                      ) -> Iterator[Session]:
    """A session for endpoints that write (``BEGIN IMMEDIATE`` on SQLite, see db.engine)."""
    with database.write_sessions() as session:
        yield session


def require_user(request: Request,
                 api_key: Annotated[str | None, Security(_api_key_header)] = None) -> Principal:
    """Any valid key (user or admin); 401 otherwise."""
    keys = request.app.state.keys
    if not api_key:
        raise ApiError(401, "unauthorized", "missing API key: send it in the X-API-Key header",
                       headers={"WWW-Authenticate": "APIKey"})
    if _matches(api_key, keys["admin"]):
        return Principal(key_hash(api_key), True)
    if _matches(api_key, keys["user"]):
        return Principal(key_hash(api_key), False)
    raise ApiError(401, "unauthorized", "invalid API key", headers={"WWW-Authenticate": "APIKey"})


def require_admin(principal: Annotated[Principal, Depends(require_user)]) -> Principal:
    """An admin key; 403 for a valid user key."""
    if not principal.admin:
        raise ApiError(403, "forbidden", "this route needs an admin API key")
    return principal


SessionDep = Annotated[Session, Depends(get_session)]
WriteSessionDep = Annotated[Session, Depends(get_write_session)]
UserDep = Annotated[Principal, Depends(require_user)]
AdminDep = Annotated[Principal, Depends(require_admin)]
#: The optional ``Idempotency-Key`` header of the routes that create jobs.
IdempotencyKey = Annotated[str | None, Header(alias="Idempotency-Key")]
