"""Stereo frame <-> anatomical frame for the four views of a stereo pair.

Stereo frame (eq. 5-4..5-6): x, y along the film, z = height above the film
towards the tube, origin at the reference point O3. Anatomical frame (design.md
section 3): X lateral (+X = subject's left), Y up, Z posterior -> anterior.
Film y is always anatomical Y (up). Views name where the film is:

- ``AP``: film behind the back, beam anterior -> posterior: X = x, Y = y, Z = z.
- ``PA``: film in front: X = -x, Y = y, Z = -z.
- ``lateral_L``: film on the subject's left, tube on the right: X = -z, Y = y, Z = x.
- ``lateral_R``: film on the subject's right: X = z, Y = y, Z = -x.

anatomical = R @ stereo + origin, with origin (mm) the anatomical position of O3.
"""

from __future__ import annotations

import numpy as np

VIEW_ROTATIONS = {
    "AP": np.eye(3),
    "PA": np.diag([-1.0, 1.0, -1.0]),
    "lateral_L": np.array([[0.0, 0, -1], [0, 1, 0], [1, 0, 0]]),
    "lateral_R": np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]]),
}
VIEWS = tuple(VIEW_ROTATIONS)


def view_rotation(view: str) -> np.ndarray:
    """(3, 3) rotation, stereo -> anatomical, for a view name."""
    if view not in VIEW_ROTATIONS:
        raise ValueError(f"view: expected one of {', '.join(VIEWS)}, found {view!r}")
    return VIEW_ROTATIONS[view]


def to_anatomical(points: np.ndarray, covariance: np.ndarray | None, view: str,
                  origin_mm=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray | None]:
    """(N, 3) stereo points (mm) and (N, 3, 3) covariances (mm^2) -> anatomical frame."""
    rot = view_rotation(view)
    out = np.asarray(points, dtype=float) @ rot.T + np.asarray(origin_mm, dtype=float)
    cov = None if covariance is None else rot @ np.asarray(covariance) @ rot.T
    return out, cov


def to_stereo(points: np.ndarray, view: str, origin_mm=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(N, 3) anatomical points (mm) -> stereo frame (mm)."""
    rot = view_rotation(view)
    return (np.asarray(points, dtype=float) - np.asarray(origin_mm, dtype=float)) @ rot
