"""The solver wrapper on the worked LPs of thesis 6.1, statuses, IIS, MPS and QP."""

import numpy as np
import scipy.sparse as sp

from solve.lp.highs import INF, HighsSolver, LinearProgram, solve, solve_mps


def _residual(lp, sol):
    act = lp.matrix @ sol.x
    return max(np.maximum(lp.row_lower - act, act - lp.row_upper).max(), 0.0)


def test_thesis_simplex_example_max_5x_3y():
    # thesis 6.1: maximise 5x + 3y s.t. 3x <= 15, 3x + 2y <= 17, 4y <= 16 -> z = 28, x = 5, y = 1
    lp = LinearProgram(sp.csc_matrix([[3, 0], [3, 2], [0, 4]]), [-INF] * 3, [15, 17, 16], [0, 0], [INF, INF],
                       [5, 3], maximise=True)
    sol = solve(lp)
    assert sol.status == "optimal"
    assert abs(sol.objective - 28) < 1e-9
    np.testing.assert_allclose(sol.x, [5, 1], atol=1e-9)
    assert _residual(lp, sol) <= 1e-6


def test_garvin_example():
    # thesis eq. 8-4 .. 8-9 (Garvin): maximise x1 + 2 x2 -> x1 = 2, x2 = 4 (point B)
    a = sp.csc_matrix([[-1, 3], [1, 1], [1, -1], [1, 3]])
    lp = LinearProgram(a, [-INF, -INF, -INF, 6], [10, 6, 2, INF], [0, 0], [INF, INF], [1, 2], maximise=True)
    sol = solve(lp)
    np.testing.assert_allclose(sol.x, [2, 4], atol=1e-9)
    assert abs(sol.objective - 10) < 1e-9
    assert _residual(lp, sol) <= 1e-6


def test_infeasible_is_a_status_and_iis_names_the_conflict():
    # x1 + x2 = 5 with 0 <= x <= 1: infeasible; a second, harmless row stays out of the IIS
    a = sp.csc_matrix([[1, 1, 0], [0, 0, 1]])
    lp = LinearProgram(a, [5, 0], [5, 10], [0, 0, 0], [1, 1, INF], [1, 1, 1])
    solver = HighsSolver()
    sol = solver.solve(lp)
    assert sol.status == "infeasible"
    assert np.isnan(sol.objective)
    rows, cols = solver.iis(lp)
    assert list(rows) == [0]


def test_unbounded_is_a_status():
    lp = LinearProgram(sp.csc_matrix([[1.0, -1.0]]), [0], [INF], [0, 0], [INF, INF], [-1, 0])
    assert solve(lp).status in ("unbounded", "infeasible_or_unbounded")


def test_mps_round_trip(tmp_path):
    a = sp.csc_matrix([[-1, 3], [1, 1], [1, -1], [1, 3]])
    lp = LinearProgram(a, [-INF, -INF, -INF, 6], [10, 6, 2, INF], [0, 0], [INF, INF], [1, 2], maximise=True,
                       row_names=("r84", "r85", "r86", "r87"), col_names=("x1", "x2"))
    path = HighsSolver().write_mps(lp, tmp_path / "garvin.mps")
    text = path.read_text()
    assert "x1" in text and "r87" in text
    back = solve_mps(path)
    assert abs(back.objective - solve(lp).objective) <= 1e-9 * 10


def test_qp_with_hessian():
    # minimise (x-1)^2 + (y-2)^2 = 0.5 x'(2I)x - 2x - 4y + 5 s.t. x + y = 1 -> x = 0, y = 1
    lp = LinearProgram(sp.csc_matrix([[1.0, 1.0]]), [1], [1], [-INF, -INF], [INF, INF], [-2, -4],
                       hessian=sp.diags([2.0, 2.0]))
    sol = solve(lp)
    assert sol.status == "optimal"
    np.testing.assert_allclose(sol.x, [0, 1], atol=1e-6)


def test_warm_start_reuses_the_basis():
    a = sp.csc_matrix([[3, 0], [3, 2], [0, 4]])
    solver = HighsSolver()
    first = solver.solve(LinearProgram(a, [-INF] * 3, [15, 17, 16], [0, 0], [INF, INF], [5, 3], maximise=True))
    second = solver.solve(LinearProgram(a, [-INF] * 3, [15, 17.5, 16], [0, 0], [INF, INF], [5, 3], maximise=True))
    assert not first.warm and second.warm
    assert second.iterations <= first.iterations
    assert abs(second.objective - 28.75) < 1e-9


def test_time_limit_is_per_solve_not_per_solver_lifetime():
    """HiGHS compares its time_limit with the object's total run time; each solve gets the limit on top
    of the time already used, so a solver reused for a long study keeps its full limit per solve."""
    lp = LinearProgram(sp.csc_matrix([[3, 0], [3, 2], [0, 4]]), [-INF] * 3, [15, 17, 16], [0, 0], [INF, INF],
                       [5, 3], maximise=True)
    solver = HighsSolver(time_limit_s=5.0)
    limits = []
    for _ in range(3):
        assert solver.solve(lp).optimal
        limits.append(solver.highs.getOptionValue("time_limit")[1])
        assert 5.0 <= limits[-1] <= solver.highs.getRunTime() + 5.0   # the run time before this solve + 5 s
    assert limits[0] < limits[1] < limits[2]                            # moved on with the time used
