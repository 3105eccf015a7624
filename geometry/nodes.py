"""Node sets per step: primary nodes (poses) and secondary nodes (world points) of every body.

Sources of a body's pose at a step (issue 4 point 3):

* ``landmarks``: fitted to its measured landmarks (geometry.pose), the posture first registered
  to the subject's upright frame through the ground bodies (sacrum and pelvis, fixed);
* ``primary``: a prescribed primary node (thesis MJJ3: "co-ordinate data must be specified for
  all the steps of movement for the primary nodes ... the secondary nodes need only to be
  defined for the initial position", App. 3);
* ``mixed``: the fit where the body has enough usable landmarks, the prescribed pose otherwise.

Secondary nodes always follow from the body frame, ``world = R @ body + X`` (MJJ3 lines 442-477,
``XSC = C[1,1]*XS + C[2,1]*YS + C[3,1]*ZS + XPC`` with ``R = C^T``), so every body stays rigid.
Steps between two known steps are interpolated (geometry.increments).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pandas as pd

from geometry.consistency import Consistency, group_members, rigid_consistency
from geometry.increments import interpolate_column, interpolate_covariance
from geometry.pose import COLLINEAR_RATIO, FitStatus, PoseFit, fit_poses, transform_covariance
from geometry.rotations import body_to_world, matrix_to_quaternion, matrix_to_thesis_angles, quaternion_to_matrix, skew

MODES = ("landmarks", "primary", "mixed")
TANGENT = ("tx", "ty", "tz", "rx", "ry", "rz")
_UNIT = {(True, True): "mm2", (True, False): "mm_rad", (False, True): "mm_rad", (False, False): "rad2"}
COVARIANCE_COLUMNS = tuple(f"cov_{a}_{b}_{_UNIT[(a[0] == 't', b[0] == 't')]}"
                           for i, a in enumerate(TANGENT) for b in TANGENT[i:])
PRIMARY_COLUMNS = ("step", "body", "X_mm", "Y_mm", "Z_mm", "qw", "qx", "qy", "qz",
                   "alpha_rad", "beta_rad", "gamma_rad") + COVARIANCE_COLUMNS
SECONDARY_COLUMNS = ("step", "landmark", "body", "X_mm", "Y_mm", "Z_mm")
CONSISTENCY_COLUMNS = ("posture", "body", "landmark", "distance_change_mm", "flagged")
REGISTRATION_COLUMNS = ("posture", "step", "X_mm", "Y_mm", "Z_mm", "qw", "qx", "qy", "qz") + COVARIANCE_COLUMNS
PRIMARY_BODY_EXCLUDED = ("pelvis",)  # issue 4 point 3: primary nodes head, T1..L5 and the fixed sacrum


class NodeInputError(ValueError):
    """The inputs cannot give a node set; the fields say where (for a caller to name file and row).

    kind : 'too_few' (a body without a usable pose), 'no_step0', 'no_ground' (a posture that cannot be
        registered), 'step_order' (a known step beyond the final step)
    posture : index into the measured postures, or None; step : step number or None
    body : body name or None; landmarks : indices of the landmarks concerned (may be empty)
    """

    def __init__(self, message, *, kind, posture=None, step=None, body=None, landmarks=()):
        super().__init__(message)
        self.kind, self.posture, self.step, self.body, self.landmarks = kind, posture, step, body, tuple(landmarks)


@dataclass(frozen=True)
class BodyModel:
    """Arrays of a subject's rigid bodies and their body-frame landmarks.

    bodies : (B,) names; inferior : (B,) int (-1 = ground); rotation0 : (B, 3, 3), translation0 : (B, 3) mm
    landmarks : (L,) ids; landmark_body : (L,) int; body_frame : (L, 3) mm
    """

    bodies: tuple
    inferior: np.ndarray
    rotation0: np.ndarray
    translation0: np.ndarray
    landmarks: tuple
    landmark_body: np.ndarray
    body_frame: np.ndarray
    members: np.ndarray = field(repr=False, default=None)

    @property
    def ground(self) -> np.ndarray:
        """(B,) bool: fixed bodies (no inferior neighbour)."""
        return self.inferior < 0

    def upright_points(self) -> np.ndarray:
        """World positions of all landmarks in the upright posture, (L, 3) mm."""
        return world_points(self, self.rotation0, self.translation0)


def body_model(bodies: pd.DataFrame, landmarks: pd.DataFrame) -> BodyModel:
    """Build a :class:`BodyModel` from subject tables (docs/subject_schema.md).

    Parameters
    ----------
    bodies : DataFrame with body, inferior, X_mm, Y_mm, Z_mm, qw, qx, qy, qz
    landmarks : DataFrame with landmark, body, x_mm, y_mm, z_mm
    """
    names = tuple(str(b) for b in bodies["body"])
    index = {b: i for i, b in enumerate(names)}
    inferior = np.array([index.get(str(x), -1) if isinstance(x, str) and x else -1 for x in bodies["inferior"]])
    unknown = sorted(set(map(str, landmarks["body"])) - set(names))
    if unknown:
        raise ValueError(f"landmarks: expected bodies from the bodies table, found {unknown}")
    landmark_body = np.array([index[str(b)] for b in landmarks["body"]], dtype=int)
    quat = bodies[["qw", "qx", "qy", "qz"]].to_numpy(dtype=float)
    return BodyModel(names, inferior, quaternion_to_matrix(quat),
                     bodies[["X_mm", "Y_mm", "Z_mm"]].to_numpy(dtype=float),
                     tuple(str(x) for x in landmarks["landmark"]), landmark_body,
                     landmarks[["x_mm", "y_mm", "z_mm"]].to_numpy(dtype=float),
                     group_members(landmark_body, len(names)))


def world_points(model: BodyModel, rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """Secondary nodes ``R[body] @ b + X[body]`` (MJJ3 lines 444-446).

    Parameters
    ----------
    rotation : (..., B, 3, 3); translation : (..., B, 3) mm

    Returns
    -------
    (..., L, 3) ndarray, mm
    """
    return body_to_world(np.take(rotation, model.landmark_body, axis=-3),
                         np.take(translation, model.landmark_body, axis=-2), model.body_frame)


def _grouped(model: BodyModel, values: np.ndarray, fill, tail_ndim: int) -> np.ndarray:
    axis = values.ndim - 1 - tail_ndim
    out = np.take(values, np.where(model.members < 0, 0, model.members), axis=axis)
    return np.where((model.members < 0).reshape(model.members.shape + (1,) * tail_ndim), fill, out)


def fit_postures(model: BodyModel, measured: np.ndarray, covariance: np.ndarray,
                 collinear_ratio: float = COLLINEAR_RATIO) -> PoseFit:
    """Pose of every body in every measured posture, in the measurement frame.

    Parameters
    ----------
    measured : (K, L, 3) mm, NaN where a landmark was not read; covariance : (K, L, 3, 3) mm^2

    Returns
    -------
    PoseFit with batch shape (K, B)
    """
    cov = np.where(np.isfinite(measured)[..., None], covariance, np.eye(3)[None, None])
    return fit_poses(_grouped(model, model.body_frame, 0.0, 1), _grouped(model, measured, np.nan, 1),
                     _grouped(model, cov, np.eye(3), 2), collinear_ratio=collinear_ratio)


def register_postures(model: BodyModel, measured: np.ndarray, covariance: np.ndarray) -> PoseFit:
    """Rigid transform from the subject's upright frame to each posture's measurement frame.

    All landmarks of the ground bodies (sacrum and pelvis, fixed together) are fitted as one body
    whose "body frame" is the upright world frame.

    Returns
    -------
    PoseFit with batch shape (K,): ``measured = G @ upright + g``
    """
    ground = model.ground[model.landmark_body]
    upright = model.upright_points()[ground]
    return fit_poses(upright, measured[:, ground], covariance[:, ground])


@dataclass(frozen=True)
class NodeSets:
    """Node sets per step with their sources and checks.

    steps : (S,) int, 0..final; rotation : (S, B, 3, 3); translation : (S, B, 3) mm
    covariance : (S, B, 6, 6) tangent space (mm, rad), zero for prescribed and ground bodies
    source : (S, B) str: 'fit', 'prescribed', 'ground' or 'interpolated'
    fits : PoseFit (K, B) of the measured postures moved into the upright frame, covariance without the
        registration's share (use these for relative poses); None without measured postures
    consistency : Consistency of each measured posture against the reference one (K-1 leading), or None
    registration : PoseFit (K,) upright frame -> measurement frame of each posture, or None
    """

    model: BodyModel
    steps: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    covariance: np.ndarray
    source: np.ndarray
    fits: PoseFit | None
    consistency: Consistency | None
    consistency_postures: tuple
    reference_posture: int | None
    registration: PoseFit | None = None

    def registered_landmarks(self, measured: np.ndarray, covariance: np.ndarray, posture: int):
        """Readings of measured posture ``posture`` in the upright frame: points (L, 3) mm, covariances."""
        return to_upright_frame(self.registration.rotation[posture], self.registration.translation[posture],
                                measured, covariance)


def to_upright_frame(rotation: np.ndarray, translation: np.ndarray, measured: np.ndarray, covariance: np.ndarray):
    """Readings (L, 3) mm and covariances (L, 3, 3) mm^2 moved by the inverse of a registration
    ``measured = G @ upright + g`` (:func:`register_postures`) into the upright frame."""
    points = (measured - translation) @ rotation
    return points, np.swapaxes(rotation, 0, 1) @ covariance @ rotation


def registration_point_jacobian(rotation: np.ndarray, points: np.ndarray) -> np.ndarray:
    """How points registered into the upright frame move per error of the registration.

    Parameters
    ----------
    rotation : (3, 3) G of the registration ``measured = G @ upright + g`` (:func:`register_postures`)
    points : (N, 3) mm, the registered points ``G' (measured - g)``

    Returns
    -------
    (N, 3, 6) ndarray, mm per (mm, mm, mm, rad, rad, rad) of the registration's left perturbation
    (dg, dtheta) (geometry.pose: ``g + dg``, ``exp([dtheta]x) G``): ``[-G', [p]x G']``
    (from ``G' exp(-[dtheta]x) (measured - g - dg)`` to first order, with ``G' [m - g]x = [p]x G'``).
    The error is common to every point of the posture.
    """
    turn = np.broadcast_to(np.swapaxes(rotation, -1, -2), points.shape[:-1] + (3, 3))
    return np.concatenate([-turn, skew(points) @ turn], axis=-1)


def registration_pose_jacobian(rotation: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """(B, 6, 6) tangent error of poses registered into the upright frame (translations (B, 3) mm, registered)
    per error of the registration: ``[[-G', [t]x G'], [0, -G']]`` (:func:`registration_point_jacobian`
    for the origin, and ``G' exp(-[dtheta]x) R = exp(-[G' dtheta]x) G' R`` for the rotation)."""
    top = registration_point_jacobian(rotation, translations)
    turn = np.broadcast_to(np.swapaxes(rotation, -1, -2), top.shape[:-2] + (3, 3))
    return np.concatenate([top, np.concatenate([np.zeros(turn.shape), -turn], axis=-1)], axis=-2)


def split_registration_share(covariance: np.ndarray, translations: np.ndarray, rotation: np.ndarray,
                             registration_covariance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A registered step's pose covariances split into the fits' own and the registration's common error.

    Parameters
    ----------
    covariance : (B, 6, 6) tangent (mm, rad), the node sets' (each body's fit plus its copy of the
        registration's share, :func:`build_node_sets`; zero for ground and prescribed bodies)
    translations : (B, 3) mm, the registered poses' origins
    rotation, registration_covariance : (3, 3) G and (6, 6) Sigma_G of the step's registration

    Returns
    -------
    own : (B, 6, 6), ``covariance - J Sigma_G J'``
    jacobian : (B, 6, 6) J (:func:`registration_pose_jacobian`), zero for the bodies whose covariance is
        zero (they were not fitted)
    """
    fitted = (np.abs(covariance).max(axis=(1, 2)) > 0)[:, None, None]
    jacobian = np.where(fitted, registration_pose_jacobian(rotation, np.nan_to_num(translations)), 0.0)
    own = covariance - jacobian @ registration_covariance @ np.swapaxes(jacobian, -1, -2)
    return 0.5 * (own + np.swapaxes(own, -1, -2)), jacobian


class RegisteredReadings(NamedTuple):
    """One posture's readings in the upright frame and the error their registration shares.

    points : (L, 3) mm; covariance : (L, 3, 3) mm^2, each reading's own (turned into the upright frame)
    jacobian : (L, 3, 6) their motion per registration error (:func:`registration_point_jacobian`)
    registration_covariance : (6, 6) (mm, rad) of that error, common to all the readings
    """

    points: np.ndarray
    covariance: np.ndarray
    jacobian: np.ndarray
    registration_covariance: np.ndarray


def upright_frame_readings(model: BodyModel, measured: np.ndarray, covariance: np.ndarray) -> RegisteredReadings:
    """One posture's readings (L, 3) mm, (L, 3, 3) mm^2 registered on its ground landmarks and moved into
    the upright frame, as the node sets' poses are; NodeInputError with fewer than 3 ground landmarks."""
    registration = register_postures(model, measured[None], covariance[None])
    if registration.n_points[0] < 3:
        raise NodeInputError("fewer than 3 landmarks read on the ground bodies (sacrum, pelvis); cannot "
                             "register the posture to the upright frame", kind="no_ground", posture=0, step=None)
    points, cov = to_upright_frame(registration.rotation[0], registration.translation[0], measured, covariance)
    return RegisteredReadings(points, cov, registration_point_jacobian(registration.rotation[0], points),
                              registration.covariance[0])


def _pose_sources(model, mode, fits, measured_steps, prescribed, registration_share=None):
    """Known poses per step: dict step -> (rotation (B,3,3), translation (B,3), cov (B,6,6), source (B,))."""
    known = {}
    b = len(model.bodies)
    for step, (rotation, translation) in (prescribed or {}).items():
        if mode == "landmarks":
            break
        given = np.all(np.isfinite(translation), axis=-1)
        known[step] = (rotation.copy(), translation.copy(), np.zeros((b, 6, 6)),
                       np.where(given, "prescribed", ""))
    if fits is None or mode == "primary":  # primary mode: measured postures serve the consistency check only
        return known
    usable = (fits.status == FitStatus.OK) | (fits.status == FitStatus.COLLINEAR)
    for k, step in enumerate(measured_steps):
        rotation, translation, cov, source = known.get(step, (np.full((b, 3, 3), np.nan), np.full((b, 3), np.nan),
                                                              np.zeros((b, 6, 6)), np.full(b, "", dtype=object)))
        take = usable[k]
        if mode == "mixed":  # a prescribed pose beats a fit whose rotation is poorly determined
            take = take & ~((fits.status[k] == FitStatus.COLLINEAR) & (source == "prescribed"))
        rotation[take], translation[take] = fits.rotation[k][take], fits.translation[k][take]
        cov[take] = fits.covariance[k][take] + registration_share[k][take]
        known[step] = (rotation, translation, cov, np.where(take, "fit", source).astype(object))
    return known


def _registered(model, fits, registration, k):
    """Fits of posture k moved into the upright frame, ``T' = G^-1 T``, and the registration's share.

    Returns the moved PoseFit (its covariance the fit's own, turned into the upright frame) and
    the covariance (B, 6, 6) that the registration adds to the absolute poses.

    With left perturbations of the fit (xi) and of the registration G (xi_g, independent: other
    landmarks), ``xi' = diag(G^T, G^T) xi + [[-G^T, G^T [t - g]x], [0, -G^T]] xi_g``. The
    registration error is common to all bodies of a posture; the per-body covariances carry it but
    not the correlation it induces between bodies (relative poses are free of it).
    """
    g_inv = np.swapaxes(registration.rotation[k], -1, -2)
    offset = fits.translation[k] - registration.translation[k]
    rotation = g_inv @ fits.rotation[k]
    translation = np.einsum("ij,bj->bi", g_inv, offset)
    covariance = transform_covariance(np.broadcast_to(g_inv, rotation.shape), fits.covariance[k])
    jac = registration_pose_jacobian(registration.rotation[k], np.nan_to_num(translation))
    added = jac @ registration.covariance[k] @ np.swapaxes(jac, -1, -2)
    return PoseFit(rotation, translation, covariance, fits.rms_residual_mm[k], fits.chi2[k], fits.n_points[k],
                   fits.spread_ratio[k], fits.status[k], fits.iterations), added


def _stack_fits(parts: list[PoseFit]) -> PoseFit:
    names = ("rotation", "translation", "covariance", "rms_residual_mm", "chi2", "n_points", "spread_ratio", "status")
    return PoseFit(*(np.stack([getattr(p, n) for p in parts]) for n in names), parts[0].iterations)


def build_node_sets(model: BodyModel, final_step: int, *, measured: np.ndarray | None = None,
                    covariance: np.ndarray | None = None, measured_steps=(), prescribed=None,
                    mode: str = "landmarks", collinear_ratio: float = COLLINEAR_RATIO) -> NodeSets:
    """Primary and secondary node sets for steps 0..final_step.

    Parameters
    ----------
    model : BodyModel
    final_step : last step n (>= every known step)
    measured : (K, L, 3) mm landmark readings per measured posture (NaN = not read), or None
    covariance : (K, L, 3, 3) mm^2
    measured_steps : (K,) int, the step of each measured posture
    prescribed : dict step -> (rotation (B, 3, 3), translation (B, 3) mm), NaN for bodies not given
    mode : 'landmarks', 'primary' or 'mixed'
    collinear_ratio : spread ratio of a body's landmarks below which its fit is flagged COLLINEAR

    Returns
    -------
    NodeSets

    Raises
    ------
    NodeInputError
        when a body has no usable pose at a known step, step 0 is missing, a posture cannot be
        registered, or a known step lies beyond ``final_step``.
    """
    if mode not in MODES:
        raise ValueError(f"mode: expected one of {', '.join(MODES)}, found {mode!r}")
    measured_steps = [int(s) for s in measured_steps]
    fits = registration = registration_share = None
    if measured is not None and len(measured_steps):
        registration = register_postures(model, measured, covariance)
        for k, ok in enumerate(registration.n_points >= 3):
            if not ok:
                raise NodeInputError(f"posture {k}: fewer than 3 landmarks read on the ground bodies "
                                     f"(sacrum, pelvis); cannot register it to the upright frame",
                                     kind="no_ground", posture=k, step=measured_steps[k])
        raw = fit_postures(model, measured, covariance, collinear_ratio)
        moved = [_registered(model, raw, registration, k) for k in range(len(measured_steps))]
        fits = _stack_fits([m[0] for m in moved])
        registration_share = np.stack([m[1] for m in moved])
    known = _pose_sources(model, mode, fits, measured_steps, prescribed, registration_share)
    _check_known(model, known, final_step, fits, measured_steps)
    steps, rotation, translation, cov, source = _fill_steps(model, known, final_step)
    consistency, cons_postures, reference = _consistency(model, measured, covariance, measured_steps)
    return NodeSets(model, steps, rotation, translation, cov, source, fits, consistency, cons_postures, reference,
                    registration)


def _check_known(model, known, final_step, fits, measured_steps):
    if 0 not in known:
        raise NodeInputError("no step 0 (upright posture): expected landmarks or poses for step 0",
                             kind="no_step0")
    beyond = [s for s in known if s > final_step or s < 0]
    if beyond:
        raise NodeInputError(f"step {beyond[0]}: expected steps 0..{final_step}", kind="step_order", step=beyond[0])
    for step in sorted(known):
        rotation, translation, _, source = known[step]
        missing = [b for b in range(len(model.bodies)) if not model.ground[b] and source[b] == ""]
        if missing:
            body = model.bodies[missing[0]]
            k = measured_steps.index(step) if step in measured_steps else None
            used = []
            if k is not None:
                used = [int(i) for i in np.flatnonzero(model.landmark_body == missing[0])]
            n = 0 if k is None or fits is None else int(fits.n_points[k, missing[0]])
            why = (f"has {n} usable landmarks (at least 3 needed)" if n < 3 else
                   f"has {n} landmarks but its fit did not converge")
            raise NodeInputError(f"step {step}: body {body} {why} and no prescribed primary node",
                                 kind="too_few", posture=k, step=step, body=body, landmarks=used)


def _fill_steps(model, known, final_step):
    b = len(model.bodies)
    steps = np.arange(final_step + 1)
    rotation = np.empty((len(steps), b, 3, 3))
    translation = np.empty((len(steps), b, 3))
    cov = np.zeros((len(steps), b, 6, 6))
    source = np.empty((len(steps), b), dtype=object)
    anchors = sorted(known)
    ground = model.ground
    for step in anchors:
        r, t, c, s = known[step]
        r[ground], t[ground], c[ground] = model.rotation0[ground], model.translation0[ground], 0.0  # fixed
        rotation[step], translation[step], cov[step] = r, t, c
        source[step] = np.where(ground, "ground", s)
    for low, high in zip(anchors[:-1], anchors[1:]):
        if high - low > 1:
            s = (np.arange(low + 1, high) - low) / (high - low)
            r, t = interpolate_column(rotation[low], translation[low], rotation[high], translation[high],
                                      model.inferior, s)
            rotation[low + 1:high], translation[low + 1:high] = r, t
            cov[low + 1:high] = interpolate_covariance(cov[low], cov[high], s)
            source[low + 1:high] = np.where(ground, "ground", "interpolated")
    if anchors[-1] < final_step:  # after the last known step the column holds still
        rotation[anchors[-1] + 1:], translation[anchors[-1] + 1:] = rotation[anchors[-1]], translation[anchors[-1]]
        cov[anchors[-1] + 1:], source[anchors[-1] + 1:] = cov[anchors[-1]], source[anchors[-1]]
    return steps, rotation, translation, cov, source


def _consistency(model, measured, covariance, measured_steps):
    """Each measured posture against the reference (the lowest step): Consistency (K-1, ...)."""
    if measured is None or len(measured_steps) < 2:
        return None, (), None
    reference = int(np.argmin(measured_steps))
    others = tuple(k for k in range(len(measured_steps)) if k != reference)
    result = rigid_consistency(model.landmark_body, len(model.bodies),
                               measured[reference][None], measured[list(others)],
                               covariance[reference][None], covariance[list(others)])
    return result, others, reference


def primary_table(nodes: NodeSets) -> pd.DataFrame:
    """Primary nodes: step, body, X_mm .. qz, alpha_rad, beta_rad, gamma_rad and 21 covariance terms.

    The pelvis is left out (fixed with the sacrum). Angles are NaN where the thesis convention
    cannot represent the orientation (geometry.rotations).
    """
    keep = np.array([b not in PRIMARY_BODY_EXCLUDED for b in nodes.model.bodies])
    n_steps = len(nodes.steps)
    r, t, c = nodes.rotation[:, keep], nodes.translation[:, keep], nodes.covariance[:, keep]
    rows, cols = np.triu_indices(6)
    data = {"step": np.repeat(nodes.steps, keep.sum()),
            "body": np.tile(np.array(nodes.model.bodies, dtype=object)[keep], n_steps)}
    for name, values in zip(("X_mm", "Y_mm", "Z_mm"), t.reshape(-1, 3).T):
        data[name] = values
    for name, values in zip(("qw", "qx", "qy", "qz"), matrix_to_quaternion(r).reshape(-1, 4).T):
        data[name] = values
    for name, values in zip(("alpha_rad", "beta_rad", "gamma_rad"), matrix_to_thesis_angles(r).reshape(-1, 3).T):
        data[name] = values
    flat = c.reshape(-1, 6, 6)
    for name, i, j in zip(COVARIANCE_COLUMNS, rows, cols):
        data[name] = flat[:, i, j]
    return pd.DataFrame(data, columns=list(PRIMARY_COLUMNS))


def secondary_table(nodes: NodeSets) -> pd.DataFrame:
    """Secondary nodes: step, landmark, body, X_mm, Y_mm, Z_mm (every landmark at every step)."""
    points = world_points(nodes.model, nodes.rotation, nodes.translation)        # (S, L, 3)
    n_steps, n_marks = points.shape[:2]
    bodies = np.array(nodes.model.bodies, dtype=object)[nodes.model.landmark_body]
    return pd.DataFrame({"step": np.repeat(nodes.steps, n_marks),
                         "landmark": np.tile(np.array(nodes.model.landmarks, dtype=object), n_steps),
                         "body": np.tile(bodies, n_steps),
                         "X_mm": points[..., 0].ravel(), "Y_mm": points[..., 1].ravel(),
                         "Z_mm": points[..., 2].ravel()},
                        columns=list(SECONDARY_COLUMNS))


def registration_table(nodes: NodeSets, posture_names, steps) -> pd.DataFrame:
    """Each measured posture's registration ``measured = G @ upright + g``: posture, step, g (X_mm, Y_mm,
    Z_mm), G (qw..qz) and the 21 terms of its 6x6 covariance (tangent (dg, dtheta), mm and rad). Its
    error is common to every body of the posture; primary.csv's covariances carry each body's copy
    of it (:func:`split_registration_share` takes it out again)."""
    reg = nodes.registration
    if reg is None:
        return pd.DataFrame({c: pd.Series(dtype=str if c == "posture" else float) for c in REGISTRATION_COLUMNS})
    rows, cols = np.triu_indices(6)
    data = {"posture": list(posture_names), "step": [int(s) for s in steps]}
    data |= dict(zip(("X_mm", "Y_mm", "Z_mm"), reg.translation.T))
    data |= dict(zip(("qw", "qx", "qy", "qz"), matrix_to_quaternion(reg.rotation).T))
    data |= {name: reg.covariance[:, i, j] for name, i, j in zip(COVARIANCE_COLUMNS, rows, cols)}
    return pd.DataFrame(data, columns=list(REGISTRATION_COLUMNS))


def consistency_table(nodes: NodeSets, posture_names) -> pd.DataFrame:
    """Consistency rows: per posture and landmark tested, plus one row per body (landmark = body name).

    Landmark rows: distance_change_mm = median |change of distance| over its pairs; body rows:
    the RMS change over the body's pairs, flagged = the body's flag.
    """
    result = nodes.consistency
    if result is None:
        return pd.DataFrame({c: pd.Series(dtype=t) for c, t in zip(CONSISTENCY_COLUMNS, (str, str, str, float, bool))})
    model = nodes.model
    frames = []
    for row, k in enumerate(nodes.consistency_postures):
        tested = np.isfinite(result.distance_change_mm[row])
        body_ok = np.isfinite(result.body_rms_change_mm[row])
        frames.append(pd.DataFrame({
            "posture": posture_names[k],
            "body": np.array(model.bodies, dtype=object)[model.landmark_body[tested]],
            "landmark": np.array(model.landmarks, dtype=object)[tested],
            "distance_change_mm": result.distance_change_mm[row][tested],
            "flagged": result.flagged[row][tested]}))
        frames.append(pd.DataFrame({
            "posture": posture_names[k], "body": np.array(model.bodies, dtype=object)[body_ok],
            "landmark": np.array(model.bodies, dtype=object)[body_ok],
            "distance_change_mm": result.body_rms_change_mm[row][body_ok],
            "flagged": result.body_flagged[row][body_ok]}))
    return pd.concat(frames, ignore_index=True)[list(CONSISTENCY_COLUMNS)]
