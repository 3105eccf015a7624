"""The complete model from poses (solve.chain)."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from geometry.rotations import quaternion_to_matrix
from solve.chain import CompleteModel, carry_with_inferior
from solve.structural.incremental import shift_moments
from spinal.subject import load_subject

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data" / "boy11"


@pytest.fixture(scope="module")
def model():
    return CompleteModel.from_subject(load_subject(SAMPLE))


def posture_steps(model, steps):
    post = pd.read_csv(SAMPLE / "postures" / "flexion.csv", comment="#")
    P, R = [], []
    for k in steps:
        f = post[post.step == k].set_index("body").loc[model.body_names]
        P.append(f[["X_mm", "Y_mm", "Z_mm"]].to_numpy(float))
        R.append(quaternion_to_matrix(f[["qw", "qx", "qy", "qz"]].to_numpy(float)))
    return np.array(P), np.array(R)


def test_no_movement_closes_without_slack(model):
    P, R = posture_steps(model, [0, 0])
    result = model.run(P, R, tables=False)
    assert result.upright.status == "optimal" and result.deformed.status == "optimal"
    assert result.largest_slack < 1e-6 * result.largest_load_N
    np.testing.assert_allclose(result.deformed.strand_force_N.sum(), result.upright.strand_force_N.sum(), rtol=1e-6)


def test_prescribed_flexion_is_not_self_consistent_and_the_slack_says_so(model):
    P, R = posture_steps(model, [0, 1])
    result = model.run(P, R, tables=False)
    assert result.deformed.status == "optimal"
    assert result.largest_slack > 1.0                      # N: the thesis-style posture does not close


def test_equation_residual_matches_the_lp_slack_for_its_forces(model):
    P, R = posture_steps(model, [0, 1])
    result = model.run(P, R, tables=False)
    missing = model.equation_residual(P, R, result.upright, result.deformed.strand_force_N)
    head = model.body_names.index("head")
    rows = [i for i, b in enumerate(model.lp.layout.movable) if b != head]
    # the bodies other than the head: missing wrench = slack, up to the head/T1 reaction the LP chose on T1
    t1 = rows[0]
    others = [r for r in rows if r != t1]
    np.testing.assert_allclose(missing[others], result.deformed.slack.reshape(-1, 6)[others], atol=1e-6)


def test_carry_and_move_moments():
    turn = quaternion_to_matrix(np.array([[np.cos(0.2), np.sin(0.2), 0, 0]]))
    wrench = np.array([[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]])
    carried = carry_with_inferior(wrench, np.eye(3)[None], turn)
    np.testing.assert_allclose(carried[0, :3], turn[0] @ wrench[0, :3])
    moved = shift_moments(wrench, np.zeros((1, 3)), np.array([[1.0, 0, 0]]))
    np.testing.assert_allclose(moved[0, 3:], wrench[0, 3:] + np.cross([-1.0, 0, 0], wrench[0, :3]))
