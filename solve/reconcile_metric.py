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
error as the final's (p < 0.05 in 37-41 of 100 Monte Carlo trials, docs/reconcile.md). The
registration of each posture onto the sacrum and pelvis adds an error common to every body of
the posture (geometry.nodes.registration_point_jacobian): ``delta_F`` of the final moves every
registered final reading by ``J_F,l delta_F``, ``delta_U`` of the upright every upright pose by
``J_U,b delta_U`` and so, transported, every final landmark by ``A_l J_U,b delta_U``. With
``M = [A J_U, J_F]`` (3N, 12) and ``C = diag(Sigma_GU, Sigma_GF)``

    S_full = S + A Sigma_U A' + M C M'

where ``Sigma_U`` is now the upright fits' own covariance (the nodes' per-body covariances, which
carry each body's copy of the registration's share, counted it once per body: the global test of a
reconciliation through the node sets was then conservative, chi2 - dof -24 to -27 on 100 trials).
The common term couples all bodies, so the metric is the block-diagonal inverse with a rank-12
Woodbury correction (:class:`LowRankMetric`). Left out: the part
of the upright's effect on the equations that the transported motion does not carry (2.5-4.2 % of
it on the small truth, tests/reconcile/test_metric.py: the muscles' lines of action and the upright
LP's reactions see the absolute posture, and the discs' response to a moved reference is the same
only for small deformations). The checks of these inputs (:func:`checked_errors`: shapes, finite,
symmetric, positive semi-definite) are here too.
"""

from __future__ import annotations

from typing import NamedTuple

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


class SharedError(NamedTuple):
    """An error common to many items, such as a posture's registration on its ground landmarks.

    jacobian : (n, k, m) each item's error per common parameter (a landmark's 3, or a pose's 6, rows)
    covariance : (m, m) of the common parameters
    """

    jacobian: np.ndarray
    covariance: np.ndarray


class LowRankMetric:
    """``(S_bd + V V')^-1 = W - W V (I + V' W V)^-1 V' W`` (Woodbury), ``W = S_bd^-1`` sparse.

    Applied as a matrix: ``metric @ x`` for a vector, a dense or a sparse matrix (dense result).
    """

    def __init__(self, base: sp.csr_matrix, factor: np.ndarray):
        self.base = base
        self.left = np.asarray(base @ factor)                                   # W V (3N, m)
        self.core = np.linalg.inv(np.eye(factor.shape[1]) + factor.T @ self.left)
        self.shape = base.shape

    def __matmul__(self, x):
        base = self.base @ x
        seen = np.asarray((x.T @ self.left).T) if sp.issparse(x) else self.left.T @ x
        return (base.toarray() if sp.issparse(base) else np.asarray(base)) - self.left @ (self.core @ seen)


def dense(matrix) -> np.ndarray:
    """A sparse or dense matrix as an ndarray."""
    return matrix.toarray() if sp.issparse(matrix) else np.asarray(matrix)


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
                     pose_covariance: np.ndarray | None = None, shared: SharedError | None = None):
    """The metric ``S_full^-1`` and each landmark's own 3x3 block of ``S_full = S + A Sigma_U A' + M C M'``.

    Parameters
    ----------
    covariance : (N, 3, 3) mm^2, the final landmarks' own
    body : (N,) int, each landmark's body
    transfer : (N, 3, 6) from :func:`upright_transfer`, or None (an exact upright: S_eff = S)
    pose_covariance : (B, 6, 6) tangent (mm, rad) of the upright poses, or None
    shared : errors common to all landmarks, jacobian M (N, 3, m) mm per parameter and C (m, m)
        (:func:`shared_landmark_error`), or None

    Returns
    -------
    weight : (3N, 3N) mm^-2: sparse, block-diagonal by body, or a :class:`LowRankMetric` with ``shared``
    marginal : (N, 3, 3) mm^2, the diagonal 3x3 blocks of S_full
    """
    weight, marginal = _body_metric(np.asarray(covariance, float), body, transfer, pose_covariance)
    if shared is None or shared.jacobian.shape[-1] == 0:
        return weight, marginal
    values, vectors = np.linalg.eigh(0.5 * (shared.covariance + shared.covariance.T))
    root = vectors * np.sqrt(np.maximum(values, 0.0))                      # C = root root'
    factor = shared.jacobian @ root                                        # (N, 3, m)
    marginal = marginal + factor @ np.swapaxes(factor, -1, -2)
    return LowRankMetric(weight, factor.reshape(-1, factor.shape[-1])), marginal


def shared_landmark_error(transfer: np.ndarray | None, body: np.ndarray, upright: SharedError | None,
                          final: SharedError | None) -> SharedError | None:
    """The registrations' common error on N final landmarks: ``M = [A J_U[body], J_F]``, ``C = diag(C_U, C_F)``.

    transfer : (N, 3, 6) (:func:`upright_transfer`); upright : jacobian (B, 6, m) per upright pose;
    final : jacobian (N, 3, m') per final landmark (registered readings). None where absent.
    """
    parts = []
    if upright is not None:
        parts.append((transfer @ upright.jacobian[body], upright.covariance))
    if final is not None:
        parts.append((np.asarray(final.jacobian, float), final.covariance))
    if not parts:
        return None
    return SharedError(np.concatenate([j for j, _ in parts], axis=-1), block_diag(*[c for _, c in parts]))


def _body_metric(covariance, body, transfer, pose_covariance):
    """(sparse S_eff^-1 block-diagonal by body, marginal blocks) of ``S + A Sigma_U A'``."""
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


def checked_pose_covariance(covariance, n_bodies: int) -> np.ndarray:
    """(B, 6, 6) upright pose covariances, or ValueError naming what is wrong."""
    return checked_blocks(covariance, (n_bodies, 6, 6), "upright_covariance", "body")


def checked_blocks(covariance, shape: tuple, name: str, item: str) -> np.ndarray:
    """Covariance blocks of ``shape`` (n, k, k): finite, symmetric, positive semi-definite, or ValueError
    naming ``name`` and the ``item`` at fault."""
    covariance = np.asarray(covariance, float)
    k = shape[-1]
    if covariance.shape != tuple(shape):
        raise ValueError(f"{name}: expected {tuple(shape)}, found {covariance.shape}")
    if not np.isfinite(covariance).all():
        raise ValueError(f"{name}: expected finite values, found NaN or inf")
    size = np.abs(covariance).max(axis=(1, 2), initial=0.0)
    asymmetry = np.abs(covariance - np.swapaxes(covariance, 1, 2)).max(axis=(1, 2), initial=0.0)
    if np.any(asymmetry > 1e-9 * size + 1e-15):
        b = int(np.argmax(asymmetry))
        raise ValueError(f"{name}: expected symmetric {k}x{k} blocks, found {item} {b} asymmetric by "
                         f"{asymmetry[b]:.3g}")
    smallest = np.linalg.eigvalsh(covariance)[:, 0] if k else np.zeros(len(covariance))
    negative = smallest < -1e-9 * size
    if negative.any():
        b = int(np.flatnonzero(negative)[0])
        raise ValueError(f"{name}: expected positive semi-definite {k}x{k} blocks, found {item} {b} "
                         f"with eigenvalue {smallest[b]:.3g}")
    return covariance


def checked_errors(upright_covariance, upright_registration, final_registration, n_bodies: int,
                   measured: np.ndarray) -> dict:
    """The upright's and the registrations' errors checked (ValueError naming what is wrong), as the
    keywords of :func:`reconcile`."""
    errors = {"upright_covariance": None if upright_covariance is None
              else checked_pose_covariance(upright_covariance, n_bodies)}
    read = np.isfinite(measured).all(axis=1)
    for name, shared, rows in (("upright_registration", upright_registration, (n_bodies, 6)),
                               ("final_registration", final_registration, (len(measured), 3))):
        if shared is None:
            errors[name] = None
            continue
        jacobian, cov = np.asarray(shared.jacobian, float), np.asarray(shared.covariance, float)
        if jacobian.ndim != 3 or jacobian.shape[:2] != rows:
            raise ValueError(f"{name}: expected a jacobian ({rows[0]}, {rows[1]}, m), found {jacobian.shape}")
        m = jacobian.shape[2]
        cov = checked_blocks(cov[None], (1, m, m), f"{name} covariance", "block")[0]
        used = jacobian if name == "upright_registration" else jacobian[read]
        if not np.isfinite(used).all():
            raise ValueError(f"{name}: expected a finite jacobian (on the measured landmarks), found NaN or inf")
        errors[name] = SharedError(np.where(np.isfinite(jacobian), jacobian, 0.0), cov)
    return errors
