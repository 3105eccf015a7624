"""Data reconciliation: the posture and strand forces that both the films and the model accept.

Measurements y (landmarks of the final posture, each with its 3x3 covariance S_i from the
reconstruction), model h(x) (the landmarks of the poses x, rigid bodies, MJJ3), constraints
g(x, F) = 0 (the deformed-posture equilibrium with the known reactions, thesis eq. 10-1 and 10.5
with zero slack, :mod:`solve.consistent`), F >= 0 and the coupling rows.  Find

    min_x,F  (y - h(x))' S^-1 (y - h(x))    s.t.  missing(x, F) = 0,  F >= 0,  couplings

(Narasimhan & Jordache 2000, ch. 3 and 5; design.md section 12).  Only the final poses are free;
the steps between are the column interpolation (:func:`geometry.increments.interpolate_column`),
step 0 is the upright posture as fitted.  The thesis never reached a deformed posture that the LP
accepted without infeasible rows (ch. 10.3); this treats the geometry as the uncertain quantity it
is and adjusts it as little as its covariance allows.

Method (docs/reconcile.md): damped sequential quadratic programming.  Each step solves the
linearised problem ``min |r - G dx|^2_W + lambda |dx|^2 + prox |dF|^2`` subject to
``J dx - A dF = -missing``, F + dF >= 0 and the coupling rows, exactly and with all its bounds
(:mod:`solve.reconcile_qp`: dx eliminated through J, a 150-unknown QP for HiGHS), so every strand
that should enter or leave does so in the same step; a second-order correction repairs the steps the
equations' curvature spoils; lambda is a Levenberg-Marquardt trust region adapted on the ratio of
actual to predicted decrease of ``chi2 + mu (|missing|_1 + |pinned bar forces|_1)``.
J is the semi-analytic derivative of :mod:`solve.wrench_derivative` (a few ms instead of 102 chain
evaluations).  The structure's bars are held on or off while the iteration converges, the
tension-only rule is applied at the result and the rounds repeat until it holds (the first two
steps each take the rule at their start); a bar whose state alternates between rounds sits at its
kink and is pinned at zero force (:mod:`solve.reconcile_bars`). At the reconciled posture the strand
forces are the chain's own deformed LP without slack, or with slack within 1e-6 of the largest load
where HiGHS calls that LP infeasible (its criterion picks F among the balancing ones; the geometry
cannot; :func:`solve.reconcile_result.closing_lp`); an optional effort term
``effort_weight * sum(w F)`` (off by default) makes each step prefer cheap forces.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from solve.chain import ChainResult, CompleteModel
from solve.consistent import ROTATION_ARM_MM, ROW_SCALE, ConsistencyProblem, apply_step, landmark_map, moving_landmarks
from solve.reconcile_bars import PinnedBars, alternating_bars, nearest_kink, pin, pinned_rows
from solve.reconcile_metric import (
    SharedError,
    checked_errors,
    dense,
    effective_metric,
    shared_landmark_error,
    upright_transfer,
)
from solve.reconcile_qp import (
    eliminate,
    equilibrium_multipliers,
    second_order_correction,
    solve_step,
    step_program,
    step_solver,
)
from solve.reconcile_result import Reconciliation, Step, closing_lp, forces_source
from solve.reconcile_sampling import DRAW_SCALE_RANGE, moved_poses, reconciliation_draws, sampled_spread
from solve.reconcile_stats import ACTIVE_FORCE_N, Statistics, reconciliation_statistics
from solve.wrench_derivative import finite_difference_jacobian, missing_jacobian

MERIT_NOISE = 1e-9         # relative change of the merit below which a rejected step is round-off
CORRECT_BELOW = 0.75       # actual / predicted decrease below which a step gets the second-order correction
LARGEST_PENALTY = 1e12     # mu at most (per N)
PROGRESS_STEPS, PROGRESS_TOL = 50, 1e-6   # that many accepted steps lowering the merit by less than this of it stop
SETTLED_STEPS = 10         # at the damping limit: converged if the equations hold and the last that many accepted
SETTLED_CHI2 = 1e-4        # steps changed chi-square by under this of it (0.08 at 800: 2e-3 of its spread ~40)
SETTLED_LEAST = 3          # (over the steps since the equations held: at least this many of them)
REPORTED_RESIDUAL = 1e-6   # the reported forces balance the reconciled posture to this of the largest load
RULE_STEPS = 2             # first steps taken one at a time with the tension-only rule at their start (_first_steps)
DERIVATIVES = {"semi_analytic": missing_jacobian, "finite_difference": finite_difference_jacobian}


@dataclass(frozen=True)
class ReconcileOptions:
    """Settings of :func:`reconcile`.

    n_steps : increments from upright to final (the path is the column interpolation)
    tol : largest |missing| at the end, relative to the largest load (HiGHS closes the chain's
        own LP to about 1e-9 of it)
    decrease_tol : converged when the equations hold to ``tol`` and the next QP predicts a decrease
        of the merit below this times (1 + merit) (first-order optimality)
    max_iterations : SQP steps at most (all rounds)
    bar_rounds : rounds of "converge with the bars held, apply the tension-only rule" at most
    damping : initial Levenberg-Marquardt weight of |dx|^2 (chi-square per mm^2; the trust region)
    residual_penalty : mu, per N of linearised residual (exact-penalty weight; moment rows on 15 mm)
    effort_weight : weight of sum(w F) in each QP (0: the fit alone; documented in docs/reconcile.md)
    force_proximal : weight of (F - F_k)^2 per N^2 in each QP (makes the step unique; it vanishes at
        convergence, where F no longer changes)
    derivative : 'semi_analytic' (solve.wrench_derivative) or 'finite_difference' (one chain
        evaluation per pose component: the baseline of benchmarks/bench_reconcile.py)
    gross_error_sd : a landmark component whose normalised adjustment exceeds this is suspect
    se_samples : perturbed-data reconciliations for the group forces' SEs (0: the linearised SEs
        only; :mod:`solve.reconcile_sampling`); se_seed : their random seed; se_draw_scale : their draws
        are this multiple of the measurements' SD, their spread divided by it (docs/reconcile.md)
    """

    n_steps: int = 1
    tol: float = 1e-8
    decrease_tol: float = 1e-9
    max_iterations: int = 1000
    bar_rounds: int = 20
    damping: float = 1.0
    residual_penalty: float = 100.0
    effort_weight: float = 0.0
    force_proximal: float = 1e-6
    gross_error_sd: float = 4.0
    derivative: str = "semi_analytic"
    se_samples: int = 0
    se_seed: int = 0
    se_draw_scale: float = 1.0

    def __post_init__(self):
        if self.derivative not in DERIVATIVES:
            raise ValueError(f"derivative: expected one of {sorted(DERIVATIVES)}, found {self.derivative!r}")
        if int(self.n_steps) != self.n_steps or self.n_steps < 1:
            raise ValueError(f"n_steps: expected a whole number >= 1, found {self.n_steps!r}")
        if int(self.max_iterations) != self.max_iterations or self.max_iterations < 1:
            raise ValueError(f"max_iterations: expected a whole number >= 1, found {self.max_iterations!r}")
        if int(self.se_samples) != self.se_samples or self.se_samples < 0 or self.se_samples == 1:
            raise ValueError(f"se_samples: expected 0 or a whole number >= 2, found {self.se_samples!r}")
        low, high = DRAW_SCALE_RANGE
        if isinstance(self.se_draw_scale, bool) or not low <= self.se_draw_scale <= high:
            raise ValueError(f"se_draw_scale: expected a number from {low:g} to {high:g}, found {self.se_draw_scale!r}")
        for name in ("tol", "decrease_tol", "damping", "residual_penalty", "gross_error_sd"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected a value > 0, found {getattr(self, name)!r}")
        if not self.effort_weight >= 0:
            raise ValueError(f"effort_weight: expected a value >= 0, found {self.effort_weight!r}")


def model_decrease(step, df, residual, mapping, weight, damping, options, strand_weight) -> float:
    """Predicted decrease of chi2 (+ effort) by the linearised model, without the damping term."""
    after = residual - mapping @ step
    return float(residual @ (weight @ residual) - after @ (weight @ after) - options.effort_weight * strand_weight @ df)


def violation_l1(missing: np.ndarray, pinned_forces=()) -> float:
    """|missing|_1 with moment rows on the 15 mm arm, plus |pinned bars' forces|_1 (N): the merit's penalty."""
    return float(np.abs(np.tile(ROW_SCALE, len(missing) // 6) * missing).sum() + np.abs(pinned_forces).sum())


class _Fit:
    """Measurements, model landmarks and the merit of one reconciliation."""

    def __init__(self, problem: ConsistencyProblem, measured, covariance, options: ReconcileOptions,
                 transfer=None, upright_covariance=None, shared: SharedError | None = None):
        self.problem, self.options = problem, options
        landmarks, driver, slots = moving_landmarks(problem)
        usable = np.isfinite(measured[landmarks]).all(axis=1)
        self.landmarks, self.driver, self.slots = landmarks[usable], driver[usable], slots[usable]
        self.measured = measured[self.landmarks]
        moved = None if transfer is None else transfer[self.landmarks]
        common = None if shared is None else SharedError(shared.jacobian[self.landmarks], shared.covariance)
        self.weight, self.covariance = effective_metric(covariance[self.landmarks],     # S_full (reconcile_metric)
                                                        problem.model.landmark_body[self.landmarks], moved,
                                                        upright_covariance, common)
        layout = problem.model.lp.layout
        self.coupling = (layout.coupling.toarray(), layout.coupling_lower, layout.coupling_upper)
        self.strand_weight = layout.strand_weight
        self.qp = step_solver()                     # the steps' QPs
        self.penalty = options.residual_penalty     # mu, raised above the multipliers as they appear
        self.damping = options.damping              # the last _iterate's damping (carried by _first_steps)

    def points(self, positions, rotations) -> np.ndarray:
        steps_p, steps_r = self.problem.path(positions, rotations)
        return self.problem.model.geometry(steps_p[-1], steps_r[-1]).landmark_position[self.landmarks]

    def residual(self, positions, rotations) -> np.ndarray:
        """(3N,) measured minus model, mm."""
        return (self.measured - self.points(positions, rotations)).reshape(-1)

    def chi2(self, positions, rotations) -> float:
        r = self.residual(positions, rotations)
        return float(r @ (self.weight @ r))

    def mapping(self, positions, rotations) -> sp.csr_matrix:
        """(3N, E) landmark motion per unknown at these poses."""
        steps_p, _ = self.problem.path(positions, rotations)
        arms = self.points(positions, rotations) - steps_p[-1][self.driver]
        return landmark_map(arms, self.slots, len(self.problem.free))

    def linear(self, positions, rotations):
        """(3N,) residual r, (3N, E) mapping G and dense G' W G at these poses."""
        r0, mapping = self.residual(positions, rotations), self.mapping(positions, rotations)
        return r0, mapping, dense(mapping.T @ (self.weight @ mapping))

    def strands(self, eq) -> np.ndarray:
        """(E, S) the strands' wrench per N on the free bodies at the posture of ``eq`` (riders folded)."""
        problem = self.problem
        return problem.fold(eq.strands, problem.rider_arms(eq.positions[-1])).reshape(-1, len(self.strand_weight))

    def merit(self, positions, rotations, forces, missing, pinned_forces=()) -> float:
        """chi2 + mu (|missing|_1 on the 15 mm arm + |pinned bars' forces|_1) + effort."""
        return (self.chi2(positions, rotations) + self.penalty * violation_l1(missing, pinned_forces)
                + self.options.effort_weight * self.strand_weight @ forces)


class _Point(NamedTuple):
    """An iterate's linearisation: missing wrench (E,), its derivative (E, E), the posture equations,
    the pinned bars' forces (P,) N with their derivative (P, E) (None without pinned bars)."""

    missing: np.ndarray
    jacobian: np.ndarray
    eq: object
    pinned: tuple | None

    def violation_l1(self) -> float:
        """The merit's penalty term at this point (:func:`violation_l1`)."""
        return violation_l1(self.missing, self.pinned[0] if self.pinned is not None else ())

    def merit(self, fit: _Fit, positions, rotations, forces) -> float:
        """The merit (:meth:`_Fit.merit`) at these poses and forces with this point's equations."""
        return fit.merit(positions, rotations, forces, self.missing, self.pinned[0] if self.pinned is not None else ())

    def violation(self) -> float:
        """Largest |missing| or |pinned bar force|, N or N mm."""
        extra = np.abs(self.pinned[0]).max(initial=0.0) if self.pinned is not None else 0.0
        return max(float(np.abs(self.missing).max()), float(extra))


def _linearise(fit: _Fit, positions, rotations, forces, bars, pins: PinnedBars | None) -> _Point:
    """The missing wrench, its derivative and the pinned bars' rows at an iterate (bars held as ``bars``)."""
    problem = fit.problem
    missing, jac, eq = DERIVATIVES[fit.options.derivative](problem, positions, rotations, forces, ROTATION_ARM_MM,
                                                           bars)
    pinned = pinned_rows(problem, pins, positions, rotations, bars) if pins is not None else None
    return _Point(missing, jac, eq, pinned)


def _trial(fit: _Fit, positions, rotations, step, forces, bars, pins: PinnedBars | None):
    """The trial poses of ``step``, the merit there (bars held, pinned bars' forces in the penalty) and the
    missing wrench there (E,)."""
    problem = fit.problem
    trial = apply_step(positions, rotations, problem.free, step)
    try:
        eq = problem.equations(*trial, bars)
    except ValueError:                            # a posture the model cannot build: the step is rejected
        return trial, np.inf, np.full(len(step), np.nan)
    missing = problem.missing_of(eq, forces)
    merit = fit.merit(*trial, forces, missing, pins.forces(eq) if pins else ())
    return trial, (merit if np.isfinite(merit) else np.inf), missing


def _corrected(fit: _Fit, elimination, trial, missing, forces, bars, pins: PinnedBars | None):
    """The trial after the second-order correction (:func:`solve.reconcile_qp.second_order_correction`):
    poses, merit and the correction (E,)."""
    correction = second_order_correction(elimination, missing)
    poses, merit, _ = _trial(fit, *trial, correction, forces, bars, pins)
    return poses, merit, correction


def _step(fit: _Fit, point: _Point, linear, forces, damping: float):
    """The step's QP at this damping (:mod:`solve.reconcile_qp`): the QP outcome and the decrease of
    chi-square (+ effort) that the linearised model predicts for it."""
    options = fit.options
    r0, mapping, gram, elimination = linear
    program = step_program(elimination, forces, r0, mapping, fit.weight, gram, damping, fit.coupling, point.pinned,
                           options.force_proximal, options.effort_weight * fit.strand_weight)
    qp = solve_step(fit.qp, elimination, program)
    if not qp.optimal:
        return qp, np.nan
    return qp, model_decrease(qp.dx, qp.df, r0, mapping, fit.weight, damping, options, fit.strand_weight)


def _small(fit: _Fit, chi_drop: float, merit: float) -> bool:
    """A predicted decrease below ``decrease_tol`` of the merit (first-order stationarity)."""
    return abs(chi_drop) <= fit.options.decrease_tol * (1.0 + merit)


def _raise_penalty(fit: _Fit, qp, linear, damping: float) -> bool:
    """Raise mu above 1.1 times the largest equilibrium multiplier of this step (exactness of the l1
    merit; 148 per N at 0.01 mm against the default 100); True if it changed."""
    r0, mapping, gram, elimination = linear
    y = equilibrium_multipliers(elimination, qp.dx, r0, mapping, fit.weight, gram, damping)
    needed = 1.1 * float(np.abs(y / np.tile(ROW_SCALE, len(y) // 6)).max())
    if needed > fit.penalty and fit.penalty < LARGEST_PENALTY:
        fit.penalty = min(needed, LARGEST_PENALTY)
        return True
    return False


def _settled(parts: list, penalty: float, window: int) -> bool:
    """The last ``window`` accepted steps lowered the merit by under ``PROGRESS_TOL`` of it, both ends
    counted under the current ``penalty`` (it only rises; ``parts``: the objective chi2 + effort and the
    violation |missing|_1 of each accepted point)."""
    if len(parts) <= window:
        return False
    (before, violated), (objective, violation) = parts[-window - 1], parts[-1]
    merit = objective + penalty * violation
    return before + penalty * violated - merit <= PROGRESS_TOL * (1.0 + merit)


def _objective_settled(parts: list, window: int, held: float) -> bool:
    """The last ``window`` (at least ``SETTLED_LEAST``) accepted steps with the equations held (violation
    at most ``held``; a feasibility restoration trades chi-square for the penalty and is not judged)
    changed the objective (chi2 + effort) by under ``SETTLED_CHI2`` of it, either way."""
    trailing = 0
    while trailing < len(parts) and parts[-1 - trailing][1] <= held:
        trailing += 1
    window = min(window, trailing - 1)
    if window < min(SETTLED_LEAST, SETTLED_STEPS):
        return False
    before, objective = parts[-window - 1][0], parts[-1][0]
    return abs(before - objective) <= SETTLED_CHI2 * (1.0 + abs(objective))


def _parts(fit: _Fit, point: _Point, merit: float) -> tuple[float, float]:
    """(objective, violation) of a point whose merit under the current penalty is ``merit``."""
    violation = point.violation_l1()
    return merit - fit.penalty * violation, violation


def _iterate(fit: _Fit, positions, rotations, forces, scale: float, history: list, bars, iterations: int,
             pins: PinnedBars | None = None, damping: float | None = None):
    """Damped SQP steps on the constrained fit with the structure's bars held (``bars``; the ``pins``
    held at zero force), from ``damping`` (default ``options.damping``; where the step budget ends
    them, the damping reached is left in ``fit.damping``).  Each step solves the linearised problem
    with its bounds exactly (:mod:`solve.reconcile_qp`); a step whose actual decrease falls short of
    the predicted one is given the second-order correction and kept if that lowers the merit."""
    options = fit.options
    damping = options.damping if damping is None else damping
    point = _linearise(fit, positions, rotations, forces, bars, pins)
    merit = point.merit(fit, positions, rotations, forces)
    linear = None                                 # r, G, G' W G and the elimination at the iterate (reset on accept)
    start, parts = len(history), [_parts(fit, point, merit)]    # of the start and each accepted point
    while len(history) - start < iterations:
        residual = point.violation() / scale
        if _settled(parts, fit.penalty, PROGRESS_STEPS):
            # chi-square settled far below its own spread (sqrt(2 dof) ~ 40): converged where the equations
            # hold; where they do not, the steps go on for one more window (on a 1 mm trial the accepted
            # steps alternated between 1e-7 and 1e-11 of the largest load), then it is stuck
            if residual <= options.tol:
                return (positions, rotations, forces, "converged", f"no progress: {PROGRESS_STEPS} accepted "
                        f"steps lowered the merit by under {PROGRESS_TOL:g} of it")
            if _settled(parts, fit.penalty, 2 * PROGRESS_STEPS):
                return (positions, rotations, forces, "stalled",
                        f"no progress: {2 * PROGRESS_STEPS} accepted steps lowered the merit by under "
                        f"{PROGRESS_TOL:g} of it, and the equations do not hold")
        if linear is None:
            elimination = eliminate(point.jacobian, fit.strands(point.eq), point.missing)
            if elimination is None:
                message = "the missing wrench or its derivative is singular or not finite"
                return positions, rotations, forces, "stalled", message
            linear = (*fit.linear(positions, rotations), elimination)
        qp, chi_drop = _step(fit, point, linear, forces, damping)
        if not qp.optimal:
            damping = max(damping, 1e-6) * 10.0
            if qp.status in ("infeasible", "refused", "non-finite") or damping > 1e14:
                return positions, rotations, forces, "stalled", f"the step's QP: {qp.status}"
            continue
        if _raise_penalty(fit, qp, linear, damping):
            merit = point.merit(fit, positions, rotations, forces)
        confirming = None                         # the damping that looked stationary when the undamped step is tried
        if residual <= options.tol and _small(fit, chi_drop, merit):
            # stationary at this damping: confirm without it (the decrease shrinks like 1 / damping)
            undamped, undamped_drop = _step(fit, point, linear, forces, 0.0) if damping > 0 else (qp, chi_drop)
            if not (undamped.optimal and not _small(fit, undamped_drop, merit)):
                return positions, rotations, forces, "converged", ""
            qp, chi_drop, confirming, damping = undamped, undamped_drop, damping, 0.0
        step, df = qp.dx, qp.df
        new_forces = np.maximum(forces + df, 0.0)
        pins_after = np.abs(point.pinned[0] + point.pinned[1] @ step).sum() if point.pinned is not None else 0.0
        predicted = chi_drop + fit.penalty * (point.violation_l1() - pins_after)   # the linearised merit's decrease
        trial, trial_merit, missing = _trial(fit, positions, rotations, step, new_forces, bars, pins)
        ratio = (merit - trial_merit) / predicted if predicted > 0 else (1.0 if trial_merit <= merit else -1.0)
        if ratio < CORRECT_BELOW and np.isfinite(missing).all():
            corrected, corrected_merit, correction = _corrected(fit, linear[3], trial, missing, new_forces, bars, pins)
            if corrected_merit < trial_merit:
                trial, trial_merit, step = corrected, corrected_merit, step + correction
                ratio = (merit - trial_merit) / predicted if predicted > 0 else 1.0
        accepted = ratio > 0.1 or trial_merit <= merit
        history.append(Step(fit.chi2(positions, rotations), float(residual), float(damping),
                            float(np.abs(step).max()), float(ratio), bool(accepted)))
        if accepted:
            positions, rotations, forces = trial[0], trial[1], new_forces
            damping = damping / 3.0 if ratio > 0.75 else damping
            if len(history) - start >= iterations:    # no step left to take from here: no derivative needed
                break
            point = _linearise(fit, positions, rotations, forces, bars, pins)
            merit, linear = trial_merit, None
            parts.append(_parts(fit, point, merit))
        elif residual <= options.tol and abs(trial_merit - merit) <= MERIT_NOISE * (1.0 + merit):
            return (positions, rotations, forces, "converged",        # a function-value stopping rule
                    f"stopped on round-off: the proposed step changes the merit by under {MERIT_NOISE:g} of it")
        else:                                     # (after a rejected undamped step: from the damping before it)
            damping = max(damping, confirming or 0.0, 1e-6) * 10.0
            if damping > 1e14:
                if residual <= options.tol and _objective_settled(parts, SETTLED_STEPS, options.tol * scale):
                    # the linear model fails at every scale where the equations hold and chi-square has
                    # settled (a 1 mm trial: 2e-4 to 5e-3 over its last 10 steps, against a spread of ~40;
                    # the merit itself can still fall there: mu had risen to 1e10 with the damped steps'
                    # multipliers, and the equations' round-off dominated it)
                    return (positions, rotations, forces, "converged", f"no step lowers the merit at any "
                            f"damping; the last accepted steps with the equations held changed chi-square by "
                            f"under {SETTLED_CHI2:g} of it")
                return (positions, rotations, forces, "stalled",
                        "damping above 1e14 per mm^2: no step decreases the merit")
    fit.damping = damping
    return positions, rotations, forces, "max_iterations", f"{options.max_iterations} steps in all"


def _first_steps(fit: _Fit, positions, rotations, forces, scale: float, history: list):
    """The first ``RULE_STEPS`` accepted steps one at a time, each with the bars the tension-only rule
    gives at its start; the damping is carried from one trial to the next (a rejected step is tried
    again with more damping, not repeated) and into the first round. Returns the poses, forces,
    damping and the rule's bars reached (a start that converges or stalls ends them early).

    The measured posture is off the equilibrium by its noise, so the bars' state there is a noisy
    one: a round converged on it had to be repeated with ~10 of ~100 bars changed (0.1 mm, 20
    trials of the study: 2.7 rounds, 6.4 steps a reconciliation; with these steps 1.2 rounds, 4.0
    steps and the same posture, chi-square to 1e-9)."""
    damping, accepted = fit.options.damping, 0
    bars = fit.problem.equations(positions, rotations).structural.bar_active
    while accepted < RULE_STEPS and len(history) < fit.options.max_iterations:
        taken = len(history)
        moved = _iterate(fit, positions, rotations, forces, scale, history, bars, 1, damping=damping)
        if moved[3] != "max_iterations" or len(history) == taken:
            break                                 # converged or stalled at this posture: the rounds take it on
        damping = fit.damping
        if history[-1].accepted:
            positions, rotations, forces = moved[:3]
            accepted += 1
            bars = fit.problem.equations(positions, rotations).structural.bar_active
    return positions, rotations, forces, damping, bars


def _bar_rounds(fit: _Fit, positions, rotations, forces, scale: float, history: list):
    """Converge with the bars held, apply the tension-only rule at the result, repeat until it holds.

    Bars whose state alternates between rounds sit at their kink: they are pinned (held on with zero
    force, :mod:`solve.reconcile_bars`) and the rule is then checked on the others.  Returns the poses,
    forces, status, message and the pinned bars' mask (S - 1, L, B)."""
    options, problem = fit.options, fit.problem
    positions, rotations, forces, damping, bars = _first_steps(fit, positions, rotations, forces, scale, history)
    states, pinned = [], np.zeros_like(bars)
    for _ in range(options.bar_rounds):
        left = options.max_iterations - len(history)
        if left <= 0:
            return positions, rotations, forces, "max_iterations", f"{options.max_iterations} steps in all", pinned
        pins = pin(problem, pinned) if pinned.any() else None
        positions, rotations, forces, status, message = _iterate(fit, positions, rotations, forces, scale, history,
                                                                 bars | pinned, left, pins, damping)
        damping = None                            # later rounds start from the options' damping
        if status != "converged":
            return positions, rotations, forces, status, message, pinned
        rule = problem.equations(positions, rotations).structural.bar_active
        if np.array_equal(rule & ~pinned, bars & ~pinned):
            return positions, rotations, forces, status, message, pinned
        states.append(bars & ~pinned)
        alternating = alternating_bars(states, rule & ~pinned)
        if alternating is not None:
            pinned = pinned | nearest_kink(problem, positions, rotations, alternating)
            states = []
        bars = rule
    message = f"the bars' tension-only state still changing after {options.bar_rounds} rounds"
    return positions, rotations, forces, "max_iterations", message, pinned


def reconcile(model: CompleteModel, upright: tuple, start: tuple, measured: np.ndarray, covariance: np.ndarray,
              options: ReconcileOptions = ReconcileOptions(), progress=None,
              upright_covariance: np.ndarray | None = None, upright_registration: SharedError | None = None,
              final_registration: SharedError | None = None) -> Reconciliation:
    """Reconcile a final posture with the deformed-posture equilibrium.

    Parameters
    ----------
    model : the complete model (its settings fix the upright LP and the deformed LP's criterion)
    upright : (positions (B, 3) mm, rotations (B, 3, 3)) of step 0, held (the upright LP has free
        reactions, so it constrains nothing)
    start : (positions, rotations) of the final posture to start from (the measured poses)
    measured : (L, 3) mm, every landmark of landmarks.csv in the final posture (NaN: not measured)
    covariance : (L, 3, 3) mm^2 (rows of unmeasured landmarks ignored)
    options : :class:`ReconcileOptions`
    progress : None, or called with (done, total) after each of the ``se_samples`` reconciliations
    upright_covariance : (B, 6, 6) tangent covariance (mm, rad; geometry.pose) of the upright poses,
        or None (the upright exact). Its share of the final landmarks' residuals enters the metric
        (:mod:`solve.reconcile_metric`; the transfer evaluated once, at ``start``: a first-order
        metric, fixed during the iteration) and, with ``se_samples``, the draws move the upright.
        From node sets, the fits' own (``geometry.nodes.split_registration_share``), the registration apart:
    upright_registration : the upright's registration error, common to its poses: jacobian (B, 6, m)
        per pose, covariance (m, m); or None. Transported to the final landmarks like Sigma_U.
    final_registration : the final readings' registration error: jacobian (L, 3, m) per landmark,
        covariance (m, m) (geometry.nodes.upright_frame_readings); or None. Both enter the metric as
        a common term (:func:`solve.reconcile_metric.effective_metric`) and move the draws.

    Returns
    -------
    Reconciliation (a numerical failure is a status, not an exception)
    """
    n_b, n_l = len(model.body_names), len(model.local)
    measured, covariance = np.asarray(measured, float), np.asarray(covariance, float)
    if measured.shape != (n_l, 3) or covariance.shape != (n_l, 3, 3):
        raise ValueError(f"landmarks: expected ({n_l}, 3) positions and ({n_l}, 3, 3) covariances, "
                         f"found {measured.shape} and {covariance.shape}")
    for name, (p, r) in (("upright", upright), ("start", start)):
        if np.shape(p) != (n_b, 3) or np.shape(r) != (n_b, 3, 3):
            raise ValueError(f"{name}: expected ({n_b}, 3) positions and ({n_b}, 3, 3) rotations, "
                             f"found {np.shape(p)} and {np.shape(r)}")
    model.lp.solver.reset()
    problem = ConsistencyProblem(model, options.n_steps, (np.asarray(upright[0], float), np.asarray(upright[1], float)))
    positions, rotations = np.asarray(start[0], float), np.asarray(start[1], float)
    steps_p, steps_r = problem.path(positions, rotations)
    errors = checked_errors(upright_covariance, upright_registration, final_registration, n_b, measured)
    transfer = None
    if errors["upright_covariance"] is not None or errors["upright_registration"] is not None:
        transfer = upright_transfer(problem.upright_rotations, steps_r[-1], model.landmark_body, model.local)
    shared = shared_landmark_error(transfer, model.landmark_body, errors["upright_registration"],
                                   errors["final_registration"])
    fit = _Fit(problem, measured, covariance, options, transfer, errors["upright_covariance"], shared)
    first = model.run(steps_p, steps_r, tables=False)
    scale = max(first.largest_load_N, 1e-300)
    history: list[Step] = []
    forces = first.deformed.strand_force_N          # the slack LP's; without them (LP failed) start from zero
    forces = forces if np.isfinite(forces).all() else np.zeros(len(fit.strand_weight))
    *final, pinned = _bar_rounds(fit, positions, rotations, forces, scale, history)
    out = replace(_finish(fit, *final, scale, tuple(history), pinned), pinned_bars=int(pinned.sum()))
    if options.se_samples and out.statistics is not None:
        out = replace(out, statistics=_sampled_statistics(model, upright, out, measured, covariance, options,
                                                          progress, errors))
    return out


def _sampled_statistics(model: CompleteModel, upright: tuple, rec: Reconciliation, measured, covariance,
                        options: ReconcileOptions, progress=None, errors: dict | None = None) -> Statistics:
    """``rec.statistics`` with the group SEs over ``options.se_samples`` reconciliations of the measured
    landmarks plus draws from their covariance, each started from the reconciled posture; with the
    upright's ``errors`` (the keywords of :func:`reconcile`), each from the upright poses moved by a draw
    from them too (the upright is data as well: through the upright LP's reactions it moves the forces
    in a way the metric's transported share does not carry), and the registrations' common errors drawn
    once per reconciliation for all landmarks or poses."""
    errors = errors or {}
    single = replace(options, se_samples=0)
    start = (rec.positions[-1], rec.rotations[-1])
    draws, xi = reconciliation_draws(np.random.default_rng(options.se_seed), options.se_samples, covariance,
                                     len(upright[0]), errors, options.se_draw_scale)
    moved = errors.get("upright_covariance") is not None or errors.get("upright_registration") is not None
    uprights = [moved_poses(upright, x) if moved else upright for x in xi]

    def group_forces_of(landmarks, k):
        again = reconcile(model, uprights[k], start, landmarks, covariance, single, **errors)
        return again.statistics.group_force_N if again.statistics is not None else None

    spread = sampled_spread(group_forces_of, measured, draws, len(rec.statistics.group_names), progress)
    active = (spread.forces_N > ACTIVE_FORCE_N).mean(axis=0) if spread.mean_N is not None else None
    return replace(rec.statistics, group_se_sampled_N=spread.se_N / options.se_draw_scale, se_draws=spread.draws,
                   se_converged=spread.converged, group_sampled_mean_N=spread.mean_N, group_sampled_active=active,
                   se_draw_scale=options.se_draw_scale)


def _finish(fit: _Fit, positions, rotations, forces, status, message, scale, history, pinned) -> Reconciliation:
    """The chain at the reconciled posture, its forces, and the statistics of the adjustment.

    The strand forces reported are the chain criterion's among those that balance the reconciled
    posture exactly (the deformed LP without slack, or with slack within ``REPORTED_RESIDUAL`` of the
    largest load: :func:`closing_lp`); if that LP fails, the reconciliation's own.
    """
    problem, model = fit.problem, fit.problem.model
    steps_p, steps_r = problem.path(positions, rotations)
    eq = problem.equations(positions, rotations)
    closing = closing_lp(model, eq, tolerance=REPORTED_RESIDUAL * scale) if status == "converged" else None
    chain_forces = closing.strand_force_N if closing is not None and closing.optimal else forces
    residual = float(np.abs(problem.missing_of(eq, chain_forces)).max() / scale)
    if residual > REPORTED_RESIDUAL:
        chain_forces = forces
        residual = float(np.abs(problem.missing_of(eq, forces)).max() / scale)
    from_closing = chain_forces is not forces
    source = forces_source(closing if from_closing else None)
    if from_closing:                               # the closing LP's forces: the chain's pieces are those of ``eq``
        result = ChainResult(problem.upright, eq.structural, eq.known, closing, scale)
    else:                                          # the slack LP's tables at the posture
        result = model.run(steps_p, steps_r, tables=True)
    statistics = None
    if status == "converged":
        missing, jac, eq = missing_jacobian(problem, positions, rotations, chain_forces, ROTATION_ARM_MM)
        strands = fit.strands(eq)
        pin_rows = None
        if pinned.any():                              # their zero force binds the poses too
            bars = eq.structural.bar_active | pinned
            pin_rows = pinned_rows(problem, pin(problem, pinned), positions, rotations, bars)[1]
        statistics = reconciliation_statistics(fit, positions, rotations, chain_forces, jac, strands,
                                               ROTATION_ARM_MM, pin_rows)
    return Reconciliation(status, message, steps_p, steps_r, chain_forces, residual, result, fit.landmarks,
                          fit.measured, fit.points(positions, rotations), fit.covariance, statistics, history,
                          forces_source=source)
