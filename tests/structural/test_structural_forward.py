"""Forward solve (loads -> deformation) and the round trip through the inverse analysis."""

import numpy as np

from solve.structural import analyse_increments, global_stiffness, level_stiffness
from solve.structural.forward import solve_forward, tangent_stiffness


def _loads(n_bodies, seed, force_N=4.0, moment_Nmm=150.0):
    rng = np.random.default_rng(seed)
    loads = np.zeros((n_bodies, 6))
    loads[:-1, :3] = rng.normal(0.0, force_N, (n_bodies - 1, 3))
    loads[:-1, 3:] = rng.normal(0.0, moment_Nmm, (n_bodies - 1, 3))
    return loads


def test_tangent_at_rest_is_the_assembled_level_stiffness(linear_spine):
    model, p, r = linear_spine
    fd = tangent_stiffness(model, p, r, p, r)
    kg = global_stiffness(model, level_stiffness(model, p, r))
    assert np.abs(fd - kg).max() < 1e-5 * np.abs(kg).max()


def test_round_trip_linear_structure(linear_spine):
    model, p, r = linear_spine
    loads = _loads(model.n_bodies, 1)
    fwd = solve_forward(model, p, r, loads, n_increments=1)
    assert fwd.status == "converged"
    back = analyse_increments(model, fwd.positions, fwd.rotations)
    err = np.abs(back.applied[0, :-1] - loads[:-1]).max() / np.abs(loads).max()
    assert err < 1e-6


def test_round_trip_with_tension_only_bars_and_increments(spine):
    model, p, r = spine
    loads = _loads(model.n_bodies, 2, force_N=10.0, moment_Nmm=400.0)
    fwd = solve_forward(model, p, r, loads, n_increments=4)
    assert fwd.status == "converged"
    assert (~fwd.bar_active).sum() > 10                      # tension-only bars are slack somewhere
    back = analyse_increments(model, fwd.positions, fwd.rotations)
    err = np.abs(back.applied[:, :-1] - loads[None, :-1] / 4).max() / np.abs(loads / 4).max()
    assert err < 0.01


def test_small_load_deformation_is_linear(linear_spine):
    model, p, r = linear_spine
    loads = _loads(model.n_bodies, 3) * 1e-3
    fwd = solve_forward(model, p, r, loads)
    d = np.linalg.solve(global_stiffness(model, level_stiffness(model, p, r)), loads[:-1].reshape(-1))
    moved = (fwd.positions[1] - p)[:-1].reshape(-1)
    np.testing.assert_allclose(moved, d.reshape(-1, 6)[:, :3].reshape(-1), rtol=1e-3,
                               atol=1e-3 * np.abs(d).max())
