"""The criterion's QP when HiGHS's active-set QP method stalls on it (a second try).

HiGHS's QP method works to absolute tolerances. On the quadratic criterion's QP (curvature
2 / PCSA^2, about 1e-6 to 1e-3 per N^2) at a posture whose balancing forces are nearly unique, as at
a reconciled one, it ran to its 60 s time limit in 5 of 22 closing QPs (0.1 mm readings through the
node sets: 1e5 QP iterations in 2 s, where the others took 41-12028), and with the slack columns of
thesis 10.5 even at the stored truth. :func:`solve_criterion_qp` tries the QP as given first, within
``QP_ITERATION_CAP`` iterations (its results are unchanged where it solves so), and where it stops at
that cap or the time limit solves it once more: without slack columns in unit-curvature variables
(:func:`_unit_curvature`), with them slack first (:func:`_slack_first`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import scipy.sparse as sp

from solve.lp.highs import INF, HighsSolver, LinearProgram, Solution, scaled_columns

QP_ITERATION_CAP = 50_000     # QP iterations before a second try (the closing QPs that solved took at most 12028)
STALLED = ("iteration_limit", "time_limit")
BUDGET_SLOP = 1e-9            # phase 2 of a slack QP: weighted slack within this of phase 1's (relative) + 1e-12


def solve_criterion_qp(solver: HighsSolver, lp: LinearProgram, slack_columns: int = 0) -> Solution:
    """An LP as it is; a convex QP with a diagonal Hessian as given within ``QP_ITERATION_CAP``
    iterations, and if it stops there or at the time limit once more (module docstring).

    slack_columns : the last columns are the slack pairs of thesis 10.5 (cost, no curvature); 0: none.
    A second try that proves the program infeasible is that verdict (the same feasible set); one that
    fails otherwise leaves the first outcome. A "solve error" is not retried; nor is a QP whose Hessian
    is not diagonal (as before: no cap).
    """
    if not 0 <= slack_columns <= lp.shape[1]:
        raise ValueError(f"slack_columns: expected 0 to {lp.shape[1]}, found {slack_columns!r}")
    if lp.hessian is None or (lp.hessian - sp.diags(lp.hessian.diagonal())).count_nonzero():
        return solver.solve(lp)
    solution = _capped(solver, lp)
    if solution.status not in STALLED:
        return solution
    again = _slack_first(solver, lp, slack_columns) if slack_columns else _unit_curvature(solver, lp)
    return again if again.optimal or again.status == "infeasible" else solution


def _capped(solver: HighsSolver, lp: LinearProgram) -> Solution:
    """``solver.solve(lp)`` within ``QP_ITERATION_CAP`` QP iterations (the solver's own limit restored)."""
    highs = solver.highs
    limit = highs.getOptionValue("qp_iteration_limit")[1]
    highs.setOptionValue("qp_iteration_limit", min(limit, QP_ITERATION_CAP))
    try:
        return solver.solve(lp)
    finally:
        highs.setOptionValue("qp_iteration_limit", limit)


def _unit_curvature(solver: HighsSolver, lp: LinearProgram) -> Solution:
    """The QP in ``z = x sqrt(H_ii)`` (Jacobi scaling; columns without curvature as they are), mapped
    back to x. On the 5 stalled closing QPs each solved in about 0.01 s to a lower objective than HiGHS
    had reached, one of them to that of an independent solve (scipy's trust-constr, 73 s) within 1e-7;
    on the 17 others it gives HiGHS's own optimum (strand forces within 2e-3 N)."""
    curvature = lp.hessian.diagonal()
    scale = np.where(curvature > 0, 1.0 / np.sqrt(np.where(curvature > 0, curvature, 1.0)), 1.0)
    solution = solver.solve(scaled_columns(lp, scale))
    if not solution.optimal:
        return solution
    return replace(solution, x=solution.x * scale, col_dual=solution.col_dual / scale)


def _slack_first(solver: HighsSolver, lp: LinearProgram, slack_columns: int) -> Solution:
    """The slack QP lexicographically: phase 1, the LP of the slack's cost alone (the least weighted
    slack); phase 2, the criterion alone with the weighted slack held to that (one row more, the slack
    columns free under it), by :func:`solve_criterion_qp`.

    Departs from the single weighted objective of thesis 10.5 (weight w per N of slack plus the
    criterion): it is that objective's solution for w large enough, slack as the last resort. The
    duals returned are the combination of the two phases' that is stationary for the weighted
    objective (phase 2's, plus phase 1's times 1 + the budget row's dual per weight; 4e-5 on the stored
    truth), but phase 1's bound multipliers belong to its own vertex, so their signs are not guaranteed.

    HiGHS failed on phase 2 in one form or the other, so the budget row is tried as it is and then
    divided by the largest weight: on the stored truth's deformed QP (w = 1000 per N) only the first
    solved (2.2 s; HiGHS had stopped the weighted QP at its time limit), on a reconciled posture's
    closing QP (w = 1e6 per N) only the second (HiGHS called the first infeasible).
    """
    n = lp.shape[1]
    weights = np.where(np.arange(n) >= n - slack_columns, lp.cost, 0.0)
    phase_1 = solver.solve(replace(lp, hessian=None, cost=weights))
    if not phase_1.optimal:
        return phase_1
    budget = phase_1.objective * (1.0 + BUDGET_SLOP) + 1e-12
    names = lp.row_names + ("slack_budget",) if lp.row_names else ()
    for unit in (1.0, max(float(np.abs(weights).max()), 1e-300)):
        phase_2 = solve_criterion_qp(solver, replace(
            lp, matrix=sp.vstack([lp.matrix, sp.csc_matrix(weights[None, :] / unit)]).tocsc(),
            row_lower=np.append(lp.row_lower, -INF), row_upper=np.append(lp.row_upper, budget / unit),
            cost=lp.cost - weights, row_names=names))
        if phase_2.optimal:
            break
    if not phase_2.optimal:
        return phase_2
    share = 1.0 + phase_2.row_dual[-1] / unit           # phase 1's multipliers in the weighted problem
    x = phase_2.x
    return replace(phase_2, objective=float(lp.cost @ x + 0.5 * x @ (lp.hessian @ x)),
                   row_activity=phase_2.row_activity[:-1],
                   row_dual=phase_2.row_dual[:-1] + share * phase_1.row_dual,
                   col_dual=phase_2.col_dual + share * phase_1.col_dual)
