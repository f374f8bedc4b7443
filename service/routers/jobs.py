"""``/v1/jobs``: submit a portrait, list and poll jobs, download results, cancel or delete.

The routes translate HTTP to calls of :mod:`db.jobs` (which enforces ownership and the
per-tenant limits) and back; a job of another tenant is a 404, as if it did not exist.
"""

from __future__ import annotations

import io
import json
from typing import Annotated, Any

from fastapi import (
    APIRouter,
    BackgroundTasks,
    File,
    Form,
    Query,
    Request,
    Response,
    UploadFile,
)
from fastapi.responses import JSONResponse

from db import jobs as job_store
from db.callbacks import deliver, validate_callback_url
from db.models import JobStatus
from db.results import result_hair_color, result_strands
from struct2hair.errors import CameraError, ImageError, InputError

from ..deps import IdempotencyKey, SessionDep, UserDep, WriteSessionDep
from ..errors import ApiError
from ..schemas import (
    RESULT_FORMATS,
    ErrorResponse,
    JobAccepted,
    JobList,
    JobView,
    ResultFormat,
    job_links,
    job_view,
)

__all__ = ["router", "parse_options", "parse_camera", "accepted", "quota_of",
           "RATE_LIMIT_RESPONSE"]

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])

_ERRORS = {401: {"model": ErrorResponse}, 404: {"model": ErrorResponse},
           409: {"model": ErrorResponse}, 422: {"model": ErrorResponse}}
#: The 429 of the routes that create jobs (per-tenant limits), as OpenAPI shows it.
RATE_LIMIT_RESPONSE = {429: {
    "model": ErrorResponse,
    "description": "The tenant is over its queued-or-running jobs or submissions per "
                   "minute limit (error code too_many_jobs or rate_limited).",
    "headers": {"Retry-After": {"description": "Seconds to wait before trying again.",
                                "schema": {"type": "integer"}}}}}


def quota_of(settings) -> job_store.Quota:
    """The per-tenant limits of the settings."""
    return job_store.Quota(max_active_jobs=settings.max_active_jobs,
                           max_submissions_per_minute=settings.max_submissions_per_minute)


def accepted(response: Response, job, created: bool) -> JobAccepted:
    """The 202 body of a submitted job; sets ``Location`` (and ``Idempotent-Replayed`` when
    an Idempotency-Key retry found the existing job)."""
    response.headers["Location"] = f"/v1/jobs/{job.id}"
    if not created:
        response.headers["Idempotent-Replayed"] = "true"
    return JobAccepted(id=job.id, status=job.status, links=job_links(job.id, False))


def _json_field(text: str | None, name: str) -> Any:
    if text is None or text.strip() == "":
        return None
    try:
        return json.loads(text)
    except ValueError as exc:
        raise ApiError(422, f"invalid_{name}", f"{name} is not valid JSON: {exc}") from None


def parse_options(text: str | None, settings) -> tuple[dict, str | None]:
    """Validate the ``options`` JSON against ``PipelineOptions``: ``(options, callback_url)``."""
    from pydantic import ValidationError

    from struct2hair.pipeline import PipelineOptions

    raw = _json_field(text, "options")
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ApiError(422, "invalid_options", "options must be a JSON object")
    raw = dict(raw)
    callback_url = raw.pop("callback_url", None)
    if callback_url is not None:
        if not isinstance(callback_url, str):
            raise ApiError(422, "invalid_callback", "callback_url must be a string")
        validate_callback_url(callback_url, settings)
    known = set(PipelineOptions.model_fields)
    unknown = sorted(set(raw) - known)
    if unknown:
        raise ApiError(422, "invalid_options", f"unknown options: {', '.join(unknown)} "
                       f"(known: {', '.join(sorted(known | {'callback_url'}))})")
    try:
        options = PipelineOptions.model_validate(raw)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "options"
        raise ApiError(422, "invalid_options", f"options.{where}: {first['msg']}",
                       details=[{"loc": [str(p) for p in e["loc"]], "msg": str(e["msg"])}
                                for e in exc.errors()]) from None
    except InputError as exc:
        raise ApiError(422, "invalid_options", exc.message) from None
    return options.model_dump(mode="json", exclude_unset=True), callback_url


def parse_camera(text: str | None, portrait_shape) -> dict | None:
    """Validate the ``camera`` JSON (``{"P": 2x4, "image_size": [w, h]}``) for this portrait."""
    from struct2hair.camera import AffineCamera

    raw = _json_field(text, "camera")
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise CameraError("camera must be a JSON object {\"P\": [[4], [4]], \"image_size\": "
                          "[w, h]}")
    camera = AffineCamera.from_dict(raw)
    height, width = portrait_shape[:2]
    if camera.image_size is not None and tuple(camera.image_size) != (width, height):
        raise CameraError(f"camera image_size {list(camera.image_size)} does not match the "
                          f"portrait's {width}x{height}")
    return camera.to_dict()


def _read_upload(upload: UploadFile | None) -> bytes | None:
    if upload is None:
        return None
    data = upload.file.read()
    return data


@router.post("", status_code=202, response_model=JobAccepted,
             responses={**_ERRORS, 413: {"model": ErrorResponse}, **RATE_LIMIT_RESPONSE},
             summary="Submit a portrait for reconstruction")
def submit_job(
    request: Request,
    response: Response,
    session: WriteSessionDep,
    principal: UserDep,
    portrait: Annotated[UploadFile, File(description="The portrait (JPEG, PNG...).")],
    trimap: Annotated[UploadFile | None, File(description="Optional hair trimap.")] = None,
    mask: Annotated[UploadFile | None, File(description="Optional hair mask.")] = None,
    camera: Annotated[str | None, Form(description='JSON {"P": 2x4, "image_size": [w, h]}')]
    = None,
    options: Annotated[str | None, Form(description="JSON PipelineOptions + callback_url")]
    = None,
    idempotency_key: IdempotencyKey = None,
) -> JobAccepted:
    """Validate everything now (image header and pixels, trimap size, JSON), queue the job."""
    from struct2hair.image_io import load_mask, load_portrait, load_trimap

    settings = request.app.state.settings
    if trimap is not None and mask is not None:
        raise ApiError(422, "invalid_request", "give a trimap or a mask, not both")
    job_options, callback_url = parse_options(options, settings)
    portrait_bytes = _read_upload(portrait)
    if not portrait_bytes:
        raise ImageError("the portrait file is empty")
    image = load_portrait(portrait_bytes, max_pixels=settings.max_pixels)
    inputs = {"portrait": portrait_bytes}
    for name, upload, loader in (("trimap", trimap, load_trimap), ("mask", mask, load_mask)):
        data = _read_upload(upload)
        if data is not None:
            try:
                loader(data, image.shape[:2], max_pixels=settings.max_pixels)
            except ImageError as exc:
                raise ImageError(f"{name}: {exc.message}", code=exc.code) from None
            inputs[name] = data
    job_camera = parse_camera(camera, image.shape)
    fingerprint = job_store.request_fingerprint(
        "reconstruct", portrait_bytes, inputs.get("trimap"), inputs.get("mask"),
        json.dumps(job_camera, sort_keys=True), json.dumps(job_options, sort_keys=True),
        callback_url)
    job, created = job_store.create_job(
        session, principal.tenant, principal.key_hash, kind="reconstruct",
        options=job_options, params={}, camera=job_camera, callback_url=callback_url,
        inputs=inputs, idempotency_key=idempotency_key, fingerprint=fingerprint,
        max_attempts=settings.max_attempts, quota=quota_of(settings))
    return accepted(response, job, created)


@router.get("", response_model=JobList, responses=_ERRORS, summary="The caller's jobs")
def list_jobs(
    session: SessionDep, principal: UserDep,
    status: Annotated[JobStatus | None, Query(description="Only jobs in this status.")] = None,
    limit: Annotated[int, Query(ge=1, le=200, description="Jobs per page.")] = 50,
    cursor: Annotated[str | None, Query(max_length=512,
                                        description="next_cursor of the previous page.")]
    = None,
) -> JobList:
    """Newest first; an admin key lists every tenant's jobs."""
    rows, next_cursor = job_store.list_jobs(session, principal.scope, status=status,
                                            limit=limit, cursor=cursor)
    return JobList(jobs=[job_view(row) for row in rows], next_cursor=next_cursor)


@router.get("/{job_id}", response_model=JobView, responses=_ERRORS, summary="Job status")
def get_job(job_id: str, session: SessionDep, principal: UserDep) -> JobView:
    return job_view(job_store.get_job(session, job_id, principal.scope))


@router.delete("/{job_id}", response_model=JobView,
               responses={**_ERRORS, 204: {"description": "The finished job and its "
                                                          "portrait, masks and results are "
                                                          "erased."}},
               summary="Cancel a queued or running job; erase a finished one")
def delete_job(request: Request, job_id: str, session: WriteSessionDep,
               principal: UserDep,
               background: BackgroundTasks) -> Response:
    """A queued job ends ``cancelled`` now (200); a running one when its worker ends a
    stage (202). A finished job is erased with its uploads and results (204; then 404)."""
    outcome = job_store.delete_job(session, job_id, principal.scope)
    session.commit()
    if outcome == "erased":
        return Response(status_code=204)
    job = job_store.get_job(session, job_id, principal.scope)
    view = job_view(job)
    if outcome == "cancelled" and job.callback_url:
        # No worker will see this job again: the API sends its end-of-job callback.
        background.add_task(deliver, job.callback_url, view.model_dump(mode="json"),
                            request.app.state.settings)
    return JSONResponse(view.model_dump(mode="json"),
                        status_code=200 if job.status == JobStatus.CANCELLED else 202)


@router.get("/{job_id}/result.cards.glb", responses={**_ERRORS, 200: {"content": {
    "model/gltf-binary": {}}}}, response_class=Response, summary="Hair cards with LODs")
def get_cards(request: Request, job_id: str, session: SessionDep, principal: UserDep,
              head: Annotated[bool, Query(description="Include the head mesh")] = False
              ) -> Response:
    """Textured hair cards (400 / 150 / 60 cards, ``MSFT_lod``) for real-time engines."""
    from struct2hair.cards import build_cards, cards_to_glb

    result = job_store.succeeded_result(session, job_id, principal.scope)
    head_model = request.app.state.head()
    cards = build_cards(result_strands(result), head_model, color=result_hair_color(result))
    data = cards_to_glb(cards, head=head_model if head else None)
    return Response(data, media_type="model/gltf-binary", headers={
        "Content-Disposition": f'attachment; filename="{job_id}.cards.glb"'})


@router.get("/{job_id}/result.{fmt}", responses={**_ERRORS, 200: {"content": {
    "model/gltf-binary": {}, "application/octet-stream": {}, "text/plain": {}}}},
    response_class=Response, summary="The hairstyle in a file format")
def get_result(request: Request, job_id: str, fmt: ResultFormat, session: SessionDep,
               principal: UserDep,
               head: Annotated[bool, Query(description="Include the head mesh (glb, usda)")]
               = True,
               compact: Annotated[bool, Query(description="glb: simplified (0.3 mm), 16-bit "
                                                          "quantised strands")] = False,
               ) -> Response:
    """Produced on request from the stored strands (``.data``, ``.hair``, ``.obj`` ...)."""
    from struct2hair.formats import CONTENT_TYPES, strands_to_bytes

    if fmt not in RESULT_FORMATS:  # pragma: no cover - the path type already checks
        raise ApiError(404, "unknown_format", f"unknown format {fmt!r}")
    result = job_store.succeeded_result(session, job_id, principal.scope)
    head_model = request.app.state.head() if head and fmt in ("glb", "usda") else None
    options = {"compact": True} if compact and fmt == "glb" else {}
    data = strands_to_bytes(result_strands(result), fmt, head=head_model,
                            color=result_hair_color(result), **options)
    return Response(data, media_type=CONTENT_TYPES.get(f".{fmt}", "application/octet-stream"),
                    headers={"Content-Disposition": f'attachment; filename="{job_id}.{fmt}"'})


@router.get("/{job_id}/hsd.json", responses={**_ERRORS, 200: {"content": {
    "application/json": {}}}}, response_class=Response, summary="The job's HSD")
def get_hsd(job_id: str, session: SessionDep, principal: UserDep) -> Response:
    result = job_store.succeeded_result(session, job_id, principal.scope)
    return Response(result.hsd_json, media_type="application/json")


@router.get("/{job_id}/preview.png", responses={**_ERRORS, 200: {"content": {
    "image/png": {}}}}, response_class=Response, summary="Front and side preview")
def get_preview(request: Request, job_id: str, session: SessionDep,
                principal: UserDep) -> Response:
    from PIL import Image

    from struct2hair.render import DEFAULT_HAIR_RGB, front_side_preview

    result = job_store.succeeded_result(session, job_id, principal.scope)
    image = front_side_preview(result_strands(result), request.app.state.head(),
                               hair_color=result_hair_color(result) or DEFAULT_HAIR_RGB)
    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG")
    return Response(buffer.getvalue(), media_type="image/png")
