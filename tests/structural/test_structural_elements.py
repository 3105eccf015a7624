"""Bar and thick-beam element stiffness (thesis App. 4, MJJ1 lines 291-302, 369-381)."""

import numpy as np
import pytest

from solve.structural.elements import (bar_stiffness, beam_constant_problems, beam_frames, beam_properties,
                                       beam_stiffness_world, constants_at_length, thick_beam_constants,
                                       thick_beam_local)
from solve.structural.synthetic import APP4_DISCS, consistent_app4_discs


def test_bar_stiffness_is_k_along_the_bar():
    e = np.array([0.6, 0.0, 0.8])
    k = bar_stiffness(e, 49.0)
    d = np.zeros(6)
    d[:3] = 2.0 * e                          # end 1 moves 2 mm along the bar
    force = k @ d
    np.testing.assert_allclose(force[:3], 98.0 * e)
    np.testing.assert_allclose(force[3:], -98.0 * e)
    d_perp = np.concatenate([[0.8, 0.0, -0.6], np.zeros(3)])   # across the bar: no force
    np.testing.assert_allclose(k @ d_perp, 0.0, atol=1e-12)


def _cantilever(constants, length, load):
    """Tip (node 1) displacement of a one-element cantilever clamped at node 2, local axes."""
    k = thick_beam_local(constants)
    return np.linalg.solve(k[:6, :6], load)


@pytest.mark.parametrize("phi_target", [0.0, 0.8, 19.9])
def test_thick_beam_matches_closed_form_cantilever_with_shear(phi_target):
    E, I, L = 2.0, 500.0, 6.0
    G = 0.8
    As = 12 * E * I / (G * L**2 * phi_target) if phi_target else 1e300
    constants, phi = thick_beam_constants(E, G, 80.0, I, 900.0, L, shear_area_mm2=As)
    load = np.array([0.0, 3.0, 0.0, 0.0, 0.0, 0.0])          # transverse tip force P (local y)
    tip = _cantilever(constants, L, load)
    P = 3.0
    bending = P * L**3 / (3 * E * I)
    shear = 0.0 if not phi_target else P * L / (G * As)
    assert tip[1] == pytest.approx(bending + shear, rel=1e-3)  # acceptance: 0.1 %
    assert abs(tip[5]) == pytest.approx(P * L**2 / (2 * E * I), rel=1e-3)
    assert float(phi) == pytest.approx(phi_target, abs=1e-12)
    torque = _cantilever(constants, L, np.array([0, 0, 0, 7.0, 0, 0]))
    assert torque[3] == pytest.approx(7.0 * L / (G * 900.0), rel=1e-12)


def test_thick_beam_local_rigid_modes_and_symmetry():
    k = thick_beam_local(consistent_app4_discs())
    np.testing.assert_allclose(k, np.swapaxes(k, -1, -2))
    L = beam_properties(consistent_app4_discs())["length_mm"]
    for lev in range(17):
        rot_z = np.zeros(12)
        rot_z[[5, 11]] = 1.0
        rot_z[7] = L[lev]                                     # node 2 at x = L moves +L in y
        assert np.abs(k[lev] @ rot_z).max() < 1e-9 * np.abs(k[lev]).max()


def test_world_beam_independent_of_roll_and_rotates():
    constants = consistent_app4_discs()[3]
    axis = np.array([0.2, -1.0, 0.1])
    frames = beam_frames(axis)
    np.testing.assert_allclose(frames @ frames.T, np.eye(3), atol=1e-14)
    roll = np.array([[1, 0, 0], [0, np.cos(0.7), np.sin(0.7)], [0, -np.sin(0.7), np.cos(0.7)]])
    np.testing.assert_allclose(beam_stiffness_world(constants, roll @ frames),
                               beam_stiffness_world(constants, frames), rtol=1e-10, atol=1e-6)


def test_constants_round_trip_and_rescaling():
    constants, _ = thick_beam_constants(3.0, 1.1, 400.0, 9000.0, 18000.0, 8.0)
    props = beam_properties(constants)
    assert props["length_mm"] == pytest.approx(8.0)
    assert props["EI_Nmm2"] == pytest.approx(27000.0)
    np.testing.assert_allclose(constants_at_length(constants, 8.0), constants, rtol=1e-12)
    longer, _ = thick_beam_constants(3.0, 1.1, 400.0, 9000.0, 18000.0, 9.0)
    np.testing.assert_allclose(constants_at_length(constants, 9.0), longer, rtol=1e-12)


def test_consistency_check_flags_bad_sets():
    good = consistent_app4_discs()
    assert beam_constant_problems(good, beam_properties(good)["length_mm"]) == []
    printed = beam_constant_problems(APP4_DISCS)            # thesis table as printed: ~2 % inconsistent
    assert {row for row, *_ in printed} >= {15}
    bad = good.copy()
    bad[2, 4] *= 1.2                                         # K5 off: K5 + K6 != K4 L
    bad[5, 1] = -1.0                                         # negative torsion stiffness
    bad[9, 5] = bad[9, 4] * 0.9                              # K6 > K5/2: negative phi
    rows = {row: col for row, col, *_ in beam_constant_problems(bad)}
    assert rows == {2: "K5_Nmm_per_rad", 5: "K2_Nmm_per_rad", 9: "K5_Nmm_per_rad"}
    lengths = beam_properties(good)["length_mm"] * 1.05
    assert len(beam_constant_problems(good, lengths)) == 17
