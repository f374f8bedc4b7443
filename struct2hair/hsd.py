"""The hair shape descriptor (HSD): the few 3D strokes that describe a whole hairstyle.

An HSD is a small set of 3D strands in the head frame (metres, root first), one per
stroke of the 2D hair sketch lifted with the depth of its matched critical hair shape
(thesis §5.2, eq. 5.1-5.4), or, for a hairstyle of the library, the set of its critical
hair shape centres (§5.4.2).  The full-head hairstyle is diffused from it (§5.3).

The JSON form is the exchange format of the CLI and the service::

    {"format": "struct2hair.hsd", "version": 1,
     "strokes": [[[x, y, z], ...], ...],          # metres, rounded to 1e-6
     "provenance": [{"source": ..., "centre": ..., "distance": ...}, ...],
     "meta": {...}}
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import CHSError, FormatError, InputError
from .formats.strokes import json_document, jsonable, strokes_from_json, strokes_to_json
from .strands import Strands

if TYPE_CHECKING:  # pragma: no cover
    from .chs import CHSDatabase

__all__ = ["HSD", "HSD_FORMAT", "HSD_VERSION", "hsd_from_chs"]

HSD_FORMAT = "struct2hair.hsd"
HSD_VERSION = 1

#: Coordinates are stored in JSON rounded to this many decimals (1e-6 m = 1 micrometre).
_DECIMALS = 6
#: Refuse HSD documents larger than this many points (a sketch has ~50 strokes).
_MAX_POINTS = 5_000_000


@dataclass
class HSD:
    """A hair shape descriptor: 3D strokes with where each came from.

    Parameters
    ----------
    strokes : Strands
        3D strokes in the head frame, in metres, root first.
    provenance : list of dict, optional
        One JSON-serialisable dict per stroke, e.g.
        ``{"source": "straight_003", "centre": 17, "distance": 4.2}`` (the matched
        critical hair shape: its source hairstyle, its index in the CHS database and the
        strand distance of eq. 3.3 to the sketch stroke).  Defaults to empty dicts.
    meta : dict, optional
        JSON-serialisable information about the whole descriptor (head name, camera,
        options, CHS database version...).

    Raises
    ------
    InputError
        If the strokes are not 3D or the provenance does not have one entry per stroke.

    References
    ----------
    Thesis §5.2 (HSD generation, eq. 5.1-5.4) and §5.4.2 (a library hairstyle's HSD is
    its set of critical hair shape centres).

    Examples
    --------
    >>> hsd = HSD(Strands.from_list([[[0, 0.1, 0], [0, 0.05, 0.1]]]))
    >>> HSD.from_json(hsd.to_json()).strokes.allclose(hsd.strokes)
    True
    """

    strokes: Strands
    provenance: list[dict] = field(default_factory=list)
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.strokes, Strands):
            raise InputError(f"HSD strokes must be a Strands, got {type(self.strokes).__name__}")
        if self.strokes.dim != 3:
            raise InputError(f"HSD strokes must be 3D (head frame), got dimension "
                             f"{self.strokes.dim}")
        if not self.provenance:
            self.provenance = [{} for _ in range(len(self.strokes))]
        if len(self.provenance) != len(self.strokes):
            raise InputError(f"HSD needs one provenance entry per stroke: "
                             f"{len(self.provenance)} entries for {len(self.strokes)} strokes")
        if not all(isinstance(p, dict) for p in self.provenance):
            raise InputError("every HSD provenance entry must be a dict")
        if not isinstance(self.meta, dict):
            raise InputError(f"HSD meta must be a dict, got {type(self.meta).__name__}")

    def __len__(self) -> int:
        return len(self.strokes)

    # ------------------------------------------------------------------ JSON
    def to_json(self) -> dict[str, Any]:
        """The JSON-serialisable dict form (coordinates rounded to 1e-6 m).

        Returns
        -------
        dict
            ``{"format", "version", "strokes", "provenance", "meta"}``; pass it to
            :func:`json.dumps` as is.
        """
        return {
            "format": HSD_FORMAT,
            "version": HSD_VERSION,
            "strokes": strokes_to_json(self.strokes, _DECIMALS),
            "provenance": [jsonable(p) for p in self.provenance],
            "meta": jsonable(self.meta),
        }

    @classmethod
    def from_json(cls, data: Any) -> HSD:
        """Build from :meth:`to_json` output (a dict, or a JSON string / bytes).

        Parameters
        ----------
        data : dict or str or bytes
            The HSD document.

        Returns
        -------
        HSD

        Raises
        ------
        FormatError
            If the document is not an HSD, has another version, or its strokes are not
            lists of finite [x, y, z] points.
        """
        data = json_document(data, "HSD", HSD_FORMAT, HSD_VERSION, article="an")
        strokes = strokes_from_json(data.get("strokes"), 3, "HSD 'strokes'", "HSD stroke",
                                     _MAX_POINTS)
        provenance = data.get("provenance") or [{} for _ in range(len(strokes))]
        if not isinstance(provenance, list) or len(provenance) != len(strokes):
            raise FormatError(f"HSD 'provenance' must be a list with one entry per stroke "
                              f"({len(strokes)} strokes)")
        if not all(isinstance(p, dict) for p in provenance):
            raise FormatError("every HSD provenance entry must be an object")
        meta = data.get("meta") or {}
        if not isinstance(meta, dict):
            raise FormatError("HSD 'meta' must be an object")
        return cls(strokes, list(provenance), dict(meta))

    def dumps(self) -> str:
        """The JSON text of :meth:`to_json`."""
        return json.dumps(self.to_json(), separators=(",", ":"))

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> Path:
        """Write the HSD as JSON to ``path``; returns the path."""
        path = Path(path)
        path.write_text(self.dumps(), encoding="utf-8")
        return path

    @classmethod
    def load(cls, path: str | Path) -> HSD:
        """Read an HSD JSON file written by :meth:`save`.

        Raises
        ------
        FileNotFoundError
            If the file does not exist.
        FormatError
            If it is not a valid HSD document.
        """
        raw = Path(path).read_bytes()
        return cls.from_json(raw)


def hsd_from_chs(db: CHSDatabase, source: str) -> HSD:
    """The HSD of a hairstyle of the library: its critical hair shape centres.

    Parameters
    ----------
    db : CHSDatabase
        The critical hair shape database.
    source : str
        Id of a hairstyle in ``db.sources``.

    Returns
    -------
    HSD
        One stroke per centre of ``source`` (``db.points`` at ``L`` points by count, in
        metres), provenance ``{"source", "centre" (index in db), "distance": 0.0,
        "member_count", "region"}``, meta with the database version.

    Raises
    ------
    CHSError
        If ``source`` is not in the database.

    References
    ----------
    Thesis §5.4.2: "The HSD of the ground truth hairstyle model in the database is the
    collected critical hair shape centres".

    Examples
    --------
    >>> from struct2hair.chs import CHSDatabase
    >>> # hsd = hsd_from_chs(CHSDatabase.load("chs.npz"), "straight_000")
    """
    sources = np.asarray(db.source)
    index = np.flatnonzero(sources == source)
    if index.size == 0:
        known = ", ".join(db.sources[:10]) + (", ..." if len(db.sources) > 10 else "")
        raise CHSError(f"hairstyle {source!r} is not in the CHS database "
                       f"({len(db.sources)} sources: {known})", code="unknown_source")
    strokes = Strands.from_array(db.points[index])
    provenance = [{"source": source, "centre": int(i), "distance": 0.0,
                   "member_count": int(db.member_count[i]), "region": int(db.region[i])}
                  for i in index]
    meta = {"source": source, "chs_version": db.version, "kind": "library"}
    return HSD(strokes, provenance, meta)
