"""One step of a reconciliation: the linearised problem with all its bounds, solved exactly.

At an iterate (poses x, strand forces F) the deformed equilibrium is linearised as
``J dx - A dF = -missing`` (J the derivative of the missing wrench, :mod:`solve.wrench_derivative`;
A the strands' unit wrenches; 6 rows per free body).  J is square (6 unknowns per free body) and
regular, since the discs hold every body against every other (condition number about 5e5 on the
sample), so the poses follow from the forces, ``dx = J^-1 (A dF - missing) = P dF + q``, and the
step is a convex QP in dF alone:

    min  |r - G (P dF + q)|_W^2 + lambda |P dF + q|^2 + prox |dF|^2 + effort w.dF
    s.t. F + dF >= 0,  lo <= C (F + dF) <= hi (coupling rows),  pinned bars  B (P dF + q) = -b

(r the landmark residual, G its derivative, W the inverse covariances, lambda the Levenberg-Marquardt
damping, B and b a pinned bar's force derivative and value, :mod:`solve.reconcile_bars`).  Its 150
unknowns take HiGHS's QP solver a few ms, and every strand and coupling row that should change its
state changes it in the same step: a sequential quadratic programme (Nocedal & Wright 2006, ch. 18)
instead of one bound per chain evaluation.  The linearisation ignores the curvature of the
equations, which is large where stiff discs turn micrometres into newtons; a step it spoils (the
Maratos effect) is repaired by the second-order correction ``dx_c = -J^-1 missing(x + dx)``
(Nocedal & Wright 2006, 18.3), which costs one more triangular solve and one chain evaluation.
"""

from __future__ import annotations

import warnings
from dataclasses import replace
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
from scipy import linalg

from solve.lp.highs import HighsSolver, LinearProgram, scaled_columns

LARGEST_CURVATURE = 1e10  # Hessian entries passed to HiGHS at most (its large_matrix_value is 1e15)
RELATIVE_PROXIMAL = 1e-14  # prox at least this times the largest curvature (condition number at most ~1e14)
QP_ITERATION_LIMIT = 20000  # HiGHS QP iterations per step at most (0.1 mm: median 280, largest 510 of 167 QPs)
QP_TIME_LIMIT_S = 10.0      # and seconds (a backstop; at 1e-4 mm noise one QP ran into HiGHS's default 60 s)
PIN_WEIGHT = 1e5          # a pinned bar's quadratic penalty over the largest curvature (step_program)
RETRY_PROXIMAL = 1e-4   # per N^2: added to prox when HiGHS's QP solver fails on a degenerate, ill-conditioned step
SCALED_CURVATURE = 1e4  # a strand's curvature at most, in the scaled variables of the last try (_solve_scaled)


class Elimination(NamedTuple):
    """The poses' step as a function of the forces' step: ``dx = P dF + q``.

    lu : LU factors of J (E, E); P : (E, S) mm per N; q : (E,) mm (rotations on the unknowns' arm)
    """

    lu: tuple
    P: np.ndarray
    q: np.ndarray


class QPStep(NamedTuple):
    """Outcome of :func:`solve_step`: status ('optimal' or HiGHS's), dx (E,) and dF (S,) N (NaN unless optimal)."""

    status: str
    dx: np.ndarray
    df: np.ndarray

    @property
    def optimal(self) -> bool:
        return self.status == "optimal"


def eliminate(jacobian: np.ndarray, strands: np.ndarray, missing: np.ndarray) -> Elimination | None:
    """Solve the linearised equilibrium ``J dx - A dF = -missing`` for dx; None if J is singular or
    J or the missing wrench is not finite.

    Parameters
    ----------
    jacobian : (E, E) derivative of the missing wrench by the unknowns (N, N mm per mm)
    strands : (E, S) the strands' wrench per N on the free bodies
    missing : (E,) missing wrench, N and N mm
    """
    if not (np.isfinite(jacobian).all() and np.isfinite(missing).all()):
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", linalg.LinAlgWarning)     # a zero pivot is checked below
        lu = linalg.lu_factor(jacobian, check_finite=False)
    if np.min(np.abs(np.diag(lu[0]))) <= 1e-14 * np.max(np.abs(np.diag(lu[0]))):
        return None
    p = linalg.lu_solve(lu, strands, check_finite=False)
    q = linalg.lu_solve(lu, -missing, check_finite=False)
    return Elimination(lu, p, q)


def step_program(elimination: Elimination, forces, residual, mapping, weight, gram, damping: float, coupling,
                 pinned, force_proximal: float, effort: np.ndarray) -> LinearProgram:
    """The QP of one step over dF (module docstring), with the coupling rows and the pinned bars.

    Parameters
    ----------
    forces : (S,) N, the current strand forces (feasible: >= 0, coupling rows within their bounds)
    residual : (3N,) mm measured minus model landmarks; mapping : (3N, E) their derivative G
    weight : (3N, 3N) W, mm^-2; gram : (E, E) G' W G
    damping : lambda, per mm^2; coupling : (C (R, S), lower (R,), upper (R,))
    pinned : (values b (P,) N, derivative B (P, E)) or None: the linearised pinned-bar forces
        ``b + B dx`` enter as the quadratic penalties ``rho_k (b + B dx)_k^2``, rho_k ``PIN_WEIGHT``
        times the largest curvature over |(B P)_k|^2 (with 1e3 over the largest row, two trials at
        1 mm noise left pinned forces of 1e-6 N, above the equations' tolerance).  As equations they
        made HiGHS's QP solver fail ("solve error") whenever a pinned bar's row was degenerate at the
        start (its force already zero).
    force_proximal : prox, per N^2 (raised to ``RELATIVE_PROXIMAL`` of the largest curvature: with
        1e-4 mm landmark SDs the curvature reaches 1e16 times prox and HiGHS's QP solver fails)
    effort : (S,) the effort term's weights (zero: off)
    """
    p, q = elimination.P, elimination.q
    n_strands = len(forces)
    curvature = gram + damping * np.eye(len(q))
    kp = curvature @ p
    hessian = 2.0 * (p.T @ kp)
    proximal = max(force_proximal, RELATIVE_PROXIMAL * float(np.diag(hessian).max()))
    hessian += 2.0 * proximal * np.eye(n_strands)
    cost = 2.0 * (kp.T @ q) - 2.0 * p.T @ (mapping.T @ (weight @ residual)) + effort
    if pinned is not None and len(pinned[0]):
        values, derivative = pinned
        rows, target = derivative @ p, -values - derivative @ q          # pinned forces: rows dF - target
        rho = PIN_WEIGHT * float(np.diag(hessian).max()) / np.maximum((rows ** 2).sum(axis=1), 1e-300)  # per bar
        hessian += 2.0 * rows.T @ (rho[:, None] * rows)
        cost -= 2.0 * rows.T @ (rho * target)
    hessian = 0.5 * (hessian + hessian.T)
    c, lower, upper = coupling
    now = c @ forces
    return LinearProgram(sp.csc_matrix(c), lower - now, upper - now, -forces, np.full(n_strands, np.inf), cost,
                         sp.csc_matrix(hessian))


def equilibrium_multipliers(elimination: Elimination, step: np.ndarray, residual, mapping, weight, gram,
                            damping: float) -> np.ndarray:
    """(E,) multipliers y of the linearised equilibrium rows at a step's solution, per N or N mm.

    Stationarity in dx of ``f + y'(J dx - A dF + missing)`` gives ``J' y = -grad_dx f`` with
    ``grad_dx f = 2 (G'WG + lambda) dx - 2 G'W r``.  The l1 merit is exact when its penalty exceeds
    |y_i| / ROW_SCALE_i (Nocedal & Wright 2006, theorem 17.3).
    """
    gradient = 2.0 * (gram @ step + damping * step) - 2.0 * mapping.T @ (weight @ residual)
    return -linalg.lu_solve(elimination.lu, gradient, trans=1, check_finite=False)


def step_solver() -> HighsSolver:
    """A HiGHS instance for the steps' QPs, with the iteration and time limits above."""
    solver = HighsSolver(warm_start=False, time_limit_s=QP_TIME_LIMIT_S)
    solver.highs.setOptionValue("qp_iteration_limit", QP_ITERATION_LIMIT)
    return solver


def solve_step(solver: HighsSolver, elimination: Elimination, program: LinearProgram) -> QPStep:
    """Solve the step's QP; dx from dF by the elimination.

    An objective whose curvature exceeds ``LARGEST_CURVATURE`` is divided down to it (the same
    minimiser; with the damping near its 1e14 limit HiGHS refuses values above 1e15, and its
    absolute tolerances forbid scaling the usual 1e4-1e8 down further).  With prox = 1e-6 the
    Hessian's condition number is about 1e6 or more, and at a degenerate vertex (bounds reached with
    zero multipliers) HiGHS's QP solver can report such a convex QP "unbounded"; it is then solved
    once more with prox raised by ``RETRY_PROXIMAL`` (a tiny toy case in the tests). Should that
    fail too, it is solved in scaled forces (:func:`_solve_scaled`): with 1 mm noise on both
    postures the Hessian's diagonal spanned 1e-3 to 2e15 (condition number 5e21) and HiGHS reported
    "solve error" on both tries at every damping, where the scaled QP solves at once.
    """
    solution = _solve(solver, program, 0.0)
    if not solution.optimal and solution.status != "infeasible":
        solution = _solve(solver, program, 2.0 * RETRY_PROXIMAL)
    if not solution.optimal and solution.status != "infeasible":
        solution = _solve_scaled(solver, program)
    if not solution.optimal:
        return QPStep(solution.status, np.full(len(elimination.q), np.nan), np.full(program.shape[1], np.nan))
    dx = elimination.P @ solution.x + elimination.q
    finite = np.isfinite(dx).all() and np.isfinite(solution.x).all()
    return QPStep("optimal" if finite else "non-finite", dx, solution.x)


def _solve(solver: HighsSolver, program: LinearProgram, extra_curvature: float):
    """HiGHS on ``program`` with ``extra_curvature`` added to its Hessian's diagonal, the objective
    divided so that its curvature stays below ``LARGEST_CURVATURE``; a model HiGHS refuses is the
    status 'refused', not an exception."""
    hessian = program.hessian + extra_curvature * sp.identity(program.shape[1], format="csc")
    unit = max(1.0, float(hessian.diagonal().max()) / LARGEST_CURVATURE)
    try:
        return solver.solve(replace(program, hessian=hessian / unit, cost=program.cost / unit))
    except ValueError:
        return _Refused()


def _solve_scaled(solver: HighsSolver, program: LinearProgram):
    """HiGHS on ``program`` in the variables ``z = dF / d``, ``d = min(1, (SCALED_CURVATURE / H_ii)^1/2)``
    (the stiff strands' curvature brought down to ``SCALED_CURVATURE``, the others left as they are),
    the solution mapped back to dF.  Full Jacobi scaling (unit curvature on every strand) blew up the
    strands no landmark sees (curvature 2 prox) and HiGHS failed on an ordinary step with it."""
    scale = np.minimum(1.0, np.sqrt(SCALED_CURVATURE / np.maximum(program.hessian.diagonal(), 1e-300)))
    solution = _solve(solver, scaled_columns(program, scale), 0.0)
    return _Scaled(solution.status, solution.optimal, solution.x * scale if solution.optimal else None)


class _Scaled(NamedTuple):
    status: str
    optimal: bool
    x: np.ndarray | None


class _Refused(NamedTuple):
    status: str = "refused"
    optimal: bool = False


def second_order_correction(elimination: Elimination, missing_after: np.ndarray) -> np.ndarray:
    """(E,) pose correction that removes, to first order, the missing wrench left after a step."""
    return linalg.lu_solve(elimination.lu, -missing_after, check_finite=False)
