"""FastAPI dependencies: settings, database sessions and API-key authentication.

Keys are kept only as SHA-256 hashes (:class:`KeyTable`): a presented key is hashed and
the hash compared, in constant time, with every stored hash. Each key belongs to a
*tenant* (``STRUCT2HAIR_API_KEYS=studio_a:KEY1,studio_b:KEY2``; a bare ``KEY`` is its own
tenant, ``key_<12 hex of its hash>``), which owns the jobs the key creates and is what
logs and metrics name instead of the key.
"""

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
from db.settings import Settings

from .errors import ApiError

__all__ = ["Principal", "KeyTable", "parse_keys", "get_settings_dep", "get_database",
           "get_session", "require_user", "require_admin", "key_hash", "SessionDep",
           "WriteSessionDep", "UserDep", "AdminDep", "IdempotencyKey"]

_api_key_header = APIKeyHeader(name="X-API-Key", auto_error=False,
                               description="A user or admin API key.")


@dataclass(frozen=True)
class Principal:
    """Who is calling: the key's hash (never the key), its tenant, whether it is admin."""

    key_hash: str
    admin: bool
    tenant: str = ""

    @property
    def scope(self) -> str | None:
        """The tenant whose jobs this caller may see; ``None`` (all) for an admin."""
        return None if self.admin else self.tenant


def key_hash(key: str) -> str:
    """The SHA-256 hex digest of a key: what is stored and compared."""
    return hashlib.sha256(key.encode()).hexdigest()


@dataclass(frozen=True)
class _Entry:
    hash: str
    tenant: str
    admin: bool


class KeyTable:
    """The configured keys, hashed, each with its tenant and role."""

    def __init__(self, entries: list[_Entry]):
        self.entries = list(entries)

    def __len__(self) -> int:
        return len(self.entries)

    def lookup(self, key: str) -> Principal | None:
        """The principal of ``key``, or ``None``; every stored hash is compared."""
        candidate = key_hash(key).encode()
        found = None
        for entry in self.entries:  # no early exit: the time does not depend on the match
            if hmac.compare_digest(candidate, entry.hash.encode()):
                found = entry
        if found is None:
            return None
        return Principal(found.hash, found.admin, found.tenant)


def parse_keys(user_keys: list[str], admin_keys: list[str]) -> KeyTable:
    """A :class:`KeyTable` from ``KEY`` / ``tenant:KEY`` items (the keys are hashed here).

    A bare key's tenant is ``key_<first 12 hex of its hash>``; an admin key's default
    name is ``admin``.
    """
    from struct2hair.errors import InputError

    entries = []
    for items, admin in ((user_keys, False), (admin_keys, True)):
        for item in items:
            tenant, sep, key = item.partition(":")
            if not sep:
                tenant, key = "", item
            tenant, key = tenant.strip(), key.strip()
            if not key:
                raise InputError(f"an API key entry has a tenant ({tenant!r}) but no key")
            if len(tenant) > 64:
                raise InputError(f"tenant name {tenant[:20]!r}... is over 64 characters")
            digest = key_hash(key)
            entries.append(_Entry(digest, tenant or ("admin" if admin else f"key_{digest[:12]}"),
                                  admin))
    return KeyTable(entries)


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
    if not api_key:
        raise ApiError(401, "unauthorized", "missing API key: send it in the X-API-Key header",
                       headers={"WWW-Authenticate": "APIKey"})
    principal = request.app.state.keys.lookup(api_key)
    if principal is not None:
        request.state.tenant = principal.tenant  # the access log names the tenant
        return principal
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
