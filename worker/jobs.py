"""What a worker runs for each kind of job: the real pipeline and the chapter-6 tools.

Each job function takes the claimed job, reads its inputs from the database and returns
a :class:`JobOutput` (strands + HSD); the runner stores it atomically.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from sqlalchemy import select

from db.engine import Database
from db.models import JobInput, JobResult
from db.queue import ClaimedJob

__all__ = ["JobOutput", "run_job", "SERVICE_OPTIONS"]

#: Options the service handles itself; the rest go to ``PipelineOptions``.
SERVICE_OPTIONS = ("callback_url",)

Progress = Callable[[str, float], None]


@dataclass
class JobOutput:
    strands: object
    hsd: object
    camera: dict | None = None
    timings: dict[str, float] = field(default_factory=dict)


def _inputs(db: Database, job_id: str) -> dict[str, bytes]:
    with db.sessions() as session:
        rows = session.scalars(select(JobInput).where(JobInput.job_id == job_id)).all()
        return {row.name: row.data for row in rows}


def _stored_hsd(db: Database, job_id: str):
    from struct2hair.errors import InputError
    from struct2hair.hsd import HSD

    with db.sessions() as session:
        row = session.get(JobResult, job_id)
        if row is None:
            raise InputError(f"job {job_id} has no stored result", code="unknown_job")
        return HSD.from_json(row.hsd_json)


def run_reconstruct(job: ClaimedJob, db: Database, *, chs, head, max_pixels: int,
                    progress: Progress) -> JobOutput:
    """A portrait (+ trimap or mask, camera) to a full hairstyle: ``Pipeline.run``."""
    from struct2hair.camera import AffineCamera
    from struct2hair.errors import InputError
    from struct2hair.image_io import load_mask, load_portrait, load_trimap
    from struct2hair.pipeline import Pipeline, PipelineOptions

    inputs = _inputs(db, job.id)
    if "portrait" not in inputs:
        raise InputError("the job's portrait upload is missing", code="missing_input")
    portrait = load_portrait(inputs["portrait"], max_pixels=max_pixels)
    trimap = load_trimap(inputs["trimap"], portrait.shape[:2]) if "trimap" in inputs else None
    mask = load_mask(inputs["mask"], portrait.shape[:2]) if "mask" in inputs else None
    camera = AffineCamera.from_dict(job.camera) if job.camera else None
    # Options were validated at submission; a stored job whose options no longer validate
    # is an internal fault (retried, then failed as internal_error), not the user's error.
    options = PipelineOptions.model_validate(
        {k: v for k, v in job.options.items() if k not in SERVICE_OPTIONS})
    result = Pipeline(head=head, chs=chs, options=options).run(
        portrait, trimap=trimap, mask=mask, camera=camera, progress=progress)
    camera_json = result.camera.to_dict() if result.camera is not None else None
    return JobOutput(result.strands, result.hsd, camera_json,
                     {k: float(v) for k, v in (result.timings or {}).items()})


def run_blend(job: ClaimedJob, db: Database, *, chs, head, progress: Progress) -> JobOutput:
    """Blend the HSDs of finished jobs into one hairstyle (thesis §6.1)."""
    from struct2hair.applications import blend_hsds
    from struct2hair.diffusion import DiffusionOptions
    from struct2hair.progress import scaled_progress

    timings: dict[str, float] = {}
    progress("load", 0.0)
    t0 = time.perf_counter()
    hsds = [_stored_hsd(db, job_id) for job_id in job.params["jobs"]]
    weights = job.params.get("weights") or [1.0 / len(hsds)] * len(hsds)
    timings["load"] = time.perf_counter() - t0
    progress("blend", 0.1)
    t0 = time.perf_counter()
    options = DiffusionOptions(n_strands=int(job.params["n_strands"]),
                               seed=int(job.params["seed"]))
    hsd, strands = blend_hsds(hsds, weights, head, options,
                              progress=scaled_progress(progress, 0.1, 0.9, stage="blend"))
    timings["blend"] = time.perf_counter() - t0
    progress("blend", 1.0)
    return JobOutput(strands, hsd, None, timings)


def run_edit(job: ClaimedJob, db: Database, *, chs, head, progress: Progress) -> JobOutput:
    """Edit a finished job's HSD (thesis §6.2) and grow the full hairstyle from it."""
    from struct2hair.applications import edit_hsd
    from struct2hair.diffusion import DiffusionOptions, diffuse_hairstyle

    timings: dict[str, float] = {}
    progress("load", 0.0)
    t0 = time.perf_counter()
    source = _stored_hsd(db, job.params["job"])
    timings["load"] = time.perf_counter() - t0
    progress("edit", 0.1)
    t0 = time.perf_counter()
    edited = edit_hsd(source, cut=job.params.get("cut"), extend=job.params.get("extend"),
                      curl=job.params.get("curl"), fringe=bool(job.params.get("fringe")),
                      db=chs, head=head, seed=int(job.params["seed"]))
    timings["edit"] = time.perf_counter() - t0
    progress("diffusion", 0.3)
    t0 = time.perf_counter()
    strands = diffuse_hairstyle(edited, head, DiffusionOptions(
        n_strands=int(job.params["n_strands"]), seed=int(job.params["seed"])))
    timings["diffusion"] = time.perf_counter() - t0
    progress("diffusion", 1.0)
    return JobOutput(strands, edited, None, timings)


def run_job(job: ClaimedJob, db: Database, *, chs, head, max_pixels: int,
            progress: Progress) -> JobOutput:
    """Dispatch on the job's kind."""
    if job.kind == "reconstruct":
        return run_reconstruct(job, db, chs=chs, head=head, max_pixels=max_pixels,
                               progress=progress)
    if job.kind == "blend":
        return run_blend(job, db, chs=chs, head=head, progress=progress)
    if job.kind == "edit":
        return run_edit(job, db, chs=chs, head=head, progress=progress)
    raise ValueError(f"unknown job kind {job.kind!r}")
