"""Standard errors of the reconciled group forces from perturbed-data reconciliations.

Why not the linearisation alone (:mod:`solve.reconcile_stats`): with F >= 0 the reconciled posture
is, locally, the projection of the measurements onto a polyhedral cone of feasible postures, and
the group forces are a piecewise-linear function of it. The linearised posterior fixes the active
set of one trial as if it held for every noise; Monte Carlo shows it overstates the spread of the
forces of the groups that carry the flexion by 29-152 % (docs/reconcile.md), because the faces
near zero force truncate the spread.

Method: randomised maximum likelihood (Oliver, He & Reynolds 1996; Kitanidis 1995): draw
``e_b ~ N(0, S)`` from the landmarks' own covariances, reconcile ``y + e_b`` (the *measured*
landmarks, not the reconciled ones), and take the SD of each group force over the draws. For
linear equations without active bounds this is the linearised posterior exactly (the projection
P of ``y + e`` spreads as ``P S P'``); with the bounds each draw meets the same cone the data met.
A parametric bootstrap around the reconciled landmarks instead starts every draw from a posture
already pushed into a larger face: on a projection onto the orthant it overstates the spread by
16 %, as much as the fixed active set (tests/reconcile/test_sampling.py).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from geometry.rotations import rotvec_to_matrix

MIN_SAMPLES = 2          # converged draws needed for an SD
DRAW_SCALE_RANGE = (0.1, 10.0)   # se_draw_scale: below, the SD over s is the solver's round-off; above, no use


@dataclass(frozen=True)
class SampledSpread:
    """Spread of the group forces over perturbed-data reconciliations.

    se_N : (G,) SD of each group force over the converged draws (N; NaN with fewer than 2)
    mean_N : (G,) their mean (N), None with fewer than 2
    forces_N : (B', G) group forces of the converged draws
    draws : draws tried; converged : draws whose reconciliation converged
    """

    se_N: np.ndarray
    mean_N: np.ndarray | None
    forces_N: np.ndarray
    draws: int
    converged: int


def measurement_draws(covariance: np.ndarray, samples: int, rng: np.random.Generator) -> np.ndarray:
    """Gaussian draws with each item's own covariance (a landmark's 3x3, or a pose's 6x6).

    Parameters
    ----------
    covariance : (N, k, k), e.g. mm^2; rows that are not finite (unmeasured landmarks) give zero draws
    samples : number of draws B
    rng : the generator (seeded by the caller, so that a reconciliation repeats)

    Returns
    -------
    (B, N, k) ndarray, e.g. mm
    """
    covariance = np.asarray(covariance, float)
    if covariance.ndim != 3 or covariance.shape[1] != covariance.shape[2]:
        raise ValueError(f"covariance: expected (N, k, k), found {covariance.shape}")
    if int(samples) != samples or samples < 0:
        raise ValueError(f"samples: expected a whole number >= 0, found {samples!r}")
    finite = np.isfinite(covariance).all(axis=(1, 2))
    sym = np.where(finite[:, None, None], 0.5 * (covariance + covariance.transpose(0, 2, 1)), 0.0)
    values, vectors = np.linalg.eigh(sym)
    root = vectors * np.sqrt(np.maximum(values, 0.0))[:, None, :]        # root @ root' = covariance
    unit = rng.standard_normal((int(samples),) + covariance.shape[:2])
    return np.einsum("nij,bnj->bni", root, unit)


def reconciliation_draws(rng: np.random.Generator, samples: int, covariance: np.ndarray, n_bodies: int,
                         errors: dict, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The draws of the perturbed-data reconciliations: the landmarks' and the upright poses' own.

    rng : seeded generator; samples : B; covariance : (N, 3, 3) mm^2, the landmarks'
    n_bodies : upright poses; errors : the upright's keywords of ``solve.reconcile.reconcile``
        (``upright_covariance`` (n_bodies, 6, 6); ``upright_registration`` / ``final_registration``, each
        with ``covariance`` (6, 6) and ``jacobian`` (n, k, 6): their common error, drawn once per
        reconciliation for all its poses or landmarks, after the items' own draws)
    scale : every draw multiplied by it (SDs of the result are divided by it: docs/reconcile.md)

    Returns
    -------
    draws : (B, N, 3) mm; xi : (B, n_bodies, 6) tangent errors of the upright poses (zero without them)
    """
    draws = measurement_draws(covariance, samples, rng)
    own = errors.get("upright_covariance")
    xi = measurement_draws(own, samples, rng) if own is not None else np.zeros((samples, n_bodies, 6))
    for name, target in (("upright_registration", xi), ("final_registration", draws)):
        shared = errors.get(name)
        if shared is not None:
            common = measurement_draws(shared.covariance[None], samples, rng)[:, 0]
            target += np.einsum("nkm,bm->bnk", shared.jacobian, common)
    return draws * scale, xi * scale


def moved_poses(poses: tuple, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses (positions (B, 3) mm, rotations (B, 3, 3)) moved by tangent errors xi (B, 6): t + dt,
    exp([dtheta]x) R (world frame, geometry.pose)."""
    positions, rotations = poses
    return np.asarray(positions) + xi[:, :3], rotvec_to_matrix(xi[:, 3:]) @ np.asarray(rotations)


def sampled_spread(group_forces_of: Callable[[np.ndarray, int], np.ndarray | None], measured: np.ndarray,
                   draws: np.ndarray, n_groups: int, progress: Callable[[int, int], None] | None = None
                   ) -> SampledSpread:
    """SD of the group forces over the reconciliations of ``measured + draw``.

    group_forces_of : reconciles one set of landmarks (N, 3) mm, the k-th draw's; returns the (G,) group
        forces (N), or None when that reconciliation did not converge
    measured : (N, 3) mm, the measured landmarks (NaN rows stay NaN)
    draws : (B, N, 3) mm, from :func:`measurement_draws`
    n_groups : G
    progress : called with (draws done, draws) after each draw
    """
    measured = np.asarray(measured, float)
    if draws.shape[1:] != measured.shape:
        raise ValueError(f"draws: expected (B, {measured.shape[0]}, 3), found {draws.shape}")
    found = []
    for k, draw in enumerate(draws):
        found.append(group_forces_of(measured + draw, k))
        if progress is not None:
            progress(k + 1, len(draws))
    stacked = np.array([f for f in found if f is not None], float).reshape(-1, n_groups)
    if len(stacked) < MIN_SAMPLES:
        return SampledSpread(np.full(n_groups, np.nan), None, stacked, len(draws), len(stacked))
    return SampledSpread(stacked.std(axis=0, ddof=1), stacked.mean(axis=0), stacked, len(draws), len(stacked))
