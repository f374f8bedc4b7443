"""The CHS index in the database: one npz blob of centres per source, and a version.

Every change (seed, append, remove) bumps ``chs_state.version`` in the same
transaction as the change; workers keep the index in memory and reload it when the
version they see differs from the one they loaded (:class:`CHSCache`).
"""

from __future__ import annotations

import io
import logging
import threading
from collections.abc import Callable

import numpy as np
from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from .engine import Database
from .models import CHSSource, CHSState, utcnow

logger = logging.getLogger(__name__)

__all__ = [
    "CHS_ARRAYS",
    "chs_version",
    "database_from_parts",
    "put_source",
    "remove_source",
    "list_sources",
    "load_chs",
    "store_chs",
    "seed_chs",
    "refresh_library",
    "FROM_FILE",
    "CHSCache",
    "chs_part_from_hsd",
]

#: Per-centre arrays of a :class:`~struct2hair.chs.CHSDatabase` kept per source.
CHS_ARRAYS = ("points", "roots", "lengths", "region", "member_count", "point_count")


def _pack(part) -> bytes:
    """One source's part of a CHS database as an npz blob (no pickled objects)."""
    buffer = io.BytesIO()
    np.savez_compressed(
        buffer, **{name: np.asarray(getattr(part, name)) for name in CHS_ARRAYS},
        source_strands=np.asarray(part.source_strands),
        source_points=np.asarray(part.source_points),
    )
    return buffer.getvalue()


def _unpack(blob: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(blob), allow_pickle=False) as data:
        return {name: data[name] for name in (*CHS_ARRAYS, "source_strands", "source_points")}


def _state(session: Session) -> CHSState:
    state = session.get(CHSState, 1, with_for_update=session.bind.dialect.name == "postgresql")
    if state is None:
        state = CHSState(id=1, version=0)
        session.add(state)
        session.flush()
    return state


def chs_version(session: Session) -> int:
    """The CHS index version (0: never seeded)."""
    version = session.scalar(select(CHSState.version).where(CHSState.id == 1))
    return int(version or 0)


def database_from_parts(parts: list[tuple[str, dict[str, np.ndarray]]]):
    """Assemble a :class:`~struct2hair.chs.CHSDatabase` from per-source arrays."""
    from struct2hair.chs import CHSDatabase
    from struct2hair.errors import CHSError

    if not parts:
        raise CHSError("the CHS index in the database is empty: append a hairstyle first",
                       code="empty_chs")
    merged = {name: np.concatenate([arrays[name] for _, arrays in parts])
              for name in (*CHS_ARRAYS, "source_strands", "source_points")}
    source = np.concatenate([np.full(len(arrays["roots"]), name) for name, arrays in parts])
    return CHSDatabase(**merged, source=source, sources=np.array([n for n, _ in parts]))


def put_source(session: Session, name: str, kind: str, part) -> int:
    """Add or replace one source's centres (a one-source ``CHSDatabase``); the new version."""
    from struct2hair.errors import CHSError

    points = np.asarray(part.points)
    if len(points) == 0:
        raise CHSError(f"source {name!r} has no centres", code="empty_hairstyle")
    state = _state(session)
    if state.n_points is not None and points.shape[1] != state.n_points:
        raise CHSError(f"centres of {name!r} have {points.shape[1]} points each; the index "
                       f"uses {state.n_points}", code="invalid_chs")
    session.execute(delete(CHSSource).where(CHSSource.name == name))
    session.add(CHSSource(name=name, kind=kind, n_centres=int(points.shape[0]),
                          arrays_npz=_pack(part)))
    state.n_points = int(points.shape[1])
    state.version += 1
    state.updated_at = utcnow()
    return state.version


def remove_source(session: Session, name: str) -> int | None:
    """Remove one source; returns the new version, ``None`` if there was no such source."""
    result = session.execute(delete(CHSSource).where(CHSSource.name == name))
    if result.rowcount == 0:
        return None
    state = _state(session)
    state.version += 1
    state.updated_at = utcnow()
    return state.version


def list_sources(session: Session) -> list[CHSSource]:
    """Every source (without loading the blobs' arrays)."""
    return list(session.scalars(select(CHSSource).order_by(CHSSource.name)))


def load_chs(session: Session):
    """The whole index as ``(CHSDatabase, version)``."""
    version = chs_version(session)
    rows = session.scalars(select(CHSSource).order_by(CHSSource.name)).all()
    return database_from_parts([(row.name, _unpack(row.arrays_npz)) for row in rows]), version


def store_chs(session: Session, chs, kind: str = "library") -> int:
    """Store every source of ``chs``; returns the new version."""
    version = 0
    for name in chs.sources.tolist():
        version = put_source(session, str(name), kind, chs.subset(sources=[name]))
    return version


#: ``chs_state.library_version`` of an index seeded from a CHS file: the operator's, never
#: replaced by the default library.
FROM_FILE = 0


def _needs_library(stored: int | None, current: int) -> bool:
    """Whether an index whose library sources are of version ``stored`` (None: stored
    before migration 0004, :data:`FROM_FILE`: from a file) takes the ``current``
    default library's: only an older (or unknown) one, so that a node still on an older
    release never swaps a newer library back."""
    return stored is None or FROM_FILE < stored < current


def seed_chs(db: Database, *, seed_path: str = "",
             progress: Callable[[str, float], None] | None = None,
             default_library: Callable[[], object] | None = None) -> int:
    """Seed an empty index (from ``seed_path`` or the default library); the version.

    Seeded from the default library (no ``seed_path``), the index records its
    ``LIBRARY_VERSION`` (``chs_state.library_version``), from a file :data:`FROM_FILE`.
    When the library changes (a new release grows other hairstyles: version 4's afros
    are smaller) an index seeded from an older default library would go on serving the
    old hairstyles to the thesis method, while the fitted method's retrieval library,
    cached by that version, has the new ones.  So, when the service seeds from the
    default library, an index whose library sources are of an older version, or of an
    unknown one (stored before migration 0004), has them replaced with the current
    library's in one transaction (:func:`refresh_library`); the hairstyles and HSDs an
    admin appended are kept.  An index seeded from a file, or from a newer library (a
    node still on an older release), is left as it is; so is one whose refresh fails
    (logged: the old index goes on serving).  Given ``seed_path``, an index of unknown
    version is taken as the file's.

    Parameters
    ----------
    db : Database
    seed_path : str, optional
        A CHS database file (``CHSDatabase.save``) to seed an empty index from.
    progress : callable, optional
        ``progress(stage, fraction)`` (:mod:`struct2hair.progress`) hears 0 as seeding
        starts and 1 once the index is stored; nothing when the index is already current.
    default_library : callable, optional
        Returns the default library's ``CHSDatabase`` (default:
        :func:`struct2hair.chs.default_chs_database`, built once and cached on disk).

    Returns
    -------
    int
        The index version.
    """
    from struct2hair.errors import CHSError
    from struct2hair.library import LIBRARY_VERSION

    with db.sessions() as session:
        version = chs_version(session)
        has_rows = session.scalar(select(CHSSource.name).limit(1)) is not None
        stored = session.scalar(select(CHSState.library_version).where(CHSState.id == 1))
        has_library = session.scalar(select(CHSSource.name)
                                     .where(CHSSource.kind == "library").limit(1)) is not None
    empty = version == 0 and not has_rows
    if not empty and seed_path and stored is None:
        with db.write_sessions() as session, session.begin():
            _state(session).library_version = FROM_FILE
        return version
    stale = (not empty and not seed_path and has_library
             and _needs_library(stored, LIBRARY_VERSION))
    if not empty and not seed_path and stored is not None and stored > LIBRARY_VERSION:
        logger.warning("the CHS index holds library version %d, newer than this release's "
                       "%d: left as it is", stored, LIBRARY_VERSION)
    if not (empty or stale):
        return version
    from struct2hair.chs import CHSDatabase, default_chs_database

    if seed_path:
        stage = f"seeding the CHS index from {seed_path}"
    elif empty:
        stage = "seeding the CHS index"
    else:
        stage = (f"replacing the CHS index's library hairstyles (library version "
                 f"{stored if stored is not None else 'unknown'} -> {LIBRARY_VERSION})")
    report = progress or (lambda stage, fraction: None)
    report(stage, 0.0)
    chs = (CHSDatabase.load(seed_path) if seed_path
           else (default_library or default_chs_database)())
    try:
        with db.write_sessions() as session, session.begin():
            # Another process may have seeded or refreshed while we built: check again
            # under the lock.
            state = _state(session)
            if empty and chs_version(session) == 0:
                version = store_chs(session, chs)
                state.library_version = FROM_FILE if seed_path else LIBRARY_VERSION
            elif stale and _needs_library(state.library_version, LIBRARY_VERSION):
                version = refresh_library(session, chs, LIBRARY_VERSION)
            else:
                version = chs_version(session)
    except CHSError as exc:
        if empty:
            raise
        logger.error("replacing the CHS index's library hairstyles failed, the old ones "
                     "stay: %s", exc.message)
        with db.sessions() as session:
            return chs_version(session)
    report(stage, 1.0)
    return version


def refresh_library(session: Session, chs, library_version: int) -> int:
    """Replace every ``library`` source of the index with those of ``chs``.

    The sources of other kinds (appended hairstyles and HSDs) stay, and so does a source
    of another kind that took a library hairstyle's name (an admin's ``replace``): that
    library hairstyle is not stored.  A library hairstyle an admin removed comes back
    with the new library: it named a hairstyle that the new library grows differently.
    One transaction (the caller's), so workers load either the old index or the new one.

    Parameters
    ----------
    session : Session
        In a transaction (its writes commit or roll back together).
    chs : CHSDatabase
        The new library.
    library_version : int
        Its ``LIBRARY_VERSION``, recorded in ``chs_state.library_version``.

    Returns
    -------
    int
        The new index version.

    Raises
    ------
    CHSError
        ``invalid_chs``: the new library's centres have another number of points than
        the appended sources that stay (before anything is changed).
    """
    from struct2hair.errors import CHSError

    state = _state(session)
    kept = set(session.scalars(select(CHSSource.name).where(CHSSource.kind != "library")))
    n_points = int(np.asarray(chs.points).shape[1])
    if kept and state.n_points is not None and n_points != state.n_points:
        raise CHSError(f"the new library's centres have {n_points} points each; the "
                       f"appended sources use {state.n_points}", code="invalid_chs")
    session.execute(delete(CHSSource).where(CHSSource.kind == "library"))
    if not kept:
        state.n_points = None
    version = state.version
    for name in chs.sources.tolist():
        if str(name) not in kept:
            version = put_source(session, str(name), "library", chs.subset(sources=[name]))
    state.library_version = int(library_version)
    return version


class CHSCache:
    """A worker's in-memory CHS index, reloaded when the stored version changes."""

    def __init__(self, db: Database):
        self._db = db
        self._lock = threading.Lock()
        self.chs = None
        self.version: int | None = None

    def get(self):
        """The current index (reloaded first if the database holds a newer version)."""
        with self._lock:
            with self._db.sessions() as session:
                version = chs_version(session)
                if self.chs is None or version != self.version:
                    self.chs, self.version = load_chs(session)
            return self.chs


def chs_part_from_hsd(hsd, source: str, n_points: int, *, m: int = 100, seed: int = 0):
    """The CHS entries of an HSD: each stroke becomes one critical hair shape centre.

    An HSD *is* a set of critical hair shapes (thesis §5.4.2: the HSD of a library
    hairstyle is its centres), so its strokes are stored as centres directly, resampled
    at the index's ``n_points``; their scalp regions come from a maximin design over the
    stroke roots (§3.2.1), as for a library hairstyle.

    Parameters
    ----------
    hsd : HSD
        3D strokes in the head frame, metres, root first.
    source : str
        Name of the new source.
    n_points : int
        Points per centre of the index.

    Returns
    -------
    CHSDatabase
        One source, ``len(usable strokes)`` centres.
    """
    from struct2hair.chs import CHSDatabase, assign_regions, maximin_design
    from struct2hair.errors import CHSError, FormatError

    strokes = hsd.strokes
    if strokes.dim != 3:
        raise FormatError("the HSD's strokes must be 3D (head frame, metres)")
    keep = strokes.counts >= 2
    if keep.any():
        keep &= strokes.lengths() > 0
    strokes = strokes.subset(keep)
    count = len(strokes)
    if count == 0:
        raise CHSError("the HSD has no stroke with 2 or more distinct points",
                       code="empty_hairstyle")
    roots = strokes.roots
    m_eff = min(m, count)
    representatives = maximin_design(roots, m_eff, 50.0, seed)[0] if m_eff >= 2 \
        else np.zeros(1, np.int64)
    members = np.ones(count, np.int32)
    provenance = [p for p, k in zip(hsd.provenance, keep, strict=False) if k] \
        if len(hsd.provenance) == len(keep) else []
    if provenance:
        members = np.array([max(int(p.get("member_count", 1) or 1), 1) for p in provenance],
                           np.int32)
    return CHSDatabase(
        points=strokes.resample(count=n_points).as_array(), roots=roots,
        lengths=strokes.lengths(), region=assign_regions(roots, roots[representatives]),
        member_count=members, point_count=strokes.counts, source=np.full(count, source),
        sources=np.array([source]), source_strands=np.array([count]),
        source_points=np.array([strokes.n_points]), meta={"kind": "hsd"})
