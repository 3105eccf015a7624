"""Property tests (hypothesis): angle round trips, rigid-motion equivariance, posture labels to steps."""

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from geometry import pose
from geometry import rotations as rot
from spinal.errors import InputError
from spinal.landmarks_io import LandmarkReadings
from spinal.node_sets import posture_steps
from tests.geometry.synthetic import body_points

HALF = np.pi / 2 - 1e-3
angle = st.floats(-HALF, HALF)
rotvec = st.tuples(*[st.floats(-3.0, 3.0)] * 3)


@settings(max_examples=200, deadline=None)
@given(angle, angle, angle)
def test_angles_matrix_angles(alpha, beta, gamma):
    m = rot.thesis_angles_to_matrix([alpha, beta, gamma])
    assert np.allclose(rot.matrix_to_thesis_angles(m), [alpha, beta, gamma], atol=1e-9)
    assert np.allclose(m @ m.T, np.eye(3), atol=1e-14)


@settings(max_examples=100, deadline=None)
@given(rotvec, st.tuples(*[st.floats(-500, 500)] * 3))
def test_fit_is_equivariant_under_rigid_motion(vector, shift):
    rng = np.random.default_rng(0)
    body = body_points()
    measured = body + rng.normal(scale=0.2, size=body.shape)
    cov = np.broadcast_to(np.diag([0.01, 0.02, 0.5]), body.shape + (3,))
    turn = rot.rotvec_to_matrix(np.array(vector))
    a = pose.fit_poses(body, measured, cov)
    b = pose.fit_poses(body, measured @ turn.T + np.array(shift), turn @ cov @ turn.T)
    assert np.allclose(b.rotation, turn @ a.rotation, atol=1e-9)
    assert np.allclose(b.translation, turn @ a.translation + np.array(shift), atol=1e-8)


def readings_with(labels):
    frame = pd.DataFrame({"posture": labels, "landmark": ["T1.SP_tip"] * len(labels)})
    frame.attrs["path"], frame.attrs["lines"] = "LANDMARKS.csv", list(range(2, 2 + len(labels)))
    rows = np.arange(len(labels))[:, None]
    return LandmarkReadings(tuple(labels), np.zeros((len(labels), 1, 3)), np.zeros((len(labels), 1, 3, 3)), rows, frame)


def test_posture_labels_to_steps():
    assert posture_steps(readings_with(["flexion.0", "flexion.2", "flexion.1"]), None, None, None).steps == (0, 2, 1)
    chosen = posture_steps(readings_with(["upright", "flexed"]), None, None, 3)
    assert chosen.steps == (0, 3) and chosen.final_step == 3
    pair = posture_steps(readings_with(["a.0", "a.1", "a.2"]), "a.0", "a.2", 4)
    assert pair.indices == (0, 2) and pair.steps == (0, 4)
    with pytest.raises(InputError, match="row 2 .*two postures for one step"):
        posture_steps(readings_with(["step1", "flexion.1"]), None, None, None)
    with pytest.raises(InputError, match="more than one posture without a step number"):
        posture_steps(readings_with(["upright", "bent", "twisted"]), None, None, None)
    with pytest.raises(InputError, match="key '--steps'"):
        posture_steps(readings_with(["flexion.0", "flexion.2"]), None, None, 3)
    # a step per increment: flexion.999999 would ask for a million of them (memory), so at most 1000
    assert posture_steps(readings_with(["flexion.0", "flexion.1000"]), None, None, None).final_step == 1000
    with pytest.raises(InputError, match="row 2 .*column 'posture'.*at most 1000.*flexion.1001"):
        posture_steps(readings_with(["flexion.0", "flexion.1001"]), None, None, None)
    with pytest.raises(InputError, match="row 2 .*column 'posture'.*at most 1000"):          # not int()'s limit
        posture_steps(readings_with(["flexion.0", "flexion." + "9" * 5000]), None, None, None)
