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


def scaled_columns(lp: LinearProgram, scale: np.ndarray) -> LinearProgram:
    """``lp`` in the variables ``z = x / scale`` (scale (n,) > 0): A diag(s), bounds / s, cost * s,
    diag(s) H diag(s); a solution z maps back as x = s z (and a column dual as mu_z / s)."""
    turn = sp.diags(scale, format="csc")
    hessian = None if lp.hessian is None else sp.csc_matrix(turn @ lp.hessian @ turn)
    return replace(lp, matrix=sp.csc_matrix(lp.matrix @ turn), col_lower=lp.col_lower / scale,
                   col_upper=lp.col_upper / scale, cost=lp.cost * scale, hessian=hessian)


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
