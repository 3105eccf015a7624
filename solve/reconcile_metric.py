"""The covariance metric of a reconciliation: the final landmarks' own error and the upright's.

The reconciliation holds the upright (step 0) at its fitted poses: they are the reference
geometry of the structure (the discs' and bars' unloaded state) and the start of the column
interpolation. From films, those poses carry the upright readings' error, and the reconciled
final posture inherits it: the disc and bar forces depend, to first order, only on each body's
motion *relative to its upright pose*, so an error ``xi`` of the upright pose of body b (world
tangent, geometry.pose) moves the final posture that balances the loads by the same motion
carried along with the body. A final landmark ``l`` of that body then moves by

    A_l xi = R_F R_U' (dt + dtheta x (R_U b_l)),      A_l = R_F R_U' [I, -[R_U b_l]x]

(``R_U``, ``R_F``: the body's upright and final rotations; ``b_l``: the landmark in the body frame).
The measurements' residuals therefore have the covariance

    S_eff = S + A Sigma_U A'    (block-diagonal by body; S: the final landmarks' own 3x3 blocks)

the "effective variance" treatment of an error in a variable held fixed (errors-in-variables;
Narasimhan & Jordache 2000, ch. 3: unmeasured quantities eliminated into the covariance of the
measurements). Without it the chi-square of a reconciliation from films counts the upright's
error as the final's (p < 0.05 in 37-41 of 100 Monte Carlo trials, docs/reconcile.md). Left
out: the registration of each posture onto the sacrum and pelvis (its error is common to every
body of a posture; the per-body pose covariances of the nodes carry its share but not the
correlation between bodies; the final posture's own registration error is not in S), and the part
of the upright's effect on the equations that the transported motion does not carry (2.5-4.2 % of
it on the small truth, tests/reconcile/test_metric.py: the muscles' lines of action and the upright
LP's reactions see the absolute posture, and the discs' response to a moved reference is the same
only for small deformations).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.linalg import block_diag

from geometry.rotations import skew


def whitening(covariance: np.ndarray) -> sp.csr_matrix:
    """(3N, 3N) block-diagonal S^-1 of (N, 3, 3) landmark covariances (mm^-2)."""
    inverse = np.linalg.inv(covariance)
    n = len(covariance)
    rows = np.repeat(np.arange(3 * n).reshape(n, 3), 3, axis=1).reshape(n, 3, 3)
    cols = np.swapaxes(rows, 1, 2)
    return sp.csr_matrix((inverse.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * n, 3 * n))


def upright_transfer(upright_rotations: np.ndarray, final_rotations: np.ndarray, body: np.ndarray,
                     local: np.ndarray) -> np.ndarray:
    """Motion of each final landmark per error of its body's upright pose (module docstring).

    Parameters
    ----------
    upright_rotations, final_rotations : (B, 3, 3) body -> world
    body : (N,) int, each landmark's body
    local : (N, 3) mm, each landmark in its body's frame (from the primary node)

    Returns
    -------
    (N, 3, 6) ndarray: mm per (mm, mm, mm, rad, rad, rad) of (dt, dtheta)
    """
    r_u, r_f = upright_rotations[body], final_rotations[body]
    arm = np.einsum("nij,nj->ni", r_u, local)                       # R_U b_l, mm
    jac = np.concatenate([np.broadcast_to(np.eye(3), r_u.shape), -skew(arm)], axis=-1)
    return r_f @ np.swapaxes(r_u, -1, -2) @ jac


def effective_metric(covariance: np.ndarray, body: np.ndarray, transfer: np.ndarray | None = None,
                     pose_covariance: np.ndarray | None = None) -> tuple[sp.csr_matrix, np.ndarray]:
    """The metric ``S_eff^-1`` and each landmark's own 3x3 block of ``S_eff = S + A Sigma_U A'``.

    Parameters
    ----------
    covariance : (N, 3, 3) mm^2, the final landmarks' own
    body : (N,) int, each landmark's body
    transfer : (N, 3, 6) from :func:`upright_transfer`, or None (an exact upright: S_eff = S)
    pose_covariance : (B, 6, 6) tangent (mm, rad) of the upright poses, or None

    Returns
    -------
    weight : (3N, 3N) sparse, block-diagonal by body, mm^-2
    marginal : (N, 3, 3) mm^2, the diagonal 3x3 blocks of S_eff
    """
    covariance = np.asarray(covariance, float)
    if transfer is None or pose_covariance is None:
        return whitening(covariance), covariance
    body = np.asarray(body)
    marginal = covariance + transfer @ pose_covariance[body] @ np.swapaxes(transfer, -1, -2)
    n = len(covariance)
    rows, cols, values = [], [], []
    for b in np.unique(body):
        members = np.flatnonzero(body == b)
        index = (3 * members[:, None] + np.arange(3)).reshape(-1)
        shared = transfer[members].reshape(-1, 6)
        block = shared @ pose_covariance[b] @ shared.T + block_diag(*covariance[members])
        rows.append(np.repeat(index, len(index)))
        cols.append(np.tile(index, len(index)))
        values.append(np.linalg.inv(block).ravel())
    weight = sp.csr_matrix((np.concatenate(values), (np.concatenate(rows), np.concatenate(cols))),
                           shape=(3 * n, 3 * n))
    return weight, marginal

