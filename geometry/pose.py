"""Rigid poses of vertebrae from landmarks: weighted Kabsch/Umeyama, Newton refinement, 6x6 covariance.

Model (design.md section 5): each measured landmark ``y_i = R @ b_i + t + e_i`` with ``b_i``
its body-frame position, ``(R, t)`` the body's pose (body -> world; ``t`` is the primary node) and
``e_i ~ N(0, S_i)`` the reconstruction error with the 3x3 covariance from the stereo stage.
The pose minimises ``sum_i (y_i - R b_i - t)^T S_i^-1 (y_i - R b_i - t)``.

Tangent space (used for every 6x6 covariance in this package): a pose error is the 6-vector
``(dt, dtheta)`` with ``t_true = t + dt`` (mm, world frame) and ``R_true = exp([dtheta]x) @ R``
(rad, world frame, left perturbation). Order: tx, ty, tz, rx, ry, rz.

Everything is batched over arbitrary leading axes (vertebrae x postures x trials); a point is
left out of a fit by a False in ``mask`` (or a NaN in ``measured``).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from geometry.rotations import matrix_to_rotvec, rotvec_to_matrix, skew

CHUNK_FITS = 2048          # fits per chunk: temporaries stay a few MB (page faults are costly)
MAX_ITERATIONS = 20
# Newton stops after a step below these: convergence is quadratic, so what remains after that
# step is of the order of its square (< 1e-12 mm, rad).
STEP_TOLERANCE_MM = 1e-7
STEP_TOLERANCE_RAD = 1e-9
COLLINEAR_RATIO = 0.02     # second/first principal spread of the body points below which we warn


class FitStatus(IntEnum):
    """Outcome of one pose fit."""

    OK = 0
    TOO_FEW = 1        # fewer than 3 usable landmarks: no pose (NaN)
    COLLINEAR = 2      # landmarks nearly on a line: rotation about it poorly determined
    NOT_CONVERGED = 3  # Newton iterations did not meet the step tolerance


@dataclass(frozen=True)
class PoseFit:
    """Poses fitted to landmarks, with shapes ``(...)`` = the batch shape.

    rotation : (..., 3, 3) body -> world
    translation : (..., 3) mm, the primary node
    covariance : (..., 6, 6) tangent-space covariance (mm, rad; see module docstring)
    rms_residual_mm : (...) root mean square of |y - R b - t| over used points
    chi2 : (...) weighted sum of squared residuals (dimensionless, 3n - 6 degrees of freedom)
    n_points : (...) number of landmarks used
    spread_ratio : (...) second / first principal spread of the used body-frame points
    status : (...) FitStatus codes
    iterations : Newton iterations taken (0 when all weights were isotropic)
    """

    rotation: np.ndarray
    translation: np.ndarray
    covariance: np.ndarray
    rms_residual_mm: np.ndarray
    chi2: np.ndarray
    n_points: np.ndarray
    spread_ratio: np.ndarray
    status: np.ndarray
    iterations: int


def weighted_kabsch(body_points: np.ndarray, measured: np.ndarray, weights: np.ndarray):
    """Closed-form weighted rigid fit with scalar weights (Kabsch 1976; Umeyama 1991 without scale).

    Parameters
    ----------
    body_points, measured : (N, P, 3) ndarray, mm
    weights : (N, P) ndarray, >= 0 (0 = point unused)

    Returns
    -------
    rotation : (N, 3, 3); translation : (N, 3) mm
    """
    total = np.maximum(weights.sum(axis=-1), 1e-300)[:, None]
    centre_b = (weights[:, None, :] @ body_points)[:, 0] / total
    centre_y = (weights[:, None, :] @ measured)[:, 0] / total
    weighted_b = weights[..., None] * (body_points - centre_b[:, None])
    cross = np.swapaxes(weighted_b, 1, 2) @ (measured - centre_y[:, None])
    u, _, vt = np.linalg.svd(cross)
    # reflection fix: det(V U^T) = -1 would give a mirror image (Umeyama 1991, eq. 39)
    sign = np.sign(np.linalg.det(np.swapaxes(vt, 1, 2) @ np.swapaxes(u, 1, 2)))
    sign = np.where(sign == 0, 1.0, sign)
    fix = np.ones((len(sign), 3))
    fix[:, 2] = sign
    rotation = np.swapaxes(vt, 1, 2) @ (fix[:, :, None] * np.swapaxes(u, 1, 2))
    translation = centre_y - np.einsum("nij,nj->ni", rotation, centre_b)
    return rotation, translation


_EPS = np.zeros((3, 3, 3))
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _EPS[_i, _j, _k], _EPS[_i, _k, _j] = 1.0, -1.0
_EPS_KM_J = _EPS.reshape(9, 3)                                    # [(k, m), j] = eps_kmj
_EPS_MK_I = np.einsum("imk->mki", _EPS).reshape(9, 3)             # [(m, k), i] = eps_imk
_EPS_QQ = np.einsum("kmi,lnj->klmnij", _EPS, _EPS).reshape(81, 9)  # [(k, l, m, n), (i, j)]


@dataclass(frozen=True)
class _Moments:
    """Sums over the points of N fits that do not depend on the pose (computed once).

    weight_sum[k, l] = sum_p W_p[k, l];  weight_body[(i, k), m] = sum_p W_p[i, k] b_p[m]
    weight_body2[(k, l), (x, z)] = sum_p W_p[k, l] b_p[x] b_p[z]
    weighted_y[k] = sum_p (W_p y_p)[k];  body_weighted_y[x, k] = sum_p b_p[x] (W_p y_p)[k]
    """

    weight_sum: np.ndarray
    weight_body: np.ndarray
    weight_body2: np.ndarray
    weighted_y: np.ndarray
    body_weighted_y: np.ndarray

    def take(self, index: np.ndarray) -> "_Moments":
        """The moments of the fits ``index`` only."""
        return _Moments(*(getattr(self, f)[index] for f in self.__dataclass_fields__))


def point_moments(body_points: np.ndarray, measured: np.ndarray, weights: np.ndarray) -> _Moments:
    """Pose-independent moments of N fits: body_points, measured (N, P, 3) mm, weights (N, P, 3, 3)."""
    n, p = body_points.shape[:2]
    flat_w = np.swapaxes(weights.reshape(n, p, 9), 1, 2)
    body2 = (body_points[..., :, None] * body_points[..., None, :]).reshape(n, p, 9)
    wy = (weights @ measured[..., None])[..., 0]
    return _Moments(weights.sum(axis=1), flat_w @ body_points, flat_w @ body2, wy.sum(axis=1),
                    np.swapaxes(body_points, 1, 2) @ wy)


def normal_and_gradient(moments: _Moments, rotation: np.ndarray, translation: np.ndarray):
    """Normal matrix J^T W J, gradient J^T W r and Newton's extra term, from the moments.

    With ``a_p = R b_p``, ``J_p = [I, -[a_p]x]`` (derivative of the model under the left
    perturbation) and ``r_p = y_p - a_p - t``, the sums over points reduce to contractions of the
    moments with R and the Levi-Civita symbol, so the cost does not grow with the point count.
    The second-order term of the rotation block, ``tr(V) I - (V + V^T)/2`` with
    ``V = sum_p (W_p r_p) a_p^T``, turns Gauss-Newton into Newton's method (quadratic convergence).

    Returns
    -------
    normal : (N, 6, 6); gradient : (N, 6); newton_extra : (N, 3, 3)
    """
    n = len(rotation)
    m4 = (moments.weight_body @ np.swapaxes(rotation, 1, 2)).reshape(n, 3, 3, 3)   # sum W_ik a_m
    rr = (rotation[:, :, None, :, None] * rotation[:, None, :, None, :]).reshape(n, 9, 9)
    q = moments.weight_body2 @ np.swapaxes(rr, 1, 2)                                  # sum W_kl a_m a_n
    normal = np.empty((n, 6, 6))
    normal[:, :3, :3] = moments.weight_sum
    cross = -(m4.reshape(n, 3, 9) @ _EPS_KM_J)                                         # -sum W [a]x
    normal[:, :3, 3:], normal[:, 3:, :3] = cross, np.swapaxes(cross, 1, 2)
    normal[:, 3:, 3:] = (q.reshape(n, 81) @ _EPS_QQ).reshape(n, 3, 3)                # sum [a]x^T W [a]x
    wy_a = np.swapaxes(rotation @ moments.body_weighted_y, 1, 2)                     # [k, m] sum (W y)_k a_m
    q5 = q.reshape(n, 3, 3, 3, 3)
    wa_a = q5[:, :, 0, :, 0] + q5[:, :, 1, :, 1] + q5[:, :, 2, :, 2]                  # sum (W a)_k a_m
    wt_a = (np.swapaxes(m4, 2, 3) @ translation[:, None, :, None])[..., 0]           # sum (W t)_k a_m
    v = wy_a - wa_a - wt_a                                                            # sum (W r)_k a_m
    grad_t = (moments.weighted_y - (m4[:, :, 0, 0] + m4[:, :, 1, 1] + m4[:, :, 2, 2])
              - (moments.weight_sum @ translation[:, :, None])[:, :, 0])           # sum W r
    grad_r = np.swapaxes(v, 1, 2).reshape(n, 9) @ _EPS_MK_I                           # sum a x (W r)
    trace = (v[:, 0, 0] + v[:, 1, 1] + v[:, 2, 2])[:, None, None]
    extra = trace * np.eye(3) - 0.5 * (v + np.swapaxes(v, 1, 2))
    return normal, np.concatenate([grad_t, grad_r], axis=1), extra


def regularised(normal: np.ndarray) -> np.ndarray:
    """Normal matrices made invertible: + 1e-12 of their mean diagonal (identity when all zero).

    Only degenerate fits (fewer than 3 points, exactly collinear points) feel the shift; their
    status says so.
    """
    scale = np.trace(normal, axis1=-2, axis2=-1)[..., None, None] / 6
    return normal + np.eye(6) * np.where(scale > 0, 1e-12 * scale, 1.0)


def newton_refine(moments: _Moments, rotation: np.ndarray, translation: np.ndarray):
    """Newton iterations on SO(3) x R^3 with the full weights, each fit until its own step is small.

    Returns rotation (N, 3, 3), translation (N, 3) mm, the normal matrix at the solution (from
    each fit's last iteration) (N, 6, 6) and the iterations taken (negative when some fit did not
    meet the tolerance within MAX_ITERATIONS).
    """
    rotation, translation = rotation.copy(), translation.copy()
    normal_out = np.empty((len(rotation), 6, 6))
    active = np.arange(len(rotation))
    for iteration in range(1, MAX_ITERATIONS + 1):
        part = moments if len(active) == len(rotation) else moments.take(active)
        normal, gradient, extra = normal_and_gradient(part, rotation[active], translation[active])
        hessian = normal.copy()
        hessian[:, 3:, 3:] += extra
        step = np.linalg.solve(regularised(hessian), gradient[..., None])[..., 0]
        translation[active] += step[:, :3]
        rotation[active] = rotvec_to_matrix(step[:, 3:]) @ rotation[active]
        # the normal matrix of this iteration: the last step changes it by ~1e-7 relative
        done = (np.abs(step[:, :3]).max(axis=1) < STEP_TOLERANCE_MM) & (np.abs(step[:, 3:]).max(axis=1) < STEP_TOLERANCE_RAD)
        normal_out[active[done]] = normal[done]
        active = active[~done]
        if not active.size:
            return rotation, translation, normal_out, iteration
    normal_out[active] = normal_and_gradient(moments.take(active), rotation[active], translation[active])[0]
    return rotation, translation, normal_out, -MAX_ITERATIONS


def spread_ratios(body_points, weights):
    """Second / first principal standard deviation of the weighted body points, (N,)."""
    total = np.maximum(weights.sum(axis=-1), 1e-300)[:, None]
    centred = body_points - ((weights[:, None, :] @ body_points)[:, 0] / total)[:, None]
    scatter = (np.swapaxes(weights[..., None] * centred, 1, 2) @ centred) / total[..., None]
    eig = np.clip(np.linalg.eigvalsh(scatter), 0, None)
    return np.sqrt(eig[:, 1] / np.maximum(eig[:, 2], 1e-300))


def covariance_defects(covariance: np.ndarray) -> np.ndarray:
    """True where a 3x3 covariance is not finite, not symmetric or not positive definite.

    Parameters
    ----------
    covariance : (..., 3, 3) ndarray, mm^2

    Returns
    -------
    (...) bool ndarray
    """
    c = np.asarray(covariance, dtype=float)
    c00, c01, c11 = c[..., 0, 0], c[..., 0, 1], c[..., 1, 1]
    scale = np.maximum(np.abs(c).max(axis=(-1, -2)), 1e-300)
    asym = np.abs(c - np.swapaxes(c, -1, -2)).max(axis=(-1, -2)) > 1e-9 * scale
    det = np.linalg.det(c)
    # Sylvester's criterion: all leading principal minors positive
    return ~np.isfinite(det) | asym | ~((c00 > 0) & (c00 * c11 - c01 * c01 > 0) & (det > 0))


def invert_covariances(covariance: np.ndarray) -> np.ndarray:
    """Inverses of symmetric positive definite 3x3 covariances (closed form, adjugate / det).

    Parameters
    ----------
    covariance : (..., 3, 3) ndarray, mm^2 (not checked: see :func:`covariance_defects`)

    Returns
    -------
    (..., 3, 3) ndarray, 1/mm^2
    """
    c = np.asarray(covariance, dtype=float)
    c00, c01, c02 = c[..., 0, 0], c[..., 0, 1], c[..., 0, 2]
    c11, c12, c22 = c[..., 1, 1], c[..., 1, 2], c[..., 2, 2]
    adj00, adj01, adj02 = c11 * c22 - c12 * c12, c02 * c12 - c01 * c22, c01 * c12 - c02 * c11
    adj11, adj12, adj22 = c00 * c22 - c02 * c02, c01 * c02 - c00 * c12, c00 * c11 - c01 * c01
    det = c00 * adj00 + c01 * adj01 + c02 * adj02
    inverse = np.stack([adj00, adj01, adj02, adj01, adj11, adj12, adj02, adj12, adj22], axis=-1)
    return (inverse / det[..., None]).reshape(c.shape)


def _check_covariances(covariance: np.ndarray, mask: np.ndarray) -> None:
    """Raise ValueError naming the first used point whose covariance is not SPD."""
    bad = covariance_defects(covariance)
    bad = np.broadcast_to(bad, mask.shape) & mask if bad.ndim else (bad & mask)
    if np.any(bad):
        index = tuple(int(i[0]) for i in np.nonzero(bad))
        cov = np.broadcast_to(covariance, mask.shape + (3, 3))[index]
        raise ValueError(f"covariance at index {index}: expected symmetric positive definite, "
                         f"found {np.array2string(cov, precision=4)}")


def _fit_chunk(body_points, measured, covariance, mask):
    """Fit n poses: body_points, measured (n, P, 3); covariance (n, P, 3, 3) or None; mask (n, P)."""
    weights = np.eye(3) if covariance is None else invert_covariances(np.where(mask[..., None, None], covariance, np.eye(3)))
    weights = np.broadcast_to(weights, measured.shape + (3,)) * mask[..., None, None]
    body_points = np.where(mask[..., None], body_points, 0.0)
    measured = np.where(mask[..., None], measured, 0.0)
    scalar = np.where(mask, (weights[..., 0, 0] + weights[..., 1, 1] + weights[..., 2, 2]) / 3, 0.0)
    rotation, translation = weighted_kabsch(body_points, measured, scalar)
    # centre the measured points (a change of world origin) to keep the moment sums well scaled
    origin = (scalar[:, None, :] @ measured)[:, 0] / np.maximum(scalar.sum(axis=1), 1e-300)[:, None]
    moments = point_moments(body_points, measured - origin[:, None], weights)
    local = translation - origin
    iterations = 0
    deviation = np.abs(weights - scalar[..., None, None] * np.eye(3)).max(axis=(-1, -2))
    if np.any(deviation > 1e-12 * scalar):
        # anisotropic weights: the closed form is only the starting point
        rotation, local, normal, iterations = newton_refine(moments, rotation, local)
    else:
        normal = normal_and_gradient(moments, rotation, local)[0]
    residual = measured - body_points @ np.swapaxes(rotation, 1, 2) - translation[:, None]
    residual = np.where(mask[..., None], residual, 0.0)
    chi2 = np.sum(residual * (weights @ residual[..., None])[..., 0], axis=(1, 2))
    rms = np.sqrt(np.sum(residual ** 2, axis=(1, 2)) / np.maximum(mask.sum(axis=1), 1))
    return rotation, local + origin, normal, rms, chi2, spread_ratios(body_points, scalar), iterations


def _flat_source(array, batch_shape, tail):
    """An array broadcastable to batch_shape + tail as (rows, *tail) and the batch shape of its rows.

    Broadcast (size-1) batch axes are not expanded, so shared body points or covariances are not
    copied once per trial.
    """
    if array is None:
        return None
    a = np.asarray(array)
    a = a.reshape((1,) * (len(batch_shape) + len(tail) - a.ndim) + a.shape)
    own = a.shape[:len(batch_shape)]
    return np.ascontiguousarray(a).reshape((-1,) + a.shape[len(batch_shape):]), own


def _gather(source, batch_shape, index, tail):
    """Rows ``index`` (flat over batch_shape) of a source from :func:`_flat_source`, (n, *tail)."""
    if source is None:
        return None
    flat, own = source
    if own == tuple(batch_shape):
        rows = index
    else:
        parts = np.unravel_index(index, batch_shape) if batch_shape else ()
        rows = np.ravel_multi_index(tuple(np.where(o == 1, 0, u) for o, u in zip(own, parts)), own) if own else \
            np.zeros(len(index), dtype=int)
    return np.broadcast_to(flat[rows], (len(index),) + tuple(tail))


def fit_poses(body_points: np.ndarray, measured: np.ndarray, covariance: np.ndarray | None = None,
              mask: np.ndarray | None = None, collinear_ratio: float = COLLINEAR_RATIO) -> PoseFit:
    """Weighted least-squares rigid poses of bodies from their landmarks, with covariance.

    Starts from the closed-form Kabsch/Umeyama fit with scalar weights ``trace(S^-1)/3`` and,
    when the covariances are not isotropic, refines by Newton's method on SO(3) x R^3 with the
    full weights. The covariance is ``(J^T S^-1 J)^-1`` at the solution: the linearised
    propagation of the landmark covariances (see also :mod:`geometry.uncertainty`). Work is done
    in chunks of CHUNK_FITS fits so that temporaries stay small.

    Parameters
    ----------
    body_points : (..., P, 3) ndarray, mm, body frame (broadcast against ``measured``)
    measured : (..., P, 3) ndarray, mm, world frame; NaN rows are left out
    covariance : (..., P, 3, 3) ndarray, mm^2 (broadcast), or None for unit isotropic covariance
    mask : (..., P) bool, points to use (default: all with finite ``measured``)
    collinear_ratio : spread ratio below which the status is COLLINEAR

    Returns
    -------
    PoseFit

    Raises
    ------
    ValueError
        for a wrong shape or a used covariance that is not symmetric positive definite.
    """
    measured = np.asarray(measured, dtype=float)
    if measured.ndim < 2 or measured.shape[-1] != 3:
        raise ValueError(f"measured: expected shape (..., P, 3), found {measured.shape}")
    batch, n_pts = measured.shape[:-2], measured.shape[-2]
    usable = np.all(np.isfinite(measured), axis=-1)
    mask = usable if mask is None else (np.broadcast_to(mask, usable.shape) & usable)
    body = np.asarray(body_points, dtype=float)
    cov = None if covariance is None else np.asarray(covariance, dtype=float)
    if cov is not None:
        _check_covariances(cov, mask)
    total = int(np.prod(batch, dtype=int))
    out = [np.empty((total, 3, 3)), np.empty((total, 3)), np.empty((total, 6, 6)),
           np.empty(total), np.empty(total), np.empty(total)]
    iterations = np.zeros(total, dtype=int)
    sources = [_flat_source(a, batch, tail) for a, tail in
               ((body, (n_pts, 3)), (measured, (n_pts, 3)), (cov, (n_pts, 3, 3)), (mask, (n_pts,)))]
    for start in range(0, total, CHUNK_FITS):
        index = np.arange(start, min(start + CHUNK_FITS, total))
        part = _fit_chunk(*(_gather(src, batch, index, tail) for src, tail in
                            zip(sources, ((n_pts, 3), (n_pts, 3), (n_pts, 3, 3), (n_pts,)))))
        for target, value in zip(out, part[:6]):
            target[index] = value
        iterations[index] = part[6]
    n_points = mask.reshape(total, n_pts).sum(axis=1)
    return _assemble(*out, n_points, iterations, batch, collinear_ratio)


def _assemble(rotation, translation, normal, rms, chi2, ratio, n_points, iterations, batch, collinear_ratio):
    status = np.full(len(rotation), int(FitStatus.OK))
    status[iterations < 0] = int(FitStatus.NOT_CONVERGED)
    status[ratio < collinear_ratio] = int(FitStatus.COLLINEAR)
    status[n_points < 3] = int(FitStatus.TOO_FEW)
    covariance = np.full_like(normal, np.nan)
    good = status != FitStatus.TOO_FEW
    weak = status == FitStatus.COLLINEAR  # exactly collinear points: singular normal matrix
    covariance[good] = np.linalg.inv(np.where(weak[:, None, None], regularised(normal), normal)[good])
    rotation = np.where(good[:, None, None], rotation, np.nan)
    translation = np.where(good[:, None], translation, np.nan)
    shape = lambda a, tail=(): a.reshape(batch + tail)  # noqa: E731
    return PoseFit(shape(rotation, (3, 3)), shape(translation, (3,)), shape(covariance, (6, 6)),
                   shape(rms), shape(chi2), shape(n_points), shape(ratio), shape(status),
                   int(np.max(np.abs(iterations))) if len(iterations) else 0)


def pose_errors(rotation, translation, reference_rotation, reference_translation) -> np.ndarray:
    """Tangent-space error of poses against references: ``(t - t_ref, log(R @ R_ref^T))``.

    Parameters
    ----------
    rotation, reference_rotation : (..., 3, 3); translation, reference_translation : (..., 3) mm

    Returns
    -------
    (..., 6) ndarray (mm, rad)
    """
    delta = np.asarray(rotation) @ np.swapaxes(np.asarray(reference_rotation), -1, -2)
    return np.concatenate([np.asarray(translation) - reference_translation, matrix_to_rotvec(delta)], axis=-1)


def relative_poses(inferior_rotation, inferior_translation, superior_rotation, superior_translation,
                   inferior_covariance=None, superior_covariance=None):
    """Pose of the superior body in the inferior body's frame, ``T_inf^-1 T_sup``, with covariance.

    The fits of the two bodies are independent, so with ``d = t_sup - t_inf`` the relative
    tangent error (in the inferior frame) is ``J_s xi_s + J_i xi_i`` with
    ``J_s = diag(R_i^T, R_i^T)`` and ``J_i = [[-R_i^T, R_i^T [d]x], [0, -R_i^T]]``.

    Parameters
    ----------
    inferior_rotation, superior_rotation : (..., 3, 3)
    inferior_translation, superior_translation : (..., 3) mm
    inferior_covariance, superior_covariance : (..., 6, 6) or None (treated as exact)

    Returns
    -------
    rotation : (..., 3, 3); translation : (..., 3) mm; covariance : (..., 6, 6) or None
    """
    inv = np.swapaxes(np.asarray(inferior_rotation, dtype=float), -1, -2)
    offset = np.asarray(superior_translation, dtype=float) - inferior_translation
    rotation = inv @ superior_rotation
    translation = np.einsum("...ij,...j->...i", inv, offset)
    if inferior_covariance is None and superior_covariance is None:
        return rotation, translation, None
    zeros = np.zeros(inv.shape)
    j_sup = np.block([[inv, zeros], [zeros, inv]])
    j_inf = np.block([[-inv, inv @ skew(offset)], [zeros, -inv]])
    covariance = np.zeros(inv.shape[:-2] + (6, 6))
    for jac, cov in ((j_sup, superior_covariance), (j_inf, inferior_covariance)):
        if cov is not None:
            covariance = covariance + jac @ cov @ np.swapaxes(jac, -1, -2)
    return rotation, translation, covariance


def compose_poses(rotation_a, translation_a, rotation_b, translation_b):
    """``T_a @ T_b``: rotation (..., 3, 3) and translation (..., 3) mm."""
    rotation = np.asarray(rotation_a) @ rotation_b
    return rotation, np.einsum("...ij,...j->...i", rotation_a, translation_b) + translation_a


def transform_covariance(rotation, covariance):
    """Covariance of a pose after a rigid change of world frame by ``rotation`` (..., 3, 3)."""
    zeros = np.zeros(np.shape(rotation))
    jac = np.block([[rotation, zeros], [zeros, rotation]])
    return jac @ covariance @ np.swapaxes(jac, -1, -2)
