"""The closing LP at the reconciled posture: its second try with slack columns
(solve.reconcile_result.closing_lp) and the forces a reconciliation reports."""

from dataclasses import replace

import numpy as np
import pytest

from solve.chain import ChainSettings, CompleteModel
from solve.consistent import ConsistencyProblem
from solve.reconcile import reconcile
from solve.reconcile_result import CLOSING_SLACK_WEIGHT, closing_lp, forces_source
from tests.reconcile.conftest import isotropic, truth_poses


@pytest.fixture
def truth_equations(model, subject):
    """The problem, final poses and posture equations of the stored small truth (its exact LP is feasible),
    and the largest load."""
    upright = truth_poses(subject, "consistent_small", 0)
    final = truth_poses(subject, "consistent_small", 1)
    problem = ConsistencyProblem(model, 1, upright)
    return problem, final, problem.equations(*final), model.run(*problem.path(*final), tables=False).largest_load_N


def exact_called_infeasible(model, monkeypatch):
    """HiGHS's verdict at the edge of the feasible postures: the slack-free LP reported infeasible."""
    solve = model.lp.solve

    def verdict(geometry, options, **kwargs):
        result = solve(geometry, options, **kwargs)
        return replace(result, status="infeasible") if options.slack_weight is None else result

    monkeypatch.setattr(model.lp, "solve", verdict)


def test_an_exact_lp_called_infeasible_is_solved_again_with_slack(model, truth_equations, monkeypatch):
    _, _, eq, scale = truth_equations
    exact = closing_lp(model, eq)
    assert exact.optimal
    exact_called_infeasible(model, monkeypatch)
    assert closing_lp(model, eq).status == "infeasible"                  # no tolerance: no second try
    relaxed = closing_lp(model, eq, tolerance=1e-6 * scale)
    assert relaxed.optimal and np.abs(relaxed.slack).max() <= 1e-6 * scale
    assert np.abs(relaxed.strand_force_N - exact.strand_force_N).max() < 1e-6 * scale   # the criterion's forces
    assert CLOSING_SLACK_WEIGHT >= 1e6


def test_the_quadratic_criterion_gets_the_second_try_too(subject, truth_equations, monkeypatch):
    """The second try applies to the quadratic criterion too (it was skipped: its slack QP could stall
    HiGHS; it now goes through solve.lp.criterion_qp), and the criterion's forces balance the posture."""
    problem, _, eq, scale = truth_equations
    quadratic = CompleteModel.from_subject(subject, ChainSettings(criterion="quadratic"))
    exact_called_infeasible(quadratic, monkeypatch)
    relaxed = closing_lp(quadratic, eq, tolerance=1e-6 * scale)
    assert relaxed.optimal and np.abs(relaxed.slack).max() <= 1e-6 * scale
    assert np.abs(problem.missing_of(eq, relaxed.strand_force_N)).max() <= 1e-6 * scale


def test_the_quadratic_criterion_solves_the_slack_qp_of_the_stored_truth(subject, truth_equations):
    """The chain's deformed QP with slack columns (weight 1000 per N): HiGHS ran to its 60 s limit on it;
    slack first, it solves."""
    problem, final, _, _ = truth_equations
    quadratic = CompleteModel.from_subject(subject, ChainSettings(criterion="quadratic"))
    result = quadratic.run(*problem.path(*final), tables=False).deformed
    assert result.status == "optimal"
    assert np.isfinite(result.strand_force_N).all() and result.strand_force_N.min() >= -1e-9


def test_a_second_try_that_needs_slack_beyond_the_tolerance_is_not_kept(model, truth_equations, monkeypatch):
    """0.05 mm off the truth the equations need slack: the exact LP's verdict stands."""
    problem, (positions, rotations), _, scale = truth_equations
    moved = positions.copy()
    moved[problem.free, 0] += 0.05
    eq = problem.equations(moved, rotations)
    exact_called_infeasible(model, monkeypatch)
    out = closing_lp(model, eq, tolerance=1e-6 * scale)
    assert out.status == "infeasible"



def test_the_source_of_the_reported_forces_is_named(model, subject, truth_equations, monkeypatch):
    _, final, eq, _ = truth_equations
    exact = closing_lp(model, eq)
    assert forces_source(exact) == "the closing LP (exact equations)"
    assert forces_source(replace(exact, slack=np.array([0.0, -2e-8]))).startswith(
        "the closing LP with slack columns (largest slack 2e-08")
    assert forces_source(None).startswith("the reconciliation's own iterate")
    upright = truth_poses(subject, "consistent_small", 0)
    landmarks = model.geometry(*final).landmark_position
    out = reconcile(model, upright, final, landmarks, isotropic(len(landmarks), 0.1))
    assert out.forces_source == "the closing LP (exact equations)" and out.forces_from_closing_lp


def test_the_second_try_is_kept_only_within_the_tolerance(model, truth_equations, monkeypatch):
    """A posture 1e-6 mm off the truth needs slack (the discs' stiffness: 0.02 N mm): kept under twice
    that, not under half."""
    problem, (positions, rotations), _, _ = truth_equations
    moved = positions.copy()
    moved[problem.free, 0] += 1e-6
    eq = problem.equations(moved, rotations)
    exact_called_infeasible(model, monkeypatch)
    model.lp.solver.reset()
    needed = np.abs(closing_lp(model, eq, tolerance=np.inf).slack).max()
    assert needed > 0
    model.lp.solver.reset()
    assert closing_lp(model, eq, tolerance=2.0 * needed).optimal
    model.lp.solver.reset()
    assert closing_lp(model, eq, tolerance=0.5 * needed).status == "infeasible"


def test_forces_that_do_not_balance_the_posture_fall_back_to_the_iterations_own(model, subject, monkeypatch):
    """A closing LP whose forces leave more than 1e-6 of the largest load unbalanced is not used: the
    forces, and the tables, are then the iteration's (and the slack LP's at the posture)."""
    import solve.reconcile as module
    closing = module.closing_lp
    monkeypatch.setattr(module, "closing_lp", lambda *args, **kwargs: replace(
        closing(*args, **kwargs), strand_force_N=np.zeros(len(model.lp.layout.strand_names))))
    upright = truth_poses(subject, "consistent_small", 0)
    final = truth_poses(subject, "consistent_small", 1)
    landmarks = model.geometry(*final).landmark_position
    out = reconcile(model, upright, final, landmarks, isotropic(len(landmarks), 0.1))
    assert out.converged and out.forces_source.startswith("the reconciliation's own iterate")
    assert not out.forces_from_closing_lp
    assert out.residual < 1e-6 and out.strand_force_N.sum() > 100.0        # balancing forces, not the zeros
    assert out.result.deformed.strand_force_N.sum() > 100.0                   # the tables are not the zeros' LP
