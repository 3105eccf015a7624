"""Known-reaction mode with some joints left unknown (NaN): the head/T1 joint has no structural elements."""

from pathlib import Path

import numpy as np

from solve.lp import EquilibriumModel, Options, geometry_from_poses
from spinal.subject import load_subject

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data" / "boy11"


def test_nan_joint_stays_unknown_and_reproduces_the_free_solution():
    subject = load_subject(SAMPLE)
    model = EquilibriumModel.from_subject(subject)
    b = subject.bodies
    geometry = geometry_from_poses(model.layout, subject.landmarks, b[["X_mm", "Y_mm", "Z_mm"]].to_numpy(float),
                                   b[["qw", "qx", "qy", "qz"]].to_numpy(float))
    free = model.solve(geometry, Options(reaction_weight=2.5))
    known = np.hstack([free.reaction_force_N, free.reaction_moment_Nmm])
    head = np.flatnonzero(model.layout.joint_is_head)
    known[head] = np.nan
    fixed = model.solve(geometry, Options(reaction_weight=2.5), known_reactions=known)
    assert fixed.status == "optimal" and fixed.max_residual < 1e-6
    np.testing.assert_allclose(fixed.reaction_force_N[head], free.reaction_force_N[head], atol=1e-6)
    # with every joint but head/T1 fixed to a different value, the head joint still takes what it must
    known[~np.isnan(known[:, 0]), 1] -= 5.0
    shifted = model.solve(geometry, Options(reaction_weight=2.5, slack_weight=1000.0), known_reactions=known)
    assert shifted.status == "optimal" and np.abs(shifted.slack).max() > 1.0
