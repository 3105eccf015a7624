"""Reconciliation on the stored self-consistent truths and its outcomes."""

import numpy as np
import pytest

from solve.reconcile import ReconcileOptions, reconcile
from solve.reconcile_metric import whitening
from tests.reconcile.conftest import isotropic, truth_poses


@pytest.mark.parametrize("name, steps", [("consistent_small", 1), ("consistent_3step", 3)])
def test_exact_landmarks_return_the_truth(model, subject, name, steps):
    upright = truth_poses(subject, name, 0)
    final = truth_poses(subject, name, steps)
    landmarks = model.geometry(*final).landmark_position
    out = reconcile(model, upright, final, landmarks, isotropic(len(landmarks), 0.1), ReconcileOptions(n_steps=steps))
    assert out.status == "converged"
    assert np.abs(out.adjustment_mm).max() < 1e-6                       # acceptance: below 1e-6 mm
    assert out.result.largest_slack <= 1e-6 * out.result.largest_load_N  # zero slack
    assert out.statistics.chi2 < 1e-9 and out.statistics.p_value > 0.999
    assert len(out.statistics.suspects) == 0
    # the forces are the chain's deformed LP at the truth: group totals add up to its strand forces
    assert np.isclose(out.statistics.group_force_N.sum(), out.result.deformed.strand_force_N.sum())


def test_degrees_of_freedom_count_measurements_minus_determined_directions(model, subject):
    upright = truth_poses(subject, "consistent_small", 0)
    final = truth_poses(subject, "consistent_small", 1)
    landmarks = model.geometry(*final).landmark_position
    out = reconcile(model, upright, final, landmarks, isotropic(len(landmarks), 0.1))
    n_components = 3 * len(out.landmarks)
    # fewer posture directions than the 102 pose components: the equilibrium binds some of them
    assert n_components - 102 < out.statistics.dof < n_components
    assert np.all(out.statistics.group_se_N >= 0)


def test_iteration_limit_is_a_status_not_an_exception(model, subject):
    upright = truth_poses(subject, "consistent_small", 0)
    final = truth_poses(subject, "consistent_small", 1)
    landmarks = model.geometry(*final).landmark_position
    noisy = landmarks + np.random.default_rng(3).normal(0.0, 0.1, landmarks.shape)
    out = reconcile(model, upright, final, noisy, isotropic(len(landmarks), 0.1), ReconcileOptions(max_iterations=1))
    assert out.status in {"max_iterations", "stalled"} and out.message
    assert out.statistics is None and not out.converged


def test_caller_mistakes_raise(model, subject):
    upright = truth_poses(subject, "consistent_small", 0)
    with pytest.raises(ValueError, match="landmarks: expected"):
        reconcile(model, upright, upright, np.zeros((3, 3)), np.zeros((3, 3, 3)))
    with pytest.raises(ValueError, match="max_iterations"):
        ReconcileOptions(max_iterations=0)


def test_whitening_inverts_each_block():
    cov = np.array([[[4.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 1.0]], [[1.0, 0, 0], [0, 9.0, 0], [0, 0, 0.25]]])
    w = whitening(cov).toarray()
    assert np.allclose(w[:3, :3] @ cov[0], np.eye(3)) and np.allclose(w[3:, 3:] @ cov[1], np.eye(3))
    assert np.allclose(w[:3, 3:], 0.0)
