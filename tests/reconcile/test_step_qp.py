"""The reconciliation's step: dx eliminated through J, the bounded QP over dF, the second-order correction."""

import numpy as np
import pytest
import scipy.sparse as sp

from solve.consistent import ROTATION_ARM_MM, ConsistencyProblem, apply_step
from solve.lp.highs import HighsSolver
from solve.reconcile import ReconcileOptions, _Fit, _iterate, reconcile
from solve.reconcile_qp import eliminate, equilibrium_multipliers, second_order_correction, solve_step, step_program
from solve.wrench_derivative import missing_jacobian
from tests.reconcile.conftest import isotropic, truth_poses


def _toy(residual, coupling_upper=np.inf, damping=0.0, forces=(0.0, 0.0)):
    """One unknown moved by two strands (dx = dF1 + dF2), one landmark on it: the step's QP by hand."""
    elimination = eliminate(np.eye(1), np.ones((1, 2)), np.zeros(1))
    coupling = (np.array([[1.0, 0.0]]), np.array([-np.inf]), np.array([coupling_upper]))
    program = step_program(elimination, np.asarray(forces, float), np.array([residual]), sp.csr_matrix([[1.0]]),
                           sp.csr_matrix([[1.0]]), np.eye(1), damping, coupling, None, 1e-6, np.zeros(2))
    return solve_step(HighsSolver(warm_start=False), elimination, program)


def test_toy_step_splits_the_fit_between_equal_strands():
    step = _toy(3.0)
    assert step.optimal
    np.testing.assert_allclose(step.df, [1.5, 1.5], atol=1e-5)
    np.testing.assert_allclose(step.dx, [3.0], atol=1e-5)


def test_toy_step_respects_the_coupling_row_and_the_bounds():
    capped = _toy(3.0, coupling_upper=0.0)                      # F1 <= 0: all on strand 2
    np.testing.assert_allclose(capped.df, [0.0, 3.0], atol=1e-5)
    pushing = _toy(-3.0)                                        # the fit wants negative forces: none
    np.testing.assert_allclose(pushing.df, [0.0, 0.0], atol=1e-6)
    released = _toy(-3.0, forces=(1.0, 2.0))     # strands carrying force drop to zero, not below (a degenerate
    assert released.optimal                      # vertex: solved on the retry with prox + 1e-4, hence 1e-3)
    np.testing.assert_allclose(released.df, [-1.0, -2.0], atol=1e-3)
    damped = _toy(3.0, damping=1.0)                             # lambda = 1 halves the step: (3 - dx)^2 + dx^2
    np.testing.assert_allclose(damped.dx, [1.5], atol=1e-5)


def _toy_program(residual, missing, forces, coupling_upper, damping):
    """J = 2, two strands (dx = (dF1 + dF2 - missing) / 2), one landmark on the unknown, F1 <= upper."""
    elimination = eliminate(np.array([[2.0]]), np.ones((1, 2)), np.array([missing]))
    coupling = (np.array([[1.0, 0.0]]), np.array([-np.inf]), np.array([coupling_upper]))
    program = step_program(elimination, np.asarray(forces, float), np.array([residual]), sp.csr_matrix([[1.0]]),
                           sp.csr_matrix([[1.0]]), np.eye(1), damping, coupling, None, 1e-6, np.zeros(2))
    return elimination, program


def test_toy_step_with_a_missing_wrench_damping_and_a_binding_band():
    """min (3 - dx)^2 + dx^2 with dx = (u - 1) / 2, u = dF1 + dF2: dx = 1.5, u = 4; F = (1, 0) and
    F1 <= 1.5 leave dF1 = 0.5, dF2 = 3.5 (the missing wrench and the current forces both matter)."""
    elimination, program = _toy_program(3.0, 1.0, (1.0, 0.0), 1.5, 1.0)
    step = solve_step(HighsSolver(warm_start=False), elimination, program)
    assert step.optimal
    np.testing.assert_allclose(step.dx, [1.5], atol=1e-5)
    np.testing.assert_allclose(step.df, [0.5, 3.5], atol=1e-4)


def test_multipliers_are_the_optimal_value_s_sensitivity_to_the_missing_wrench():
    """Envelope theorem: d(optimal objective) / d(missing) = y, the equilibrium row's multiplier (the
    fit wants both strands below zero, so their bounds bind and the missing wrench costs chi-square)."""
    def optimum(missing):
        elimination, program = _toy_program(-3.0, missing, (1.0, 1.0), np.inf, 0.5)
        step = solve_step(HighsSolver(warm_start=False), elimination, program)
        value = (-3.0 - step.dx[0]) ** 2 + 0.5 * step.dx[0] ** 2 + 1e-6 * step.df @ step.df
        return value, elimination, step

    value, elimination, step = optimum(1.0)
    np.testing.assert_allclose(step.df, [-1.0, -1.0], atol=1e-4)
    y = equilibrium_multipliers(elimination, step.dx, np.array([-3.0]), sp.csr_matrix([[1.0]]),
                                sp.csr_matrix([[1.0]]), np.eye(1), 0.5)
    h = 1e-3
    slope = (optimum(1.0 + h)[0] - optimum(1.0 - h)[0]) / (2 * h)
    assert abs(y[0]) > 0.1
    np.testing.assert_allclose(y[0], slope, rtol=1e-3)


def test_singular_or_non_finite_derivative_is_refused():
    assert eliminate(np.zeros((6, 6)), np.ones((6, 2)), np.zeros(6)) is None
    broken = np.eye(6)
    broken[2, 2] = np.nan
    assert eliminate(broken, np.ones((6, 2)), np.zeros(6)) is None


def _noisy_fit(model, subject, sigma_mm: float):
    """The measurement model of the small truth's final landmarks with noise (seed 3), the truth's
    final poses and the chain run on them."""
    final = truth_poses(subject, "consistent_small", 1)
    problem = ConsistencyProblem(model, 1, truth_poses(subject, "consistent_small", 0))
    landmarks = model.geometry(*final).landmark_position
    noisy = landmarks + np.random.default_rng(3).normal(0.0, sigma_mm, landmarks.shape)
    fit = _Fit(problem, noisy, isotropic(len(landmarks), sigma_mm), ReconcileOptions())
    return fit, final, model.run(*problem.path(*final), tables=False)


@pytest.fixture(scope="module")
def noisy_start(model, subject):
    fit, final, chain = _noisy_fit(model, subject, 0.1)
    return fit, final, chain.deformed.strand_force_N


def test_elimination_solves_the_linearised_equilibrium(noisy_start):
    fit, (positions, rotations), forces = noisy_start
    missing, jacobian, eq = missing_jacobian(fit.problem, positions, rotations, forces, ROTATION_ARM_MM)
    strands = fit.strands(eq)
    elimination = eliminate(jacobian, strands, missing)
    df = np.random.default_rng(0).normal(0.0, 5.0, len(forces))
    dx = elimination.P @ df + elimination.q
    linearised = missing + jacobian @ dx - strands @ df
    assert np.abs(linearised).max() < 1e-8 * np.abs(missing).max(initial=1.0) + 1e-8


def _step(fit, positions, rotations, forces, damping=1e3):
    missing, jacobian, eq = missing_jacobian(fit.problem, positions, rotations, forces, ROTATION_ARM_MM)
    elimination = eliminate(jacobian, fit.strands(eq), missing)
    r0, mapping, gram = fit.linear(positions, rotations)
    program = step_program(elimination, forces, r0, mapping, fit.weight, gram, damping, fit.coupling, None,
                           1e-6, np.zeros(len(forces)))
    return elimination, program, solve_step(HighsSolver(warm_start=False), elimination, program)


def test_step_is_feasible_and_no_feasible_point_on_its_segment_is_better(noisy_start):
    fit, (positions, rotations), forces = noisy_start
    _, program, step = _step(fit, positions, rotations, forces)
    assert step.optimal
    assert (forces + step.df >= -1e-7).all()
    c, lower, upper = fit.coupling
    value = c @ (forces + step.df)
    assert (value >= lower - 1e-5).all() and (value <= upper + 1e-5).all()

    def objective(df):
        return program.cost @ df + 0.5 * df @ (program.hessian @ df)

    best = objective(step.df)                           # zero (no step) and the step are feasible, so is the segment
    assert best < objective(np.zeros_like(step.df))
    for t in (0.25, 0.5, 0.9, 0.99):
        assert objective(t * step.df) >= best - 1e-9 * abs(best)


def test_second_order_correction_removes_most_of_the_curvature_residual(noisy_start):
    fit, (positions, rotations), forces = noisy_start
    problem = fit.problem
    for damping, factor in ((1.0, 0.5), (1e4, 0.3)):     # 0.035 and 0.012 mm steps (measured 0.30 and 0.14)
        elimination, _, step = _step(fit, positions, rotations, forces, damping=damping)
        new_forces = np.maximum(forces + step.df, 0.0)
        trial = apply_step(positions, rotations, problem.free, step.dx)
        left = problem.missing(*trial, new_forces)
        corrected = apply_step(*trial, problem.free, second_order_correction(elimination, left))
        after = problem.missing(*corrected, new_forces)
        assert np.abs(left).max() > 1.0                              # the step's linearisation error, N mm
        assert np.abs(after).max() < factor * np.abs(left).max()


def test_step_at_the_damping_limit_is_solved_not_refused(noisy_start):
    """lambda near its 1e14 limit puts Hessian entries above HiGHS's 1e15; the objective is scaled down."""
    fit, (positions, rotations), forces = noisy_start
    _, program, step = _step(fit, positions, rotations, forces, damping=1e14)
    assert program.hessian.diagonal().max() > 1e15
    assert step.optimal
    assert np.abs(step.dx).max() < 1e-3                                  # the damping holds the posture


def test_a_qp_highs_fails_twice_is_solved_in_scaled_forces(noisy_start, monkeypatch):
    """Where HiGHS fails on the QP and on its retry, the QP in scaled forces (the stiff strands' curvature
    brought down to 1e4) is solved and mapped back: the same step as the unscaled QP where that one solves."""
    import solve.reconcile_qp as qp_module

    fit, (positions, rotations), forces = noisy_start
    elimination, program, plain = _step(fit, positions, rotations, forces)
    assert plain.optimal
    real, calls = qp_module._solve, []

    def failing_twice(solver, program, extra):
        calls.append(extra)
        if len(calls) <= 2:
            return qp_module._Refused("solve error")
        return real(solver, program, extra)

    monkeypatch.setattr(qp_module, "_solve", failing_twice)
    step = solve_step(HighsSolver(warm_start=False), elimination, program)
    assert len(calls) == 3 and step.optimal
    scale = np.abs(plain.df).max()
    np.testing.assert_allclose(step.df, plain.df, rtol=0, atol=1e-4 * scale)
    np.testing.assert_allclose(step.dx, plain.dx, rtol=0, atol=1e-4 * np.abs(plain.dx).max())
    assert (forces + step.df).min() >= -1e-9 * scale


def test_the_scaled_qp_moves_stiff_strands_as_the_plain_one():
    """Two stiff strands (curvature 1e8 and 1e6, scaled by 0.01 and 0.1) that move, one onto its lower
    bound, and a coupling row that binds: the scaled QP mapped back gives the plain QP's solution, which
    is the KKT point worked by hand (x1 = (1e5 - y) / 1e8, x2 = (1 - y) / 2, x1 + x2 = 0.4, x3 = -1e-3)."""
    from solve.lp.highs import LinearProgram
    from solve.reconcile_qp import _solve, _solve_scaled

    program = LinearProgram(sp.csc_matrix([[1.0, 1.0, 0.0]]), np.array([-np.inf]), np.array([0.4]),
                            np.array([0.0, 0.0, -1e-3]), np.full(3, np.inf), np.array([-1e5, -1.0, 3e3]),
                            sp.diags([1e8, 2.0, 1e6], format="csc"))
    plain = _solve(HighsSolver(warm_start=False), program, 0.0)
    scaled = _solve_scaled(HighsSolver(warm_start=False), program)
    y = 0.101 / (0.5 + 1e-8)
    expected = np.array([(1e5 - y) / 1e8, (1.0 - y) / 2.0, -1e-3])
    assert plain.optimal and scaled.optimal
    np.testing.assert_allclose(plain.x, expected, rtol=1e-5, atol=1e-12)     # HiGHS's own tolerances
    np.testing.assert_allclose(scaled.x, expected, rtol=1e-5, atol=1e-12)


def test_a_model_highs_refuses_is_a_status():
    elimination = eliminate(np.eye(1), np.ones((1, 2)), np.zeros(1))
    coupling = (np.array([[1.0, 0.0]]), np.array([-np.inf]), np.array([np.inf]))
    program = step_program(elimination, np.zeros(2), np.array([1.0]), sp.csr_matrix([[1.0]]), sp.csr_matrix([[1.0]]),
                           np.eye(1), 0.0, coupling, None, 1e-6, np.zeros(2))
    broken = program.__class__(program.matrix, program.row_lower, program.row_upper, np.array([1.0, 0.0]),
                               np.array([0.0, 1.0]), program.cost, program.hessian)   # lower > upper
    step = solve_step(HighsSolver(warm_start=False), elimination, broken)
    assert not step.optimal and np.isnan(step.df).all()


def test_stationarity_does_not_depend_on_the_damping(model, subject):
    """A large damping shrinks the predicted decrease like 1 / damping; the stopping test confirms
    without it. Damping 1e6 ends at the default's optimum; damping 1e10, where the confirmation's
    undamped steps are rejected, must not report the start (chi-square 864.96 against 818.42) as
    converged: it ends at the optimum or not converged."""
    upright = truth_poses(subject, "consistent_small", 0)
    final = truth_poses(subject, "consistent_small", 1)
    landmarks = model.geometry(*final).landmark_position
    noisy = landmarks + np.random.default_rng(3).normal(0.0, 0.1, landmarks.shape)
    cov = isotropic(len(landmarks), 0.1)
    default = reconcile(model, upright, final, noisy, cov)
    assert default.converged
    for damping in (1e6, 1e10):
        damped = reconcile(model, upright, final, noisy, cov, ReconcileOptions(damping=damping, max_iterations=200))
        if damping == 1e6:
            assert damped.converged, damped.message
        if damped.converged:
            assert abs(damped.statistics.chi2 - default.statistics.chi2) < 1e-3 * default.statistics.chi2


@pytest.mark.parametrize("tol, status", [(1.0, "converged"), (1e-8, "converged"), (1e-14, "stalled")])
def test_no_progress_ends_converged_only_where_the_equations_hold(model, subject, monkeypatch, tol, status):
    """A window of 2 accepted steps and a tolerance of the whole merit make the no-progress rule fire
    at its first check, after 2 steps (decrease_tol 1e-300 keeps the first-order rule from ending
    first): converged if the equations hold to ``tol`` there; if not, the steps go on for one more
    window and then stall (one round: no first steps with the rule at their start)."""
    import solve.reconcile as module
    monkeypatch.setattr(module, "RULE_STEPS", 0)
    monkeypatch.setattr(module, "PROGRESS_STEPS", 2)
    monkeypatch.setattr(module, "PROGRESS_TOL", 1.0)
    upright = truth_poses(subject, "consistent_small", 0)
    final = truth_poses(subject, "consistent_small", 1)
    landmarks = model.geometry(*final).landmark_position
    noisy = landmarks + np.random.default_rng(1).normal(0.0, 0.1, landmarks.shape)
    options = ReconcileOptions(tol=tol, decrease_tol=1e-300)
    out = reconcile(model, upright, final, noisy, isotropic(len(landmarks), 0.1), options)
    assert out.status == status
    if status == "stalled":                   # after twice the window, and that ends the reconciliation
        assert out.message.startswith("no progress: 4 accepted steps") and "do not hold" in out.message
        assert sum(step.accepted for step in out.history) == 4
    else:
        assert out.message.startswith("no progress: 2 accepted steps")
    if tol == 1e-8:       # the default: the equations did not hold at the first check, so the steps went on
        accepted = [step for step in out.history if step.accepted]
        assert accepted[2].residual > tol     # (a step's residual is its start's: here the first check's)
        assert len(out.history) > 2           # converged goes on to the next round of the bars' rule


def test_multipliers_solve_the_transposed_system():
    """J' y = -grad_dx f, with a non-symmetric J (a plain solve with J would differ)."""
    rng = np.random.default_rng(4)
    jacobian = np.eye(6) * 3.0 + rng.normal(0.0, 1.0, (6, 6))
    elimination = eliminate(jacobian, rng.normal(size=(6, 4)), rng.normal(size=6))
    step, residual = rng.normal(size=6), rng.normal(size=9)
    mapping, weight = rng.normal(size=(9, 6)), np.eye(9)
    gram = mapping.T @ mapping
    y = equilibrium_multipliers(elimination, step, residual, mapping, weight, gram, 0.5)
    gradient = 2.0 * (gram @ step + 0.5 * step) - 2.0 * mapping.T @ residual
    np.testing.assert_allclose(jacobian.T @ y, -gradient, rtol=1e-10, atol=1e-10)


def test_penalty_is_raised_above_the_multipliers_at_small_sigma(model, subject):
    """At 0.01 mm the equilibrium multipliers reach about 148 per N, above the default mu of 100."""
    fit, final, chain = _noisy_fit(model, subject, 0.01)
    bars = fit.problem.equations(*final).structural.bar_active
    _iterate(fit, *final, chain.deformed.strand_force_N, chain.largest_load_N, [], bars, 50)
    assert fit.penalty > 1.05 * ReconcileOptions().residual_penalty


@pytest.mark.parametrize("equations_tol, window, least, tolerance, status", [
    (1e-2, 2, 3, 1.0, "converged"), (1e-2, 2, 3, 1e-300, "stalled"),   # every accepted point holds at 1e-2
    (1e-2, 10, 3, 1.0, "converged"), (1e-2, 10, 4, 1.0, "stalled"),    # a round shorter than the window
    (1e-8, 2, 3, 1.0, "stalled")])                                     # at 1e-8 only the last point holds
def test_at_the_damping_limit_a_settled_fit_is_converged(model, subject, monkeypatch, equations_tol, window, least,
                                                         tolerance, status):
    """Every trial step after the third made worse by 1 (so none is accepted and the damping climbs past
    its limit; decrease_tol 1e-300 keeps the first-order rule from ending first): converged where the
    equations hold and chi-square had settled (``tolerance`` of it) over the last ``window`` accepted
    steps whose equations held to ``equations_tol`` (fewer, if at least ``least``), stalled where it had
    not. At the default 1e-8 the first two accepted points restore the equations (chi-square 822.5 to
    818.5 and back to 819.5): that is not judged, and one held point is too few."""
    from dataclasses import replace

    import solve.reconcile as module
    fit, final, chain = _noisy_fit(model, subject, 0.1)
    fit.options = replace(fit.options, decrease_tol=1e-300, tol=equations_tol)
    monkeypatch.setattr(module, "SETTLED_STEPS", window)
    monkeypatch.setattr(module, "SETTLED_LEAST", least)
    monkeypatch.setattr(module, "SETTLED_CHI2", tolerance)
    calls = [0]

    def worse(function, counts):
        def spoilt(*args):
            calls[0] += counts
            trial, merit, missing = function(*args)
            return trial, merit + (1.0 if calls[0] > 3 else 0.0), missing
        return spoilt

    monkeypatch.setattr(module, "_trial", worse(module._trial, 1))
    monkeypatch.setattr(module, "_corrected", worse(module._corrected, 0))
    bars = fit.problem.equations(*final).structural.bar_active
    history = []
    *_, got, message = _iterate(fit, *final, chain.deformed.strand_force_N, chain.largest_load_N, history, bars, 500)
    assert sum(step.accepted for step in history) == 3 and history[-1].residual <= fit.options.tol
    assert got == status
    assert ("no step lowers the merit at any damping" if status == "converged" else "damping above 1e14") in message
