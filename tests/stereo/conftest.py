"""Shared fixtures of the stereo tests: the sample stereo folder and a typical set-up."""

from pathlib import Path

import numpy as np
import pytest

from stereo.reconstruct import IdealGeometry

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "sample_data" / "boy11" / "stereo"


@pytest.fixture
def sample() -> Path:
    return SAMPLE


@pytest.fixture
def geometry() -> IdealGeometry:
    return IdealGeometry(base_shift_mm=60.0, film_focus_mm=1000.0, k1_mm=2.5, k2_mm=-4.0)


@pytest.fixture
def spine_points() -> np.ndarray:
    """200 points in a spine-sized volume above the film (stereo frame, mm)."""
    rng = np.random.default_rng(7)
    return rng.uniform([-60.0, -250.0, 60.0], [60.0, 250.0, 320.0], size=(200, 3))
