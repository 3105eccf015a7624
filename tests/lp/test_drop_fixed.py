"""Solving without the fixed columns (known reactions) gives the same optimum as the full LP."""

from pathlib import Path

import numpy as np
import pandas as pd

from geometry.rotations import quaternion_to_matrix
from solve.chain import CompleteModel
from solve.lp.highs import HighsSolver
from spinal.subject import load_subject

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data" / "boy11"


def test_dropping_fixed_columns_keeps_the_optimum():
    model = CompleteModel.from_subject(load_subject(SAMPLE))
    post = pd.read_csv(SAMPLE / "postures" / "flexion.csv", comment="#")
    P, R = [], []
    for k in (0, 1):
        f = post[post.step == k].set_index("body").loc[model.body_names]
        P.append(f[["X_mm", "Y_mm", "Z_mm"]].to_numpy(float))
        R.append(quaternion_to_matrix(f[["qw", "qx", "qy", "qz"]].to_numpy(float)))
    P, R = np.array(P), np.array(R)
    result = model.run(P, R, tables=False)
    geometry = model.geometry(P[-1], R[-1])
    lp, _, _ = model.lp.program(geometry, model.options(0.0, slack=True), model.lp.loads(geometry),
                                result.known_reactions)
    full = HighsSolver(warm_start=False).solve(lp)
    dropped = HighsSolver(warm_start=False, drop_fixed=True).solve(lp)
    assert full.status == dropped.status == "optimal"
    assert abs(full.objective - dropped.objective) <= 1e-9 * abs(full.objective)
    assert dropped.x.shape == full.x.shape
    fixed = lp.col_lower == lp.col_upper
    np.testing.assert_array_equal(dropped.x[fixed], lp.col_lower[fixed])
    activity = lp.matrix @ dropped.x
    violation = np.maximum(np.maximum(lp.row_lower - activity, activity - lp.row_upper), 0.0)
    assert violation.max() <= 1e-6
