"""Shared fixtures: small, fast versions of the heavy objects (head, library, CHS)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(scope="session")
def rng() -> np.random.Generator:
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
