"""The semi-analytic derivative of the missing wrench against central finite differences."""

import numpy as np
import pytest

from solve.consistent import ROTATION_ARM_MM, ConsistencyProblem, apply_step
from solve.wrench_derivative import body_colours, missing_jacobian
from tests.reconcile.conftest import truth_poses


def finite_difference(problem, positions, rotations, forces, step=1e-5):
    columns = []
    for u in range(problem.n_unknowns):
        e = np.zeros(problem.n_unknowns)
        e[u] = step
        plus = problem.missing(*apply_step(positions, rotations, problem.free, e), forces)
        minus = problem.missing(*apply_step(positions, rotations, problem.free, -e), forces)
        columns.append((plus - minus) / (2 * step))
    return np.array(columns).T


@pytest.mark.parametrize("name, steps", [("consistent_small", 1), ("consistent_3step", 3)])
def test_jacobian_matches_finite_differences(model, subject, name, steps):
    positions, rotations = truth_poses(subject, name, steps)
    problem = ConsistencyProblem(model, steps)
    # away from the truth, with forces that are not the LP's: every term of the equations counts
    moved = apply_step(positions, rotations, problem.free, np.tile([0.01, -0.02, 0.015, 0.01, 0.0, -0.01], 17))
    forces = model.run(*problem.path(*moved), tables=False).deformed.strand_force_N + 3.0
    missing, jacobian, _ = missing_jacobian(problem, *moved, forces, ROTATION_ARM_MM)
    reference = finite_difference(problem, *moved, forces)
    assert np.allclose(missing, problem.missing(*moved, forces), rtol=0, atol=1e-9 * np.abs(missing).max())
    # acceptance: 1e-5 relative (the finite differences themselves are good to ~1e-9 here)
    assert np.abs(jacobian - reference).max() <= 1e-5 * np.abs(reference).max()


def test_jacobian_blocks_carry_strand_coupling(model, subject):
    """A strand between T1 and L2 makes T1's rows depend on L2's pose: the derivative sees it."""
    positions, rotations = truth_poses(subject, "consistent_small", 1)
    problem = ConsistencyProblem(model, 1)
    forces = np.full(model.lp.layout.n_strands, 10.0)
    _, jacobian, _ = missing_jacobian(problem, positions, rotations, forces, ROTATION_ARM_MM)
    blocks = np.abs(jacobian).reshape(17, 6, 17, 6).max(axis=(1, 3))
    assert (blocks > 0).sum(axis=1).max() > 3          # more than the two structural neighbours


def test_two_colours_for_a_column():
    colours = body_colours(np.array([1, 2, 3]), np.array([0, 1, 2]), 4)
    assert colours.tolist() == [0, 1, 0, 1]


def test_blocks_are_summed_per_body_pair_and_a_negative_body_is_refused():
    from solve.wrench_derivative import _add

    jac = np.zeros((3, 6, 3, 6))
    blocks = np.arange(3 * 36, dtype=float).reshape(3, 6, 6)
    _add(jac, np.array([0, 2, 0]), np.array([1, 1, 1]), blocks, np.array([True, True, True]))
    np.testing.assert_array_equal(jac[0, :, 1, :], blocks[0] + blocks[2])
    np.testing.assert_array_equal(jac[2, :, 1, :], blocks[1])
    assert np.abs(jac).sum() == np.abs(blocks).sum()
    with pytest.raises(ValueError, match="body indices"):
        _add(jac, np.array([0, -1]), np.array([1, 1]), blocks[:2], np.array([True, True]))
    _add(jac, np.array([0, -1]), np.array([1, 1]), blocks[:2], np.array([True, False]))   # not kept: ignored
