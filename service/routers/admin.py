"""``/v1/admin``: the CHS index (append an HSD or a hairstyle, list, remove a source)."""

from __future__ import annotations

import re
from typing import Annotated

from fastapi import APIRouter, File, Form, Request, UploadFile

from db import chs_store
from db.models import CHSState
from struct2hair.errors import FormatError

from ..deps import AdminDep, SessionDep, WriteSessionDep
from ..errors import ApiError
from ..schemas import CHSAppended, CHSSourceView, CHSView, ErrorResponse

__all__ = ["router"]

router = APIRouter(prefix="/v1/admin", tags=["admin"])

_ERRORS = {401: {"model": ErrorResponse}, 403: {"model": ErrorResponse},
           404: {"model": ErrorResponse}, 409: {"model": ErrorResponse},
           422: {"model": ErrorResponse}}
_SOURCE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,99}$")
_DEFAULT_POINTS = 32


@router.post("/hsds", status_code=201, response_model=CHSAppended, responses=_ERRORS,
             summary="Append an HSD (hsd.json) or a hairstyle (.data) to the CHS index")
def append_hsd(
    request: Request,
    session: WriteSessionDep,
    principal: AdminDep,
    file: Annotated[UploadFile, File(description="hsd.json, or a USC-HairSalon .data file")],
    source: Annotated[str | None, Form(description="Source name (default: file stem)")] = None,
    k: Annotated[int, Form(ge=1, le=500, description="Centres of a .data hairstyle")] = 50,
    replace: Annotated[bool, Form(description="Replace a source of the same name")] = False,
) -> CHSAppended:
    """A ``.data`` hairstyle is clustered into ``k`` centres (``build_chs_database``, §3.2)."""
    from struct2hair.chs import build_chs_database
    from struct2hair.formats import strands_from_bytes
    from struct2hair.hsd import HSD

    filename = file.filename or "upload"
    name = source or filename.rsplit("/", 1)[-1].rsplit(".", 1)[0]
    if not _SOURCE_NAME.match(name):
        raise ApiError(422, "invalid_source", f"source name {name!r}: use 1-100 letters, "
                       "digits, '_', '.', '-' (starting with a letter or digit)")
    data = file.file.read()
    if not data:
        raise FormatError(f"{filename} is empty")
    state = session.get(CHSState, 1)
    n_points = state.n_points if state is not None and state.n_points else _DEFAULT_POINTS
    existing = {row.name for row in chs_store.list_sources(session)}
    if name in existing and not replace:
        raise ApiError(409, "duplicate_source", f"source {name!r} is already in the index "
                       "(send replace=true to replace it)")
    # End the read: on SQLite this session's transactions hold the write lock, which the
    # (possibly long) build below must not keep from the workers.
    session.rollback()
    looks_json = filename.lower().endswith(".json") or data.lstrip()[:1] in (b"{", b"[")
    if looks_json:
        part, kind = chs_store.chs_part_from_hsd(HSD.from_json(data), name, n_points), "hsd"
    else:
        strands = strands_from_bytes(data, "data")
        part = build_chs_database([(name, strands)], k=k, m=max(k, 100), n_points=n_points,
                                  progress=False)
        kind = "hairstyle"
    version = chs_store.put_source(session, name, kind, part)
    session.commit()
    return CHSAppended(source=name, kind=kind, n_centres=len(part), version=version)


@router.get("/chs", response_model=CHSView, responses=_ERRORS, summary="The CHS index")
def get_chs(session: SessionDep, principal: AdminDep) -> CHSView:
    rows = chs_store.list_sources(session)
    state = session.get(CHSState, 1)
    return CHSView(
        version=chs_store.chs_version(session), n_sources=len(rows),
        n_centres=sum(r.n_centres for r in rows),
        n_points=state.n_points if state is not None else None,
        library_version=state.library_version if state is not None else None,
        sources=[CHSSourceView(name=r.name, kind=r.kind, n_centres=r.n_centres,
                               created_at=r.created_at) for r in rows])


@router.delete("/chs/{source}", response_model=CHSAppended, responses=_ERRORS,
               summary="Remove a source from the CHS index")
def delete_source(source: str, session: WriteSessionDep,
                  principal: AdminDep) -> CHSAppended:
    rows = {r.name: r for r in chs_store.list_sources(session)}
    if source not in rows:
        raise ApiError(404, "unknown_source", f"source {source!r} is not in the CHS index")
    if len(rows) == 1:
        raise ApiError(409, "last_source", "cannot remove the last source of the CHS index")
    removed = rows[source]
    version = chs_store.remove_source(session, source)
    session.commit()
    return CHSAppended(source=source, kind=removed.kind, n_centres=removed.n_centres,
                       version=int(version))
