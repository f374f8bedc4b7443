"""Where Struct2Hair keeps generated data (default library, CHS cache)."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["data_dir"]


def data_dir() -> Path:
    """The data directory: ``$STRUCT2HAIR_DATA_DIR`` or ``~/.cache/struct2hair`` (created)."""
    path = Path(os.environ.get("STRUCT2HAIR_DATA_DIR") or Path.home() / ".cache" / "struct2hair")
    path.mkdir(parents=True, exist_ok=True)
    return path
