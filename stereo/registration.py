"""Film registration from index-mark fiducials (thesis ch. 5.5: cassette misregistration).

The thesis names an off-centre or rotated second cassette as the main error
source and recommends index lines fixed to the stand rather than to the
cassette (seed lines 1262-1270). Here the index marks are taken as fixed to the
stand at the film plane, so their nominal film positions do not depend on the
tube position; marks that move with the cassette cannot reveal its
misregistration. A similarity (rotation, translation, uniform scale) or a full
affine transform from read to nominal positions is estimated per film with
OpenCV's RANSAC estimators (outlier rejection), refitted by linear least squares
on the inliers, and applied to every reading on that film.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

TRANSFORMS = ("similarity", "affine")
_MIN_MARKS = {"similarity": 2, "affine": 3}


@dataclass(frozen=True)
class Registration:
    """A fitted film registration.

    matrix : (2, 3) ndarray; nominal = matrix[:, :2] @ read + matrix[:, 2] (mm)
    inliers : (M,) bool, marks RANSAC kept
    residuals_mm : (M, 2) ndarray, mm: transformed read minus nominal, every mark
    rms_mm : RMS residual length over the inliers, mm
    transform : 'similarity' (parameters a, b, tx, ty) or 'affine' (the six matrix terms, row-major)
    parameters : (P,) ndarray; parameter_covariance : (P, P) ndarray, s^2 (D^T D)^-1 with s^2 the
        residual variance per degree of freedom (zeros when the marks leave no degree of freedom)
    rotation_deg, scale : derived, for reports
    """

    matrix: np.ndarray
    inliers: np.ndarray
    residuals_mm: np.ndarray
    rms_mm: float
    transform: str = "similarity"
    parameters: np.ndarray | None = None
    parameter_covariance: np.ndarray | None = None

    @property
    def rotation_deg(self) -> float:
        return float(np.degrees(np.arctan2(self.matrix[1, 0], self.matrix[0, 0])))

    @property
    def scale(self) -> float:
        return float(np.sqrt(abs(np.linalg.det(self.matrix[:, :2]))))

    def apply(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) film readings, mm -> (N, 2) registered readings, mm."""
        return apply_transform(self.matrix, xy)


def apply_transform(matrix: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Apply a (2, 3) affine matrix to (N, 2) points (mm)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return xy @ np.asarray(matrix)[:, :2].T + np.asarray(matrix)[:, 2]


def fit_registration(read_xy: np.ndarray, nominal_xy: np.ndarray, transform: str = "similarity",
                     ransac_threshold_mm: float = 0.5, seed: int = 0) -> Registration:
    """Estimate the read -> nominal transform of one film.

    Parameters
    ----------
    read_xy : (M, 2) ndarray, mm: index marks as read on the film
    nominal_xy : (M, 2) ndarray, mm: their nominal positions, same order
    transform : 'similarity' (cv2.estimateAffinePartial2D) or 'affine' (cv2.estimateAffine2D)
    ransac_threshold_mm : RANSAC inlier distance, mm
    seed : OpenCV RNG seed, so RANSAC is repeatable

    Returns
    -------
    Registration
    """
    if transform not in TRANSFORMS:
        raise ValueError(f"transform: expected one of {', '.join(TRANSFORMS)}, found {transform!r}")
    read_xy = np.asarray(read_xy, dtype=np.float64).reshape(-1, 2)
    nominal_xy = np.asarray(nominal_xy, dtype=np.float64).reshape(-1, 2)
    if read_xy.shape != nominal_xy.shape:
        raise ValueError(f"fiducials: expected equal numbers of read and nominal marks, found "
                         f"{len(read_xy)} and {len(nominal_xy)}")
    if len(read_xy) < _MIN_MARKS[transform]:
        raise ValueError(f"fiducials: a {transform} transform needs at least {_MIN_MARKS[transform]} marks, "
                         f"found {len(read_xy)}")
    estimator = cv2.estimateAffinePartial2D if transform == "similarity" else cv2.estimateAffine2D
    cv2.setRNGSeed(seed)
    matrix, inliers = estimator(read_xy.reshape(-1, 1, 2), nominal_xy.reshape(-1, 1, 2), method=cv2.RANSAC,
                                ransacReprojThreshold=ransac_threshold_mm, maxIters=2000,
                                confidence=0.999, refineIters=50)
    if matrix is None:
        raise ValueError(f"fiducials: no {transform} transform found (marks degenerate or all outliers)")
    inliers = inliers.ravel().astype(bool)
    for _ in range(5):  # polish: refit on the inliers, re-select them with the refitted transform
        matrix = least_squares_transform(read_xy[inliers], nominal_xy[inliers], transform)
        distances = np.linalg.norm(apply_transform(matrix, read_xy) - nominal_xy, axis=1)
        selected = distances <= ransac_threshold_mm
        if selected.sum() < _MIN_MARKS[transform] or np.array_equal(selected, inliers):
            break
        inliers = selected
    else:
        matrix = least_squares_transform(read_xy[inliers], nominal_xy[inliers], transform)
    residuals = apply_transform(matrix, read_xy) - nominal_xy
    rms = float(np.sqrt(np.mean(np.sum(residuals[inliers] ** 2, axis=1))))
    parameters, covariance = parameter_estimate(read_xy[inliers], nominal_xy[inliers], transform)
    return Registration(matrix, inliers, residuals, rms, transform, parameters, covariance)


def transform_design(read_xy: np.ndarray, transform: str) -> np.ndarray:
    """(2M, P) design matrix D with D @ parameters = (nominal x..., nominal y...)."""
    u, v = read_xy[:, 0], read_xy[:, 1]
    ones, zeros = np.ones_like(u), np.zeros_like(u)
    if transform == "similarity":
        return np.vstack([np.column_stack([u, -v, ones, zeros]), np.column_stack([v, u, zeros, ones])])
    return np.vstack([np.column_stack([u, v, ones, zeros, zeros, zeros]),
                      np.column_stack([zeros, zeros, zeros, u, v, ones])])


def matrix_from_parameters(parameters: np.ndarray, transform: str) -> np.ndarray:
    """(2, 3) matrix from the parameters of :func:`transform_design`."""
    if transform == "similarity":
        a, b, tx, ty = parameters
        return np.array([[a, -b, tx], [b, a, ty]])
    return np.asarray(parameters, dtype=float).reshape(2, 3)


def parameter_estimate(read_xy: np.ndarray, nominal_xy: np.ndarray, transform: str):
    """Least-squares parameters (P,) and their covariance (P, P) from the inlier marks."""
    design = transform_design(read_xy, transform)
    target = np.r_[nominal_xy[:, 0], nominal_xy[:, 1]]
    parameters, *_ = np.linalg.lstsq(design, target, rcond=None)
    dof = design.shape[0] - design.shape[1]
    if dof <= 0:
        return parameters, np.zeros((design.shape[1], design.shape[1]))
    residual = target - design @ parameters
    return parameters, np.linalg.inv(design.T @ design) * (residual @ residual / dof)


def least_squares_transform(read_xy: np.ndarray, nominal_xy: np.ndarray, transform: str) -> np.ndarray:
    """Linear least-squares (2, 3) transform read -> nominal on the RANSAC inliers.

    Similarity: x = a u - b v + tx, y = b u + a v + ty; affine: six free terms.
    OpenCV's own refinement stops near 1e-6 mm; this solves the normal equations exactly.
    """
    return matrix_from_parameters(parameter_estimate(read_xy, nominal_xy, transform)[0], transform)


def similarity_matrix(rotation_deg: float, shift_mm: tuple[float, float], centre_mm=(0.0, 0.0),
                      scale: float = 1.0) -> np.ndarray:
    """(2, 3) matrix rotating by ``rotation_deg`` about ``centre_mm`` (mm), scaling, then shifting by ``shift_mm``."""
    angle = np.radians(rotation_deg)
    rot = scale * np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    centre = np.asarray(centre_mm, dtype=float)
    return np.column_stack([rot, centre - rot @ centre + np.asarray(shift_mm, dtype=float)])


def invert_transform(matrix: np.ndarray) -> np.ndarray:
    """Inverse of a (2, 3) affine matrix."""
    linear_inv = np.linalg.inv(np.asarray(matrix)[:, :2])
    return np.column_stack([linear_inv, -linear_inv @ np.asarray(matrix)[:, 2]])
