"""A thin highspy wrapper: a sparse LP/QP in, a solution with a status out (thesis 6.1-6.2).

The thesis solved its models with CDC's APEX revised simplex, fed by an MPS
file (thesis 6.2, MJJ2 lines 866-930).  Here HiGHS plays APEX's part.  The
model is a :class:`LinearProgram` (CSC matrix, row and column bounds, cost,
optional Hessian); :class:`HighsSolver` keeps one ``highspy.Highs`` object and
the last optimal basis, so a sequence of similar models (postures of one
study) restarts the dual simplex from the previous basis.  A numerical outcome
(infeasible, unbounded, iteration limit) is a :class:`Solution` with a status,
never an exception.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import NamedTuple

import highspy
import numpy as np
import scipy.sparse as sp

INF = highspy.kHighsInf

_STATUS = {
    highspy.HighsModelStatus.kOptimal: "optimal",
    highspy.HighsModelStatus.kInfeasible: "infeasible",
    highspy.HighsModelStatus.kUnbounded: "unbounded",
    highspy.HighsModelStatus.kUnboundedOrInfeasible: "infeasible_or_unbounded",
    highspy.HighsModelStatus.kIterationLimit: "iteration_limit",
    highspy.HighsModelStatus.kTimeLimit: "time_limit",
    highspy.HighsModelStatus.kModelEmpty: "optimal",
}


_BANNER_SHOWN = False


def new_highs() -> highspy.Highs:
    """A silent Highs object. HiGHS prints its banner on stdout when the first one is made, before
    ``silent()`` can act, which would pollute command output; that one construction runs with the
    stdout file descriptor sent to /dev/null."""
    global _BANNER_SHOWN
    if _BANNER_SHOWN:
        h = highspy.Highs()
    else:
        import os
        import sys
        sys.stdout.flush()
        saved, null = os.dup(1), os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(null, 1)
            h = highspy.Highs()
        finally:
            os.dup2(saved, 1)
            os.close(saved)
            os.close(null)
        _BANNER_SHOWN = True
    h.silent()
    return h


@dataclass(frozen=True)
class LinearProgram:
    """minimise (or maximise) ``cost @ x + 0.5 x' H x`` s.t. ``row_lower <= A x <= row_upper``, col bounds.

    Parameters
    ----------
    matrix : (m, n) scipy.sparse matrix, converted to CSC
    row_lower, row_upper : (m,) ndarray; use ``-INF``/``INF`` for a free side, equal for an equation
    col_lower, col_upper : (n,) ndarray
    cost : (n,) ndarray
    hessian : (n, n) sparse symmetric matrix or None (then the model is an LP)
    row_names, col_names : names of rows and columns (kept for MPS files and reports)
    maximise : maximise instead of minimise
    """

    matrix: sp.csc_matrix
    row_lower: np.ndarray
    row_upper: np.ndarray
    col_lower: np.ndarray
    col_upper: np.ndarray
    cost: np.ndarray
    hessian: sp.csc_matrix | None = None
    row_names: tuple[str, ...] = field(default=())
    col_names: tuple[str, ...] = field(default=())
    maximise: bool = False

    def __post_init__(self):
        matrix = sp.csc_matrix(self.matrix)
        matrix.sort_indices()
        object.__setattr__(self, "matrix", matrix)
        m, n = matrix.shape
        for name, size in (("row_lower", m), ("row_upper", m), ("col_lower", n), ("col_upper", n), ("cost", n)):
            value = np.asarray(getattr(self, name), dtype=float).reshape(-1)
            if value.shape != (size,):
                raise ValueError(f"LinearProgram.{name}: expected shape ({size},), found {value.shape}")
            object.__setattr__(self, name, value)
        for name, size in (("row_names", m), ("col_names", n)):
            names = tuple(getattr(self, name))
            if names and len(names) != size:
                raise ValueError(f"LinearProgram.{name}: expected {size} names, found {len(names)}")
            object.__setattr__(self, name, names)
        if self.hessian is not None:
            hessian = sp.csc_matrix(self.hessian)
            if hessian.shape != (n, n):
                raise ValueError(f"LinearProgram.hessian: expected shape ({n}, {n}), found {hessian.shape}")
            object.__setattr__(self, "hessian", hessian)

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns)."""
        return self.matrix.shape


@dataclass(frozen=True)
class Solution:
    """Outcome of one solve.

    status : 'optimal', 'infeasible', 'unbounded', 'infeasible_or_unbounded', 'iteration_limit', ...
    objective : objective value (NaN unless optimal)
    x : (n,) column values; row_activity : (m,) A x; row_dual, col_dual : (m,), (n,) duals
    iterations : simplex iterations (0 for a QP solved by the QP solver)
    warm : the solve started from the previous basis
    """

    status: str
    objective: float
    x: np.ndarray
    row_activity: np.ndarray
    row_dual: np.ndarray
    col_dual: np.ndarray
    iterations: int = 0
    warm: bool = False

    @property
    def optimal(self) -> bool:
        """True when HiGHS reports an optimal solution."""
        return self.status == "optimal"


def _lower_triangle(hessian: sp.csc_matrix) -> sp.csc_matrix:
    """HiGHS takes the lower triangle of the Hessian, column-wise (HessianFormat.kTriangular)."""
    lower = sp.tril(hessian, format="csc")
    lower.sort_indices()
    return lower


def _pass(highs: highspy.Highs, lp: LinearProgram) -> None:
    """Load ``lp`` into ``highs`` in one call (numpy arrays, no per-element Python loop)."""
    m, n = lp.shape
    a = lp.matrix
    sense = highspy.ObjSense.kMaximize if lp.maximise else highspy.ObjSense.kMinimize
    args = (n, m, a.nnz)
    tail = (lp.cost, lp.col_lower, lp.col_upper, lp.row_lower, lp.row_upper,
            a.indptr[:-1].astype(np.int32), a.indices.astype(np.int32), a.data.astype(float))
    integrality = np.zeros(n, dtype=np.int32)  # all continuous
    if lp.hessian is None:
        status = highs.passModel(*args, int(highspy.MatrixFormat.kColwise), int(sense), 0.0, *tail, integrality)
    else:
        q = _lower_triangle(lp.hessian)
        status = highs.passModel(*args, q.nnz, int(highspy.MatrixFormat.kColwise),
                                 int(highspy.HessianFormat.kTriangular), int(sense), 0.0, *tail,
                                 q.indptr[:-1].astype(np.int32), q.indices.astype(np.int32), q.data.astype(float),
                                 integrality)
    if status == highspy.HighsStatus.kError:
        raise ValueError("HiGHS rejected the model (inconsistent bounds or matrix)")


class _Columns(NamedTuple):
    """A CSC matrix as its three arrays (what :func:`_pass` reads), without scipy's checks."""

    data: np.ndarray
    indices: np.ndarray
    indptr: np.ndarray
    shape: tuple[int, int]

    @property
    def nnz(self) -> int:
        return len(self.data)


class _FreeProgram(NamedTuple):
    """The arrays of an LP over its free columns (see :func:`without_fixed_columns`)."""

    matrix: _Columns
    row_lower: np.ndarray
    row_upper: np.ndarray
    col_lower: np.ndarray
    col_upper: np.ndarray
    cost: np.ndarray
    maximise: bool
    row_shift: np.ndarray                  # (m,) A_fixed x_fixed, moved to the row bounds
    hessian: None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.matrix.shape


def without_fixed_columns(lp: LinearProgram) -> tuple[_FreeProgram, np.ndarray]:
    """``lp`` with its fixed columns (lower == upper) removed and their contribution moved to the rows.

    A fixed column is a known number, not an unknown (the known reactions of the deformed LP,
    MJJ4 mode): ``A_free x_free = b - A_fixed x_fixed``.  The dual simplex then prices only the
    free columns (bench_study: the deformed LP's simplex about 1 ms = a sixth faster).

    Returns
    -------
    reduced : the model over the free columns (arrays only: no names, no Hessian)
    free : (n,) bool ndarray, the columns kept
    """
    a = lp.matrix
    fixed = lp.col_lower == lp.col_upper
    free = ~fixed
    counts = np.diff(a.indptr)
    keep_entry = np.repeat(free, counts)
    indptr = np.concatenate([[0], np.cumsum(counts[free])])
    matrix = _Columns(a.data[keep_entry], a.indices[keep_entry], indptr, (a.shape[0], int(free.sum())))
    shift = a @ np.where(fixed, lp.col_lower, 0.0)
    program = _FreeProgram(matrix, lp.row_lower - shift, lp.row_upper - shift, lp.col_lower[free],
                           lp.col_upper[free], lp.cost[free], lp.maximise, shift)
    return program, free


def _expand(lp: LinearProgram, reduced: Solution, free: np.ndarray, row_shift: np.ndarray) -> Solution:
    """The solution of ``lp`` from that of its reduced model: fixed columns at their value, their
    reduced cost ``c_j - a_j' y`` (the dual of the bound that holds them)."""
    x = lp.col_lower.copy()
    x[free] = reduced.x
    a = lp.matrix
    column_of_entry = np.repeat(np.arange(a.shape[1]), np.diff(a.indptr))
    col_dual = lp.cost - np.bincount(column_of_entry, a.data * reduced.row_dual[a.indices], a.shape[1])  # A' y
    col_dual[free] = reduced.col_dual
    activity = reduced.row_activity + row_shift  # A x over all columns (NaN unless optimal)
    return Solution(reduced.status, reduced.objective, x, activity, reduced.row_dual, col_dual,
                    reduced.iterations, reduced.warm)


def _pass_names(highs: highspy.Highs, lp: LinearProgram) -> None:
    for i, name in enumerate(lp.row_names):
        highs.passRowName(i, name)
    for j, name in enumerate(lp.col_names):
        highs.passColName(j, name)


class HighsSolver:
    """One HiGHS instance reused across solves, restarting from the last optimal basis.

    Parameters
    ----------
    warm_start : reuse the previous optimal basis when the next model has the same shape
    time_limit_s : wall-clock limit per solve, seconds
    drop_fixed : solve an LP without its fixed columns (:func:`without_fixed_columns`); the
        stored basis is then that of the reduced model, reused when the same columns are fixed
    """

    def __init__(self, warm_start: bool = True, time_limit_s: float = 60.0, drop_fixed: bool = False):
        self._highs = new_highs()
        self._time_limit_s = float(time_limit_s)
        self._warm_start = warm_start
        self._drop_fixed = drop_fixed
        self._basis = None
        self._shape: tuple = None

    @property
    def highs(self) -> highspy.Highs:
        """The underlying ``highspy.Highs`` object (for options)."""
        return self._highs

    def solve(self, lp: LinearProgram, *, names: bool = False) -> Solution:
        """Solve ``lp``; returns a :class:`Solution` whatever the outcome.

        names : also pass row/column names (needed only before :meth:`write_mps`)
        """
        if self._drop_fixed and lp.hessian is None and not names:
            reduced, free = without_fixed_columns(lp)
            return _expand(lp, self._run(reduced, (lp.shape, free.tobytes())), free, reduced.row_shift)
        return self._run(lp, lp.shape, names)

    def _run(self, lp: LinearProgram, shape_key, names: bool = False) -> Solution:
        """Pass ``lp``, start from the stored basis if it was stored for ``shape_key``, solve."""
        h = self._highs
        _pass(h, lp)
        if names:
            _pass_names(h, lp)
        warm = bool(self._warm_start and self._basis is not None and self._shape == shape_key
                    and lp.hessian is None)
        if warm:
            h.setBasis(self._basis)
        # HiGHS compares time_limit with the object's total run time, not this solve's (highspy 1.16):
        # without the offset a long study's solver fails every LP once 60 s of solves have added up
        h.setOptionValue("time_limit", h.getRunTime() + self._time_limit_s)
        h.run()
        solution = self._collect(lp, warm, shape_key)
        if lp.hessian is not None and solution.optimal:
            solution = polish(lp, solution)
        return solution

    def _collect(self, lp: LinearProgram, warm: bool, shape_key) -> Solution:
        h = self._highs
        model_status = h.getModelStatus()
        status = _STATUS.get(model_status) or h.modelStatusToString(model_status).lower()
        m, n = lp.shape
        sol = h.getSolution()
        info = h.getInfo()
        if status == "optimal":
            self._basis = h.getBasis() if lp.hessian is None else None
            self._shape = shape_key
            x = np.asarray(sol.col_value, dtype=float)
            activity = np.asarray(sol.row_value, dtype=float)
            row_dual = np.asarray(sol.row_dual, dtype=float) if sol.dual_valid else np.full(m, np.nan)
            col_dual = np.asarray(sol.col_dual, dtype=float) if sol.dual_valid else np.full(n, np.nan)
            objective = float(info.objective_function_value)
        else:
            self._basis = None
            x, activity = np.full(n, np.nan), np.full(m, np.nan)
            row_dual, col_dual, objective = np.full(m, np.nan), np.full(n, np.nan), float("nan")
        return Solution(status, objective, x, activity, row_dual, col_dual,
                        int(info.simplex_iteration_count), warm)

    def reset(self) -> None:
        """Forget the stored basis (the next solve starts cold)."""
        self._basis = None
        self._shape = None

    def write_mps(self, lp: LinearProgram, path: str | Path) -> Path:
        """Write ``lp`` (with its row and column names) to a free-format MPS file (thesis 6.2).

        A plain write; spinal.output.write_atomic makes it atomic for the commands.
        """
        path = Path(path)
        if path.suffix.lower() != ".mps":
            raise ValueError(f"MPS file name: expected a name ending .mps, found {path.name!r}")
        h = new_highs()
        _pass(h, lp)
        _pass_names(h, lp)
        if h.writeModel(str(path)) == highspy.HighsStatus.kError:
            raise OSError(f"{path}: HiGHS could not write the MPS file")
        return path

    def iis(self, lp: LinearProgram) -> tuple[np.ndarray, np.ndarray]:
        """Irreducible infeasible subset of an infeasible model.

        Returns
        -------
        rows, cols : int ndarrays of the row and column indices in the IIS (empty if feasible)
        """
        for strategy in (2, 4):  # HiGHS iis_strategy values that succeed on these models
            h = new_highs()
            _pass(h, lp)
            h.setOptionValue("iis_strategy", strategy)
            h.run()
            status, iis = h.getIis()
            if status != highspy.HighsStatus.kError and iis.valid_ and len(iis.row_index_):
                return np.asarray(iis.row_index_, dtype=int), np.asarray(iis.col_index_, dtype=int)
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)


def polish(lp: LinearProgram, solution: Solution, active_tol: float = 1e-7) -> Solution:
    """Remove the QP solver's constraint residual (about 1e-6 here) by a minimum-norm correction.

    HiGHS's QP solver stops at its feasibility tolerance; tightening it makes the active-set
    method fail on this model.  The correction ``dx`` solves ``A_act dx = r`` in the least-squares
    sense over the columns away from their bounds, where ``A_act`` holds the equations and the
    violated inequality rows and ``r`` the residual of each.  It changes x by about the residual,
    far below the model's accuracy, and is kept only if it leaves every bound satisfied.
    """
    x = np.clip(solution.x, lp.col_lower, lp.col_upper)  # the QP may leave bounds by ~1e-8
    activity = lp.matrix @ x
    target = np.clip(activity, lp.row_lower, lp.row_upper)
    rows = np.flatnonzero((lp.row_lower == lp.row_upper) | (target != activity))
    free = np.flatnonzero((x - lp.col_lower > active_tol) & (lp.col_upper - x > active_tol))
    if rows.size == 0 or free.size == 0:
        return solution
    a = lp.matrix[rows][:, free].toarray()
    dx = np.linalg.lstsq(a, target[rows] - activity[rows], rcond=None)[0]
    candidate = x.copy()
    candidate[free] += dx
    new_activity = lp.matrix @ candidate
    ok = (candidate >= lp.col_lower - 1e-12).all() and (candidate <= lp.col_upper + 1e-12).all()
    before = lp.matrix @ solution.x
    worse = np.maximum(lp.row_lower - new_activity, new_activity - lp.row_upper).max() > \
        np.maximum(lp.row_lower - before, before - lp.row_upper).max()
    if not ok or worse:
        return solution
    objective = float(lp.cost @ candidate + 0.5 * candidate @ (lp.hessian @ candidate))
    return Solution(solution.status, objective, candidate, new_activity, solution.row_dual, solution.col_dual,
                    solution.iterations, solution.warm)


def solve_mps(path: str | Path) -> Solution:
    """Read an MPS file with HiGHS and solve it (the read-back check of an exported model)."""
    path = Path(path)
    if not path.is_file():
        raise OSError(f"{path}: file not found")
    h = new_highs()
    if h.readModel(str(path)) == highspy.HighsStatus.kError:
        raise ValueError(f"{path}: HiGHS could not read the MPS file")
    h.run()
    status = _STATUS.get(h.getModelStatus(), "error")
    sol = h.getSolution()
    objective = float(h.getInfo().objective_function_value) if status == "optimal" else float("nan")
    x = np.asarray(sol.col_value, dtype=float)
    act = np.asarray(sol.row_value, dtype=float)
    return Solution(status, objective, x, act, np.asarray(sol.row_dual), np.asarray(sol.col_dual))


def solve(lp: LinearProgram) -> Solution:
    """Solve ``lp`` once with a fresh solver (no warm start)."""
    return HighsSolver(warm_start=False).solve(lp)




QP_ITERATION_CAP = 50_000    # QP iterations before a second try (the closing QPs that solved took at most 12028)
STALLED = ("iteration_limit", "time_limit")
SLACK_BUDGET_SLOP = 1e-9     # phase 2 of a slack QP: weighted slack within this of phase 1's (relative)


def solve_criterion_qp(solver: HighsSolver, lp: LinearProgram, slack_columns: int = 0) -> Solution:
    """An LP as it is; a convex QP with a diagonal Hessian first as given, within ``QP_ITERATION_CAP``
    iterations, and if it stops at that limit or the time limit, once more: in unit-curvature
    variables, or with ``slack_columns`` (its last columns, cost and no curvature) in two phases.

    HiGHS's active-set QP method works to absolute tolerances. On the criterion's QP (curvature
    2 / PCSA^2, about 1e-6 to 1e-3 per N^2) at a posture whose balancing forces are nearly unique, as at
    a reconciled one, it ran to its 60 s time limit in 5 of 22 closing QPs (0.1 mm readings through
    the node sets; 1e5 QP iterations in 2 s, where the others took 41-12028). In the variables
    ``z = x sqrt(H_ii)`` (Jacobi scaling, :func:`_unit_curvature`) each of the 5 solved in about
    0.01 s to a lower objective than HiGHS had reached, one of them to the objective of an independent
    solve (scipy's trust-constr, 73 s) within 1e-7; on the other 17 the scaled QP gives HiGHS's own
    optimum (strand forces within 2e-3 N). With the slack columns of thesis 10.5 the QP ran to the time
    limit even at the stored truth, scaled or not: see :func:`_slack_first`. The QP as given stays
    first (its results are unchanged where it solves), and a "solve error" is not retried.
    """
    if lp.hessian is None:
        return solver.solve(lp)
    solution = _capped(solver, lp)
    if solution.status not in STALLED or sp.triu(lp.hessian, k=1).nnz:
        return solution
    again = _slack_first(solver, lp, slack_columns) if slack_columns else _unit_curvature(solver, lp)
    return again if again.optimal else solution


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
    """The QP in ``z = x sqrt(H_ii)`` (columns without curvature as they are), mapped back to x."""
    curvature = lp.hessian.diagonal()
    scale = np.where(curvature > 0, 1.0 / np.sqrt(np.where(curvature > 0, curvature, 1.0)), 1.0)
    turn = sp.diags(scale, format="csc")
    scaled = replace(lp, matrix=lp.matrix @ turn, col_lower=lp.col_lower / scale, col_upper=lp.col_upper / scale,
                     cost=lp.cost * scale, hessian=sp.diags(curvature * scale ** 2, format="csc"))
    solution = solver.solve(scaled)
    if not solution.optimal:
        return solution
    return replace(solution, x=solution.x * scale, col_dual=solution.col_dual / scale)


def _slack_first(solver: HighsSolver, lp: LinearProgram, slack_columns: int) -> Solution:
    """The slack QP lexicographically: phase 1, the LP of the slack's cost alone (the least weighted
    slack, sigma); phase 2, the criterion alone with the weighted slack held to sigma (one more row,
    the slack columns free within it), by :func:`solve_criterion_qp`.

    Departs from the single weighted objective of thesis 10.5 (slack weight w per N plus the
    criterion): it is its limit for large w, slack as the last resort. On the stored truth's deformed
    QP (216 slack columns, w = 1000 per N) HiGHS stopped the weighted form at its time limit with the
    combined objective 166.2106; the two phases took 2.2 s and reached 166.1929 (criterion 2.008,
    weighted slack 164.185), and holding the slack at phase 1's values instead gave the same forces
    to 9e-6 N. Duals are phase 2's.
    """
    n = lp.shape[1]
    slack = np.arange(n) >= n - slack_columns
    phase_1 = solver.solve(replace(lp, hessian=None, cost=np.where(slack, lp.cost, 0.0)))
    if not phase_1.optimal:
        return phase_1
    budget = phase_1.objective * (1.0 + SLACK_BUDGET_SLOP) + 1e-12
    row = sp.csc_matrix(np.where(slack, lp.cost, 0.0)[None, :])
    phase_2 = solve_criterion_qp(solver, replace(lp, matrix=sp.vstack([lp.matrix, row]).tocsc(),
                                                 row_lower=np.append(lp.row_lower, -INF),
                                                 row_upper=np.append(lp.row_upper, budget),
                                                 cost=np.where(slack, 0.0, lp.cost)))
    if not phase_2.optimal:
        return phase_2
    x = phase_2.x
    return replace(phase_2, objective=float(lp.cost @ x + 0.5 * x @ (lp.hessian @ x)),
                   row_activity=phase_2.row_activity[:-1], row_dual=phase_2.row_dual[:-1])
