"""The criterion's QP: a stalled solve retried in unit-curvature variables (solve.lp.criterion_qp)."""

from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp

import solve.lp.criterion_qp as highs_module
from solve.lp.criterion_qp import solve_criterion_qp
from solve.lp.highs import INF, HighsSolver, LinearProgram, Solution


def _strand_qp(hessian=None) -> LinearProgram:
    """min sum (F_i / PCSA_i)^2 - 0.01 F_5 s.t. two balance rows, F >= 0: curvatures 2e-6 to 2e-2 per N^2,
    as on the model (PCSA 10-1000 mm^2); F_4 <= 12 N binds; the sixth column, bounded, has no curvature
    (a reaction part)."""
    pcsa = np.array([10.0, 40.0, 100.0, 300.0, 1000.0])
    matrix = sp.csc_matrix([[1.0, 0.8, 0.5, -0.3, 1.2, 0.0], [0.2, -0.4, 1.0, 0.9, 0.3, 1.0]])
    curvature = np.concatenate([2.0 / pcsa ** 2, [0.0]])
    lower, upper = np.r_[np.zeros(5), -5.0], np.r_[np.full(3, INF), 12.0, INF, 5.0]
    hessian = hessian if hessian is not None else sp.diags(curvature, format="csc")
    return LinearProgram(matrix, [50.0, 20.0], [50.0, 20.0], lower, upper, [0, 0, 0, 0, -0.01, 0], hessian)


def _counting(solver):
    calls = []
    real = solver.solve

    def solve(lp, names=False):
        out = real(lp, names=names)
        calls.append(out.status)
        return out
    solver.solve = solve
    return calls


def test_a_stalled_qp_is_solved_again_in_unit_curvature_variables(monkeypatch):
    lp = _strand_qp()
    direct = HighsSolver().solve(lp)
    assert direct.optimal
    monkeypatch.setattr(highs_module, "QP_ITERATION_CAP", 1)            # the QP as given stops at once
    solver = HighsSolver()
    calls = _counting(solver)
    out = solve_criterion_qp(solver, lp)
    assert calls == ["iteration_limit", "optimal"]
    assert out.optimal
    np.testing.assert_allclose(out.x, direct.x, atol=1e-6 * np.abs(direct.x).max())     # mapped back to N
    np.testing.assert_allclose(lp.matrix @ out.x, [50.0, 20.0], atol=1e-7)
    assert out.objective == pytest.approx(direct.objective, rel=1e-7)
    # the duals to the QP solver's tolerance (1e-3 relative here), per N and not per scaled unit
    np.testing.assert_allclose(out.row_dual, direct.row_dual, rtol=1e-2)
    np.testing.assert_allclose(out.col_dual, direct.col_dual, atol=1e-2 * np.abs(direct.col_dual).max())
    assert solver.highs.getOptionValue("qp_iteration_limit")[1] == 2147483647    # the cap is not left behind


def test_a_qp_that_solves_is_solved_once_as_given():
    solver = HighsSolver()
    calls = _counting(solver)
    assert solve_criterion_qp(solver, _strand_qp()).optimal and calls == ["optimal"]
    lp = LinearProgram(sp.csc_matrix([[1.0, 1.0]]), [1], [1], [0, 0], [INF, INF], [1, 2])
    assert solve_criterion_qp(solver, lp).optimal and calls == ["optimal", "optimal"]     # an LP as it is


def _slack_qp() -> LinearProgram:
    """Three strands, two balance rows with the slack pair of thesis 10.5 (weight 1000 per N): F1 + F2 = 10
    and F2 + F3 = -2 need 2 N of slack, so F = (10, 0, 0) with z- = 2 on the second row. F1 also has a
    linear cost (0.5 per N), which phase 1 must leave out: with it, its budget would let F2 take over."""
    strands = sp.csc_matrix([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0]])
    matrix = sp.hstack([strands, sp.identity(2), -sp.identity(2)]).tocsc()
    curvature = np.r_[2.0 / np.array([10.0, 100.0, 1000.0]) ** 2, np.zeros(4)]
    return LinearProgram(matrix, [10.0, -2.0], [10.0, -2.0], np.zeros(7), np.full(7, INF),
                         np.r_[0.5, 0.0, 0.0, np.full(4, 1000.0)], sp.diags(curvature, format="csc"))


def test_a_stalled_slack_qp_is_solved_slack_first(monkeypatch):
    lp = _slack_qp()
    stalled = Solution("time_limit", np.nan, np.full(7, np.nan), np.full(2, np.nan), np.full(2, np.nan),
                       np.full(7, np.nan))
    # HiGHS's stall on the QP as given is simulated: the toy solves at once
    monkeypatch.setattr(highs_module, "_capped", lambda solver, program: stalled if program is lp
                        else solver.solve(program))
    solver = HighsSolver()
    calls = _counting(solver)
    out = solve_criterion_qp(solver, lp, slack_columns=4)
    assert calls == ["optimal", "optimal"]                    # phase 1 (an LP), phase 2
    assert out.optimal
    np.testing.assert_allclose(out.x, [10, 0, 0, 0, 0, 0, 2], atol=1e-6)
    assert out.objective == pytest.approx(2000.0 + 5.0 + 0.5 * 0.02 * 100, rel=1e-9)   # slack + criterion
    assert out.row_activity.shape == (2,) and out.row_dual.shape == (2,)          # phase 2's budget row dropped
    # the duals of the weighted program (stationary: c + H x - A'y - mu = 0), as HiGHS gives them solving it
    direct = HighsSolver().solve(lp)
    stationarity = lp.cost + lp.hessian @ out.x - lp.matrix.T @ out.row_dual - out.col_dual
    assert np.abs(stationarity).max() < 1e-5
    np.testing.assert_allclose(out.row_dual, direct.row_dual, rtol=1e-4)
    np.testing.assert_allclose(out.col_dual, direct.col_dual, atol=1e-3)
    named = replace(lp, row_names=("balance.0", "balance.1"))                 # names: one more for the budget row
    assert solve_criterion_qp(solver, named, slack_columns=4).optimal
    with pytest.raises(ValueError, match="slack_columns"):
        solve_criterion_qp(solver, lp, slack_columns=8)


@pytest.mark.parametrize("case", ["infeasible", "not diagonal"])
def test_no_second_try_for_an_infeasible_or_coupled_qp(monkeypatch, case):
    lp = _strand_qp()
    if case == "infeasible":                                            # row 0 both = 50 and <= -1
        lp = LinearProgram(sp.vstack([lp.matrix, lp.matrix[0]]).tocsc(), [50.0, 20.0, -INF], [50.0, 20.0, -1.0],
                           lp.col_lower, lp.col_upper, lp.cost, lp.hessian)
    if case == "not diagonal":
        coupled = lp.hessian.toarray()
        coupled[0, 1] = coupled[1, 0] = 1e-6
        lp = _strand_qp(sp.csc_matrix(coupled))
    monkeypatch.setattr(highs_module, "QP_ITERATION_CAP", 1)
    solver = HighsSolver()
    calls = _counting(solver)
    out = solve_criterion_qp(solver, lp)
    assert len(calls) == 1
    assert out.status == ("infeasible" if case == "infeasible" else "optimal")    # not diagonal: no cap either


@pytest.mark.parametrize("second, expected", [("solve error", "iteration_limit"), ("infeasible", "infeasible")])
def test_a_failed_second_try_leaves_the_first_outcome_unless_it_proves_infeasibility(monkeypatch, second, expected):
    lp = _strand_qp()
    failed = Solution(second, np.nan, np.full(6, np.nan), np.full(2, np.nan), np.full(2, np.nan), np.full(6, np.nan))
    monkeypatch.setattr(highs_module, "QP_ITERATION_CAP", 1)
    monkeypatch.setattr(highs_module, "_unit_curvature", lambda solver, program: failed)
    assert solve_criterion_qp(HighsSolver(), lp).status == expected


@pytest.mark.parametrize("own", [5, 2147483647])
def test_the_cap_is_the_smaller_limit_and_is_restored_even_on_an_error(own):
    solver = HighsSolver()
    solver.highs.setOptionValue("qp_iteration_limit", own)              # the solver's own: below the cap, above
    seen = []

    def failing(lp, names=False):
        seen.append(solver.highs.getOptionValue("qp_iteration_limit")[1])
        raise ValueError("HiGHS rejected the model")
    solver.solve = failing
    with pytest.raises(ValueError, match="rejected"):
        highs_module._capped(solver, _strand_qp())
    assert seen == [min(own, highs_module.QP_ITERATION_CAP)]
    assert solver.highs.getOptionValue("qp_iteration_limit")[1] == own
