"""Where Struct2Hair keeps generated data (default library, CHS cache)."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

__all__ = ["data_dir", "cache_file"]


def data_dir() -> Path:
    """The data directory: ``$STRUCT2HAIR_DATA_DIR`` or ``~/.cache/struct2hair`` (created)."""
    path = Path(os.environ.get("STRUCT2HAIR_DATA_DIR") or Path.home() / ".cache" / "struct2hair")
    path.mkdir(parents=True, exist_ok=True)
    return path


def cache_file(name: str, key: list, cache_dir=None) -> Path:
    """The cache file of a build of ``name`` from the inputs ``key``.

    Parameters
    ----------
    name : str
        The file name's prefix (what is built).
    key : list
        Everything the build depends on (versions, options), JSON-serialisable; its
        SHA-256 names the file, so that a change of any of them builds anew.
    cache_dir : str or Path, optional
        The folder (created); default :func:`data_dir`.

    Returns
    -------
    Path
        ``<folder>/<name>_<12 hex digits>.npz``.
    """
    digest = hashlib.sha256(json.dumps(key).encode()).hexdigest()[:12]
    folder = Path(cache_dir) if cache_dir is not None else data_dir()
    folder.mkdir(parents=True, exist_ok=True)
    return folder / f"{name}_{digest}.npz"
