"""The registration's error, common to every body of a posture (geometry.nodes)."""

import numpy as np
import pandas as pd

from geometry.nodes import (
    body_model,
    build_node_sets,
    registration_point_jacobian,
    registration_pose_jacobian,
    registration_table,
    split_registration_share,
    upright_frame_readings,
)
from geometry.rotations import matrix_to_rotvec, rotvec_to_matrix
from spinal.subject import load_subject
from tests.geometry.test_nodes_cli import SUBJECT, TRUTH


def _registration(seed: int = 0):
    rng = np.random.default_rng(seed)
    return rotvec_to_matrix(rng.normal(0.0, 0.3, 3)), rng.normal(0.0, 20.0, 3), rng


def test_point_jacobian_is_the_registered_points_motion():
    """``G' (m - g)`` with G, g moved by a small left perturbation (dg, dtheta), against J (dg, dtheta)."""
    turn, shift, rng = _registration()
    measured = rng.normal(0.0, 200.0, (5, 3))
    points = (measured - shift) @ turn
    delta = np.r_[rng.normal(0.0, 1e-3, 3), rng.normal(0.0, 1e-5, 3)]
    moved = (measured - shift - delta[:3]) @ (rotvec_to_matrix(delta[3:]) @ turn)
    predicted = registration_point_jacobian(turn, points) @ delta
    assert np.abs(moved - points - predicted).max() < 1e-3 * np.abs(predicted).max()


def test_pose_jacobian_is_the_registered_poses_motion():
    """Poses (R, t) registered as ``(G' R, G' (t - g))``: their tangent error (geometry.pose: t + dt,
    exp([dtheta]x) R) per registration error, against the finite motion."""
    turn, shift, rng = _registration(1)
    rotations = rotvec_to_matrix(rng.normal(0.0, 0.5, (4, 3)))
    translations = rng.normal(0.0, 200.0, (4, 3))
    registered_r, registered_t = turn.T @ rotations, (translations - shift) @ turn
    delta = np.r_[rng.normal(0.0, 1e-3, 3), rng.normal(0.0, 1e-5, 3)]
    perturbed = rotvec_to_matrix(delta[3:]) @ turn
    moved_r, moved_t = perturbed.T @ rotations, (translations - shift - delta[:3]) @ perturbed
    found = np.concatenate([moved_t - registered_t,
                            matrix_to_rotvec(moved_r @ np.swapaxes(registered_r, 1, 2))], axis=1)
    predicted = registration_pose_jacobian(turn, registered_t) @ delta
    assert np.abs(found - predicted).max() < 1e-3 * np.abs(predicted).max()
    assert np.abs(found[:, 3:] - predicted[:, 3:]).max() < 1e-3 * np.abs(predicted[:, 3:]).max()


def _noisy_postures(seed: int = 2, sigma: float = 0.1):
    subject = load_subject(SUBJECT)
    model = body_model(subject.bodies, subject.landmarks)
    truth = pd.read_csv(TRUTH, comment="#")
    names = list(subject.landmarks["landmark"])
    rng = np.random.default_rng(seed)
    measured = np.stack([truth[truth.posture == p].set_index("landmark").loc[names, ["X_mm", "Y_mm", "Z_mm"]]
                         .to_numpy(float) for p in ("flexion.0", "flexion.1")])
    measured = measured + rng.normal(0.0, sigma, measured.shape)
    covariance = np.broadcast_to(np.eye(3) * sigma ** 2, measured.shape + (3,)).copy()
    return model, measured, covariance


def test_split_gives_back_the_fits_own_covariances():
    """primary.csv's pose covariances = each fit's own + J Sigma_G J'; the split recovers the fit's own
    (NodeSets.fits) and leaves the ground bodies at zero."""
    model, measured, covariance = _noisy_postures()
    nodes = build_node_sets(model, 1, measured=measured, covariance=covariance, measured_steps=(0, 1))
    for step in (0, 1):
        own, jacobian = split_registration_share(nodes.covariance[step], nodes.translation[step],
                                                 nodes.registration.rotation[step],
                                                 nodes.registration.covariance[step])
        fitted = nodes.source[step] == "fit"
        assert fitted.sum() >= 17 and np.all(nodes.source[step][~fitted] == "ground")
        scale = np.abs(nodes.covariance[step]).max()
        assert np.abs(own[fitted] - nodes.fits.covariance[step][fitted]).max() < 1e-9 * scale
        assert not own[~fitted].any() and not jacobian[~fitted].any()
        share = nodes.covariance[step][fitted] - own[fitted]
        assert np.trace(share, axis1=1, axis2=2).min() > 0.05 * np.trace(own[fitted], axis1=1, axis2=2).min()


def test_registered_readings_carry_their_registrations_error():
    """A posture's readings registered on its ground landmarks: the jacobian is the point jacobian at the
    registered points and the covariance that of the ground fit of spinal nodes."""
    model, measured, covariance = _noisy_postures(3)
    readings = upright_frame_readings(model, measured[1], covariance[1])
    nodes = build_node_sets(model, 1, measured=measured, covariance=covariance, measured_steps=(0, 1))
    scale = np.abs(nodes.registration.covariance[1]).max()
    assert np.allclose(readings.registration_covariance, nodes.registration.covariance[1], rtol=0, atol=1e-9 * scale)
    assert np.allclose(readings.jacobian, registration_point_jacobian(nodes.registration.rotation[1],
                                                                      readings.points), rtol=0, atol=1e-12)
    table = registration_table(nodes, ["flexion.0", "flexion.1"], (0, 1))
    assert list(table["step"]) == [0, 1] and list(table["posture"]) == ["flexion.0", "flexion.1"]
    assert np.allclose(table[["X_mm", "Y_mm", "Z_mm"]], nodes.registration.translation, rtol=0, atol=1e-12)
    assert np.isclose(table["cov_rz_rz_rad2"].iloc[1], nodes.registration.covariance[1, 5, 5], rtol=1e-12)
