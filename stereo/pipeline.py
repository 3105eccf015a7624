"""One stereo pair from readings to anatomical points: distortion -> registration -> reconstruction.

Order of the corrections follows the physics of the simulation and of a real
digitised pair: the reading chain distorts film co-ordinates as read, so
distortion is removed first (from readings and fiducial readings alike); the
cassette's misregistration is then removed by the fiducial transform of each
film; eq. 5-4..5-6 (or the projective model) give stereo-frame points, and the
view maps them to the anatomical frame.

The covariance treats the corrected readings as having the reading SD: the
corrections are close to rigid (registration scale 1 +- 1e-3, distortion
gradients within 1e-2 of identity for a mild distortion), and the uncertainty
of the fitted corrections themselves is not propagated (reported instead as
fiducial and grid residuals).
"""

from __future__ import annotations

import numpy as np

from stereo.dlt import triangulate, triangulation_covariance
from stereo.frames import to_anatomical
from stereo.reconstruct import reconstruct
from stereo.registration import Registration, fit_registration


def film_coordinates(readings: np.ndarray, mode: str) -> np.ndarray:
    """(N, 4) film co-ordinates (x', y', x'', y'') from readings of either mode.

    Comparator readings give x'' = x' - px and y'' = y' - py (y' when py is absent).
    """
    readings = np.asarray(readings, dtype=float)
    if mode == "digitised":
        return readings.copy()
    py = readings[:, 3] if readings.shape[1] == 4 else np.zeros(len(readings))
    return np.column_stack([readings[:, 0], readings[:, 1], readings[:, 0] - readings[:, 2], readings[:, 1] - py])


def readings_from_film(film: np.ndarray, mode: str, n_columns: int) -> np.ndarray:
    """Inverse of :func:`film_coordinates`: back to the reading layout of ``mode``."""
    if mode == "digitised":
        return film
    px = film[:, 0] - film[:, 2]
    if n_columns == 4:
        return np.column_stack([film[:, 0], film[:, 1], px, film[:, 1] - film[:, 3]])
    return np.column_stack([film[:, 0], film[:, 1], px])


def correct_readings(readings: np.ndarray, mode: str, distortion=None,
                     registrations: tuple[Registration, Registration] | None = None) -> np.ndarray:
    """Remove distortion, then apply each film's registration; same layout as ``readings``.

    Parameters
    ----------
    readings : (N, 4) digitised or (N, 3|4) comparator readings, mm
    mode : 'digitised' or 'comparator'
    distortion : BrownConrady, GridPolynomial or None
    registrations : (film 1, film 2) Registration or None
    """
    readings = np.asarray(readings, dtype=float)
    film = film_coordinates(readings, mode)
    for i, columns in enumerate((slice(0, 2), slice(2, 4))):
        xy = film[:, columns]
        if distortion is not None:
            xy = distortion.correct(xy)
        if registrations is not None:
            xy = registrations[i].apply(xy)
        film[:, columns] = xy
    return readings_from_film(film, mode, readings.shape[1])


def register_pair(fiducials, film1_read_xy: np.ndarray, film2_read_xy: np.ndarray, distortion=None,
                  seed: int = 0) -> tuple[Registration, Registration]:
    """Registrations of both films from index marks read on each (same order as fiducials.ids).

    Parameters
    ----------
    fiducials : stereo.setup.FiducialSet
    film1_read_xy, film2_read_xy : (M, 2) ndarray, mm, raw readings of the marks
    distortion : model removed from the mark readings first, or None
    """
    out = []
    for read in (film1_read_xy, film2_read_xy):
        read = np.asarray(read, dtype=float)
        if distortion is not None:
            read = distortion.correct(read)
        out.append(fit_registration(read, fiducials.nominal_mm, fiducials.transform,
                                    fiducials.ransac_threshold_mm, seed))
    return out[0], out[1]


def reconstruct_corrected(corrected: np.ndarray, mode: str, setup, sigma_mm) -> tuple[np.ndarray, np.ndarray]:
    """Anatomical points (N, 3, mm) and covariances (N, 3, 3, mm^2) from corrected readings.

    ``setup.mode`` 'ideal' uses eq. 5-4..5-6 and their Jacobian; 'projective'
    triangulates with the set-up's DLT matrices and uses sigma^2 (J^T J)^-1.
    """
    if setup.mode == "projective":
        film = film_coordinates(corrected, mode)
        points = triangulate(setup.projection_matrices, film[:, :2], film[:, 2:])
        covariance = triangulation_covariance(setup.projection_matrices, points, sigma_mm)
    else:
        points, covariance = reconstruct(corrected, setup.geometry, mode, sigma_mm)
    return to_anatomical(points, covariance, setup.view, setup.origin_mm)
