"""Shared fixtures: small, fast versions of the heavy objects (head, library, CHS)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh seeded generator per test, so no test depends on which ran before it."""
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def grace_hopper_path() -> Path:
    """A real portrait that ships with matplotlib."""
    import matplotlib

    return Path(matplotlib.get_data_path()) / "sample_data" / "grace_hopper.jpg"


@pytest.fixture(scope="session")
def astronaut() -> np.ndarray:
    """A real portrait that ships with scikit-image, (512, 512, 3) uint8 RGB."""
    from skimage import data

    return data.astronaut()


# --- diffusion ---
def _gravity_hsd(head, n_strokes, *, seed, front_length=0.08, back_length=0.25, n_points=40):
    """A small procedural HSD on ``head``: strokes that leave the scalp along its normal
    and fall under gravity, short at the front (z > 3 cm), long elsewhere, with a
    seeded spread of lengths.  Test input for the diffusion and its applications."""
    from struct2hair.hsd import HSD
    from struct2hair.strands import Strands

    rng = np.random.default_rng(seed)
    idx = rng.choice(len(head.roots), n_strokes, replace=False)
    roots = head.roots[idx].astype(np.float64)
    heading = head.root_normals[idx].astype(np.float64)
    lengths = np.where(roots[:, 2] > 0.03, front_length, back_length)
    lengths = lengths * rng.uniform(0.8, 1.2, n_strokes)
    step = lengths / (n_points - 1)
    nodes = [roots]
    for _ in range(n_points - 1):
        heading = heading + np.array([0.0, -0.15, 0.0])
        heading /= np.linalg.norm(heading, axis=1, keepdims=True)
        nxt = head.push_outside(nodes[-1] + heading * step[:, None], margin=0.003)
        # keep the node spacing (and so the stroke length) after the push
        d = nxt - nodes[-1]
        nodes.append(nodes[-1] + d / np.linalg.norm(d, axis=1, keepdims=True) * step[:, None])
    return HSD(Strands.from_array(np.stack(nodes, axis=1)),
               meta={"source": f"gravity_{seed}"})


@pytest.fixture(scope="session")
def diffusion_head():
    """The standard head with 1,000 roots (the fewest a diffusion grows)."""
    from struct2hair.head import standard_head

    return standard_head(n_roots=1000)


@pytest.fixture(scope="session")
def gravity_hsd_factory():
    """``make(head, n_strokes, seed=..., front_length=..., back_length=...) -> HSD``."""
    return _gravity_hsd


def _one_style_render(head, family, size, *, n_strands, n_points):
    """A one-hairstyle retrieval library of ``family``, the evaluation's front camera at
    ``size`` and the hair region of the hairstyle's render through it."""
    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.render import render_ground_truth
    from struct2hair.retrieval import build_retrieval_library

    library = build_retrieval_library(head, count=1, n_strands=n_strands, n_points=n_points,
                                      families=(family,), progress=False)
    camera = eval_camera(size)
    region = hair_region_mask(render_ground_truth(library.strands(0), camera.P, size,
                                                  head=head).mask)
    return library, camera, region


@pytest.fixture(scope="session")
def one_style_render():
    """``make(head, family, size, n_strands=..., n_points=...) -> (library, camera,
    region)``: a library of one hairstyle, the front camera and its render's region."""
    return _one_style_render


# --- dependencies that must not skip under CI ---
def in_ci() -> bool:
    """Whether this run is CI (``CI`` set, and not ``false`` / ``0``; as scripts/test)."""
    value = os.environ.get("CI", "")
    return value not in ("", "false", "0")


def skip_unless_ci(reason: str) -> None:
    """Skip for a missing external dependency on a developer's machine; under CI, fail.

    A CI run that skips the PostgreSQL or browser tests would report green without
    having run them; ``scripts/test`` installs and starts what they need, so a missing
    one there is an error to fix, not a reason to skip.
    """
    if in_ci():
        pytest.fail(f"{reason} — under CI (CI={os.environ.get('CI')!r}) this test must run, "
                    "not skip; scripts/test installs and starts it", pytrace=False)
    pytest.skip(reason)


# --- service ---
#: Admin connection of the PostgreSQL tests (trust auth as user postgres); override with
#: STRUCT2HAIR_TEST_PG_URL for a server elsewhere.
_PG_ADMIN_URL = os.environ.get("STRUCT2HAIR_TEST_PG_URL",
                               "postgresql://postgres@127.0.0.1:5432/test")


@pytest.fixture(scope="session")
def service_chs_path(tmp_path_factory) -> Path:
    """A small CHS index (.npz): 3 tiny library hairstyles x 12 centres, built once."""
    from struct2hair.chs import build_chs_database
    from struct2hair.head import standard_head
    from struct2hair.library import FAMILIES, generate_hairstyle

    head = standard_head()
    items = [(f"{family}_000", generate_hairstyle(family, head, seed=i, n_strands=300)[0])
             for i, family in enumerate(FAMILIES[:3])]
    chs = build_chs_database(items, k=12, m=24, seed=0, progress=False)
    path = tmp_path_factory.mktemp("service_chs") / "chs_small.npz"
    chs.save(path)
    return path


@pytest.fixture(scope="module")
def client(settings):
    """A TestClient of the app for the requesting module's ``settings`` fixture (CHS seeded).

    Module-scoped and resolved against each service test module's own ``settings``.
    """
    from fastapi.testclient import TestClient

    from db.chs_store import seed_chs
    from db.engine import Database
    from service.main import create_app

    seed_chs(Database(settings.database_url), seed_path=settings.chs_seed_path)
    with TestClient(create_app(settings, seed=False)) as test_client:
        yield test_client


@pytest.fixture(scope="session")
def service_portrait(grace_hopper_path) -> dict:
    """A small real portrait (160x188 PNG) with its hair mask (PNG) and camera (JSON dict).

    The mask and camera come from the library's own automatic stages, computed once, so
    that service jobs can skip them and run in seconds.
    """
    import io

    from PIL import Image

    from struct2hair.camera import camera_from_landmarks
    from struct2hair.hair_region import hair_region
    from struct2hair.head import standard_head
    from struct2hair.landmarks import detect_landmarks

    image = np.asarray(Image.open(grace_hopper_path).convert("RGB").resize((256, 300)))
    # The colour classification alone (refine=False): grace_hopper's cap counts as hair,
    # which leaves the service jobs a mask thick enough to trace (the refined region
    # leaves the cap out, and the grey hair under it is a thin band at 160 px).
    region = hair_region(image, refine=False)
    camera, _ = camera_from_landmarks(detect_landmarks(image), standard_head(),
                                      image_size=(256, 300))

    def png(array) -> bytes:
        buffer = io.BytesIO()
        Image.fromarray(array).save(buffer, format="PNG")
        return buffer.getvalue()

    # Detected at 256x300 (dlib needs a face of ~80 px), served at 160x188 for speed.
    size, scale = (160, 188), 160 / 256
    small = np.asarray(Image.fromarray(image).resize(size, Image.LANCZOS))
    mask = Image.fromarray((np.asarray(region.mask, bool) * 255).astype(np.uint8))
    mask = np.asarray(mask.resize(size, Image.NEAREST))
    camera = {"P": (np.asarray(camera.P) * scale).tolist(), "image_size": list(size)}
    full_mask = (np.asarray(region.mask, bool) * 255).astype(np.uint8)
    return {"portrait": png(small), "mask": png(mask), "camera": camera,
            "shape": small.shape, "portrait_256": png(image), "mask_256": png(full_mask)}


@pytest.fixture(scope="session")
def postgres_url():
    """A uniquely named PostgreSQL database for this test run (dropped after it)."""
    import uuid

    import psycopg  # a pinned dependency: a broken install must fail, not skip
    from psycopg.conninfo import conninfo_to_dict

    try:
        admin = psycopg.connect(_PG_ADMIN_URL, autocommit=True, connect_timeout=3)
    except psycopg.OperationalError as exc:
        skip_unless_ci(f"PostgreSQL at {_PG_ADMIN_URL} is not reachable: "
                       f"{str(exc).strip().splitlines()[0] if str(exc).strip() else exc}")
    name = f"s2h_test_{uuid.uuid4().hex[:12]}"
    admin.execute(f'CREATE DATABASE "{name}"')
    info = conninfo_to_dict(_PG_ADMIN_URL)
    host, port, user = info.get("host", "127.0.0.1"), info.get("port", "5432"), info.get(
        "user", "postgres")
    try:
        yield f"postgresql+psycopg://{user}@{host}:{port}/{name}"
    finally:
        admin.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        admin.close()



# --- chs ---
@pytest.fixture(scope="session")
def small_chs():
    """A small CHS database of the procedural library: 4 families x 300 strands x 10 centres.

    Built once per session (a few seconds); centres in the standard head's frame.
    """
    from struct2hair.chs import build_chs_database
    from struct2hair.head import standard_head
    from struct2hair.library import FAMILIES, generate_hairstyle

    head = standard_head()
    families = [f for f in ("short_straight", "bob", "long_wavy", "curly") if f in FAMILIES]
    items = [(f"{family}_000", generate_hairstyle(family, head, seed=i, n_strands=300)[0])
             for i, family in enumerate(families)]
    return build_chs_database(items, k=10, m=20, seed=0, progress=False)


# --- every asset the suite writes goes through the engines' own validators ---
@pytest.fixture(scope="session", autouse=True)
def _validate_written_assets(tmp_path_factory):
    """After the session, run glTF-Validator on every ``.glb`` and usd-core's validation
    on every ``.usda`` that struct2hair wrote under the session's temporary directory:
    0 errors, 0 warnings."""
    yield
    from asset_validators import gltf_validator_missing, in_ci, validate_glb, validate_usd

    base = tmp_path_factory.getbasetemp()
    problems = []
    # Only what our writers wrote (tests also hand-write odd input files on purpose).
    glbs = [p for p in sorted(base.rglob("*.glb"))
            if b'"generator":"struct2hair' in p.read_bytes()[:4096]
            or b'"generator":"gltfpack' in p.read_bytes()[:4096]]
    if glbs:
        missing = gltf_validator_missing()
        if missing is None:
            for report in validate_glb(glbs):
                if report["errors"] or report["warnings"]:
                    problems.append(f"{report['file']}: {report['messages'][:5]}")
        elif in_ci():
            problems.append(f"glTF validator missing under CI: {missing}")
    usdas = [p for p in sorted(base.rglob("*.usda"))
             if b"struct2hair hairstyle" in p.read_bytes()[:4096]]
    for usda in usdas:
        problems.extend(f"{usda}: {message}" for message in validate_usd(usda))
    if problems:
        pytest.fail("asset validation failed:\n" + "\n".join(problems[:20]), pytrace=False)
