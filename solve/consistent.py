"""Self-consistent deformed postures: synthetic truth for which the complete model closes exactly.

The thesis never obtained a feasible deformed-posture LP (ch. 10.3: 19, 70 and 46 infeasible
equations); with +-4 mm geometry it could not tell whether the data or the model was at fault
(10.4 (a)-(c)). To test the chain we need postures for which the answer is known: with exact
geometry the deformed LP (known reactions, slack of 10.5) must need no slack. Such a posture is
found here from a target movement, as the thesis did by hand for case 10.3 (a) ("successive
adjustments to obtain a deformation which would seemingly give suitable forces"), but exactly.

Unknowns: the final poses of the movable vertebrae (6 per body, world translation in mm and
rotation vector) and the strand forces F >= 0 with the coupling rows. Equations: the deformed
LP's six rows per body with the chain's known reactions R = R0 carried + dR(posture) (eq. 10-1),
the head's rows passed to T1 through the free head/T1 reaction (the chain leaves it unknown).
They are ``missing(x, F) = rest(x) - A(x) F = 0``: affine in F, stiff and non-linear in x
(the structure's inverse analysis, MJJ1, turns 0.01 mm into newtons).

Method: sequential linear programming in HiGHS (an SL1LP trust-region method). Each step
linearises at (x_k, F_k): ``missing_k + J_k dx - A_k (F - F_k) = 0``, with ``J_k`` the
finite-difference derivative of the missing wrench with respect to the posture at fixed F_k,
and solves one LP over both the posture change dx (trust region |dx| <= radius) and the forces F.

1. Phase "target": minimise the largest displacement of a landmark (secondary node of a moving
   body, any axis, mm) from its target position + 1e-2 x their mean + 1e-5 x the chain's strand
   cost sum(w F), the linearised residual elastic (penalty 1e3 per N, moment rows on the 15 mm
   arm); steps accepted on the ratio of actual to predicted reduction of that merit function.
2. Phase "polish": once the residual is below 1e-3 of the largest load and the deviation has
   settled, minimise sum |dx| + 1e-3 sum |F - F_k| subject to the linearised equations (a
   minimum-change Newton step) until the residual is at round-off (1e-10 of the largest load).

Why this formulation (docs/consistent.md): holding F fixed and correcting the load (the
first attempt) inverts ``I - K_geo K^-1``, which is nearly singular because the passive
column under the carried compressive pre-load is close to buckling; here the muscles take
the directions the structure cannot, and the posture is adjusted where the structure is stiff
(landmarks move by 0.05 mm for the 2 deg sample flexion, 1.3 mm for the 75 deg one). The small
strand-cost term makes F the chain criterion's cheapest forces at the posture reached; the
chain's own LP at the truth (minimum strand cost, slack weight 1000) then needs no slack.

Between upright and final the path is the column interpolation of
:func:`geometry.increments.interpolate_column` (what a run with ``steps = n`` builds), so
only the final pose is free and the stored intermediate steps are that interpolation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from geometry.increments import interpolate_column
from geometry.rotations import body_to_world, matrix_to_rotvec, rotvec_to_matrix
from solve.chain import GROUND_KINDS, ChainResult, CompleteModel
from solve.lp.assemble import MOMENT_ARM_MM
from solve.lp.highs import INF, HighsSolver, LinearProgram

ROTATION_ARM_MM = 20.0      # posture unknowns: rotations scaled to their arc on 20 mm (trust radius, FD step)
ROW_SCALE = np.array([1.0, 1.0, 1.0, 1 / MOMENT_ARM_MM, 1 / MOMENT_ARM_MM, 1 / MOMENT_ARM_MM])


@dataclass(frozen=True)
class ConsistencyOptions:
    """Settings of :func:`make_consistent` (defaults used for the sample postures).

    n_steps : increments from upright to final (the path is the column interpolation)
    tol : final largest |missing| (N, or N mm on the 15 mm arm) relative to the largest load
    switch_residual : phase "target" ends below this relative residual once the largest landmark
        deviation changes by less than ``settle_mm`` per iteration
    spread_weight, strand_cost, residual_penalty : objective weights of phase "target" (per mm
        of mean landmark deviation, per weighted N of strand force sum(w F), per N of linear residual)
    polish_force_weight : weight of sum |F - F_k| (per N) against sum |dx| (per mm) when polishing
    radius_mm : initial trust radius on every posture component (mm; rotations on 20 mm)
    fd_step_mm : finite-difference step of the posture Jacobian (mm; rotations on 20 mm)
    max_iterations, polish_iterations : iteration limits of the two phases
    """

    n_steps: int = 1
    tol: float = 1e-10
    switch_residual: float = 1e-3
    settle_mm: float = 1e-4
    spread_weight: float = 1e-2
    strand_cost: float = 1e-5
    residual_penalty: float = 1e3
    polish_force_weight: float = 1e-3
    radius_mm: float = 1.0
    fd_step_mm: float = 1e-6
    max_iterations: int = 40
    polish_iterations: int = 8

    def __post_init__(self):
        if int(self.n_steps) != self.n_steps or self.n_steps < 1:
            raise ValueError(f"n_steps: expected a whole number >= 1, found {self.n_steps!r}")
        for name in ("tol", "switch_residual", "settle_mm", "residual_penalty", "radius_mm", "fd_step_mm"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected a value > 0, found {getattr(self, name)!r}")


@dataclass(frozen=True)
class Iteration:
    """One trial step: phase ('target' or 'polish'), relative residual before it, largest landmark
    deviation from the target (mm) before it, trust radius (mm), largest |dx| (mm), accepted."""

    phase: str
    residual: float
    deviation_mm: float
    radius_mm: float
    step_mm: float
    accepted: bool


@dataclass(frozen=True)
class ConsistentPosture:
    """Outcome of :func:`make_consistent`.

    positions : (S, B, 3) mm; rotations : (S, B, 3, 3); steps 0..n, bodies.csv order
    strand_force_N : (n_strands,) forces that balance every body with the final posture
    status : 'converged', 'max_iterations' or 'lp_failed' (HiGHS status in ``message``)
    residual : largest |missing| relative to the largest load at the end
    history : the trial steps
    result : the complete model run on ``positions, rotations`` (its deformed LP's slack)
    """

    positions: np.ndarray
    rotations: np.ndarray
    strand_force_N: np.ndarray
    status: str
    residual: float
    history: tuple[Iteration, ...]
    result: ChainResult
    message: str = ""


@dataclass(frozen=True)
class PostureEquations:
    """The deformed LP's equations at one posture, with the pieces they are made of.

    positions, rotations : (S, B, ...) the path 0..n; geometry : LP geometry of the final step;
    structural : MJJ1 over the path; known : (J, 6) known reactions (NaN head/T1), world;
    centres : (J, 3) joint centres, mm; loads : solve.lp Loads;
    rest : (M, 6), strands : (M, 6, n_strands): ``missing = rest - strands @ F`` per movable body
    """

    positions: np.ndarray
    rotations: np.ndarray
    geometry: object
    structural: object
    known: np.ndarray
    centres: np.ndarray
    loads: object
    rest: np.ndarray
    strands: np.ndarray


def inferior_indices(model: CompleteModel) -> np.ndarray:
    """(B,) index of each body's inferior neighbour (bodies.csv ``inferior``), -1 for ground bodies."""
    names = model.body_names
    kinds = list(model.bodies["kind"])
    below = [str(b) if isinstance(b, str) else "" for b in model.bodies["inferior"]]
    return np.array([-1 if kinds[i] in GROUND_KINDS or below[i] not in names else names.index(below[i])
                     for i in range(len(names))])


def apply_step(positions: np.ndarray, rotations: np.ndarray, bodies: np.ndarray, step: np.ndarray):
    """Poses (B, ...) with ``bodies`` moved by ``step`` (len(bodies) * 6: mm, rotation on 20 mm, world)."""
    step = np.asarray(step, float).reshape(-1, 6)
    p, r = positions.copy(), rotations.copy()
    p[bodies] += step[:, :3]
    r[bodies] = rotvec_to_matrix(step[:, 3:] / ROTATION_ARM_MM) @ rotations[bodies]
    return p, r


class ConsistencyProblem:
    """The deformed LP's equations as functions of the final poses of the structure's movable bodies.

    Parameters
    ----------
    model : the complete model (its settings fix the upright LP, hence R0)
    n_steps : increments from upright (step 0) to the final posture
    upright : (positions (B, 3) mm, rotations (B, 3, 3)) of step 0; default bodies.csv
    """

    def __init__(self, model: CompleteModel, n_steps: int = 1, upright: tuple | None = None):
        self.model, self.n_steps = model, int(n_steps)
        self.upright_positions, self.upright_rotations = model.upright_poses() if upright is None else upright
        self.upright = model.solve_upright(self.upright_positions, self.upright_rotations, tables=False)
        self.inferior = inferior_indices(model)
        layout = model.lp.layout
        self.free = model.chain_index[~np.asarray(model.structure.fixed, bool)]       # (C,) body indices
        self.riders = layout.joint_superior[layout.joint_is_head]                    # the head
        self.carriers = layout.joint_inferior[layout.joint_is_head]                  # T1
        movable = list(layout.movable)
        others = sorted(set(movable) - set(self.free) - set(self.riders))
        if others or any(c not in self.free for c in self.carriers):
            raise ValueError(f"consistent postures: expected every movable body in the structural model or "
                             f"riding on one through a free reaction, found {[model.body_names[b] for b in others]}")
        self.row_of = np.array([movable.index(b) for b in self.free])
        self.rider_rows = np.array([movable.index(b) for b in self.riders], dtype=int)
        self.carrier_slots = np.array([list(self.free).index(b) for b in self.carriers], dtype=int)
        r0, p0 = self.upright_rotations, self.upright_positions
        low = self.carriers
        self.rider_rotation = np.swapaxes(r0[low], -1, -2) @ r0[self.riders]
        self.rider_offset = np.einsum("kji,kj->ki", r0[low], p0[self.riders] - p0[low])

    @property
    def n_unknowns(self) -> int:
        """Posture components: 6 per movable structural body."""
        return 6 * len(self.free)

    def path(self, positions: np.ndarray, rotations: np.ndarray):
        """Steps 0..n (S, B, 3), (S, B, 3, 3) from the final poses of ``free``; riders and ground follow."""
        p, r = self.upright_positions.copy(), self.upright_rotations.copy()
        p[self.free], r[self.free] = positions[self.free], rotations[self.free]
        r[self.riders] = r[self.carriers] @ self.rider_rotation
        p[self.riders] = body_to_world(r[self.carriers], p[self.carriers], self.rider_offset)
        if self.n_steps == 1:
            return np.stack([self.upright_positions, p]), np.stack([self.upright_rotations, r])
        fractions = np.arange(1, self.n_steps) / self.n_steps
        rot, pos = interpolate_column(self.upright_rotations, self.upright_positions, r, p, self.inferior, fractions)
        ground = self.inferior < 0
        rot[:, ground], pos[:, ground] = self.upright_rotations[ground], self.upright_positions[ground]   # exactly
        return (np.concatenate([self.upright_positions[None], pos, p[None]]),
                np.concatenate([self.upright_rotations[None], rot, r[None]]))

    def equations(self, positions: np.ndarray, rotations: np.ndarray, bar_active=None) -> PostureEquations:
        """The deformed LP's rows of every movable body at these final poses, and what made them
        (``bar_active``: the structure's bars held on or off, see analyse_increments)."""
        model, layout = self.model, self.model.lp.layout
        steps_p, steps_r = self.path(positions, rotations)
        geometry = model.geometry(steps_p[-1], steps_r[-1])
        structural = model.structural(steps_p, steps_r, bar_active)
        known = model.known_reactions(self.upright, structural, steps_p, steps_r)
        s = model.settings
        loads = model.lp.loads(geometry, s.dead_load_N, s.appliances)
        lp, _, centres = model.lp.program(geometry, model.options(0.0), loads, np.nan_to_num(known))
        n_strand, m_eq = layout.n_strands, layout.n_equilibrium_rows
        fixed = lp.col_lower[:layout.n_columns].copy()
        fixed[:n_strand] = 0.0                        # known reactions at their values, head/T1 at zero
        rest = (lp.row_lower[:m_eq] - lp.matrix[:m_eq, :layout.n_columns] @ fixed).reshape(-1, 6)
        strands = lp.matrix[:m_eq, :n_strand].toarray().reshape(-1, 6, n_strand)
        return PostureEquations(steps_p, steps_r, geometry, structural, known, centres, loads, rest, strands)

    def parts(self, positions: np.ndarray, rotations: np.ndarray):
        """``rest`` (E,) and ``strands`` (E, n_strands) of ``missing = rest - strands @ F`` (N, N mm).

        E = 6 per free body, rows in ``free`` order, moments about each body's final node;
        the riders' rows are added to their carriers' (moved about the carrier's node).
        """
        eq = self.equations(positions, rotations)
        arms = self.rider_arms(eq.positions[-1])
        return (self.fold(eq.rest[..., None], arms)[..., 0].reshape(-1),
                self.fold(eq.strands, arms).reshape(-1, eq.strands.shape[-1]))

    def rider_arms(self, final_positions: np.ndarray) -> np.ndarray:
        """(H, 3) mm from each carrier's node to its rider's node in the final posture."""
        return final_positions[self.riders] - final_positions[self.carriers]

    def fold(self, rows: np.ndarray, arms: np.ndarray) -> np.ndarray:
        """(M, 6, k) rows of all movable bodies -> (C, 6, k) of the free bodies, riders moved onto carriers."""
        out = rows[self.row_of].copy()
        rider = rows[self.rider_rows]                                       # (H, 6, k)
        moment = rider[:, 3:] + np.cross(arms[:, :, None], rider[:, :3], axis=1)
        np.add.at(out, self.carrier_slots, np.concatenate([rider[:, :3], moment], axis=1))
        return out

    def missing(self, positions, rotations, strand_force_N, bar_active=None) -> np.ndarray:
        """(E,) wrench every free body lacks with these strand forces (N, N mm)."""
        return self.missing_of(self.equations(positions, rotations, bar_active), strand_force_N)

    def missing_of(self, eq: PostureEquations, strand_force_N) -> np.ndarray:
        """(E,) :meth:`missing` from equations already evaluated."""
        arms = self.rider_arms(eq.positions[-1])
        return self.fold((eq.rest - eq.strands @ strand_force_N)[..., None], arms)[..., 0].reshape(-1)

    def jacobian(self, positions, rotations, strand_force_N, step_mm: float) -> np.ndarray:
        """(E, E) forward-difference derivative of :meth:`missing` by the posture (per mm; rotations on 20 mm)."""
        base = self.missing(positions, rotations, strand_force_N)
        n = self.n_unknowns
        columns = [self.missing(*apply_step(positions, rotations, self.free, step_mm * unit), strand_force_N)
                   for unit in np.eye(n)]            # 102 evaluations of the chain's equations
        return (np.array(columns) - base).T / step_mm


@dataclass(frozen=True)
class StepWeights:
    """Objective of one linearised step: largest deviation (per mm), each deviation component
    (per mm), strand cost (per weighted N), |F - F_k| (per N), linear residual (per N)."""

    largest: float
    spread: float
    strand: float
    force_change: float
    penalty: float


def step_program(rest, strands, jacobian, deviation, deviation_map, forces, radius_mm, weights: StepWeights,
                 coupling, coupling_lower, coupling_upper, strand_weight) -> LinearProgram:
    """The LP of one linearised step (SL1LP with a box trust region).

    Columns: dx (E), F (S), t (1), e (D) >= |deviation + G dx|, z+ z- (E) residual left,
    g (S) >= |F - F_k|, with G = ``deviation_map`` (D, E).
    Rows: equilibrium ``J dx - A F + z+ - z- = -rest`` (moment rows on the 15 mm arm), couplings
    of the strands, ``e >= +-(deviation + G dx)``, ``t >= e``, ``g >= +-(F - F_k)``.
    """
    n, s, d = jacobian.shape[0], strands.shape[1], len(deviation)
    scale = sp.diags(np.tile(ROW_SCALE, n // 6))
    g_map, eye, eye_d, eye_s = sp.csr_matrix(deviation_map), sp.identity(n), sp.identity(d), sp.identity(s)

    def zero(rows, cols):
        return sp.csr_matrix((rows, cols))

    k = coupling.shape[0]
    blocks = [
        [scale @ sp.csr_matrix(jacobian), scale @ sp.csr_matrix(-strands), zero(n, 1 + d), eye, -eye, zero(n, s)],
        [zero(k, n), sp.csr_matrix(coupling), zero(k, 1 + d + 2 * n + s)],
        [g_map, zero(d, s + 1), -eye_d, zero(d, 2 * n + s)],
        [-g_map, zero(d, s + 1), -eye_d, zero(d, 2 * n + s)],
        [zero(d, n + s), sp.csr_matrix(-np.ones((d, 1))), eye_d, zero(d, 2 * n + s)],
        [zero(s, n), -eye_s, zero(s, 1 + d + 2 * n), eye_s],
        [zero(s, n), eye_s, zero(s, 1 + d + 2 * n), eye_s]]
    matrix = sp.vstack([sp.hstack(row) for row in blocks], format="csc")
    target = -np.tile(ROW_SCALE, n // 6) * rest
    row_lower = np.concatenate([target, coupling_lower, np.full(3 * d, -INF), -forces, forces])
    row_upper = np.concatenate([target, coupling_upper, -deviation, deviation, np.zeros(d), np.full(2 * s, INF)])
    col_lower = np.concatenate([np.full(n, -radius_mm), np.zeros(s + 1 + d + 2 * n + s)])
    col_upper = np.concatenate([np.full(n, radius_mm), np.full(s + 1 + d + 2 * n + s, INF)])
    cost = np.concatenate([np.zeros(n), weights.strand * strand_weight, [weights.largest], np.full(d, weights.spread),
                           np.full(2 * n, weights.penalty), np.full(s, weights.force_change)])
    return LinearProgram(matrix, row_lower, row_upper, col_lower, col_upper, cost)


def landmark_map(arms: np.ndarray, slots: np.ndarray, n_bodies: int) -> sp.csr_matrix:
    """(3 N, 6 C) linear map of posture steps to landmark displacements: ``du = dt - [r]x dtheta``.

    arms : (N, 3) landmark minus its driving body's node, world, mm; slots : (N,) driving body
    (position in ``free``); rotation components are on the 20 mm arm.
    """
    n = len(slots)
    block = np.zeros((n, 3, 6))
    block[:, :, :3] = np.eye(3)
    skew = np.zeros((n, 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -arms[:, 2], arms[:, 1], -arms[:, 0]
    skew -= np.swapaxes(skew, 1, 2)
    block[:, :, 3:] = -skew / ROTATION_ARM_MM
    rows = np.broadcast_to(np.arange(3 * n).reshape(n, 3, 1), block.shape)
    cols = np.broadcast_to((6 * slots)[:, None, None] + np.arange(6), block.shape)
    return sp.csr_matrix((block.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * n, 6 * n_bodies))


def moving_landmarks(problem: ConsistencyProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Landmarks of the moving bodies (N,), the free body that drives each (N,) (a rider's carrier)
    and that body's position in ``problem.free`` (N,)."""
    free = list(problem.free)
    driver = dict(zip(problem.riders, problem.carriers)) | {b: b for b in free}
    body = problem.model.landmark_body
    landmarks = np.flatnonzero([b in driver for b in body])
    drivers = np.array([driver[b] for b in body[landmarks]])
    return landmarks, drivers, np.array([free.index(b) for b in drivers])


class _Stepper:
    """Evaluation, linearisation and one LP step of a :class:`ConsistencyProblem` towards a target.

    The distance from the target is that of the landmarks (secondary nodes) of the moving bodies,
    componentwise in mm: what the films show, in the units of the thesis's +-0.1 mm criterion.
    """

    def __init__(self, problem: ConsistencyProblem, target_positions, target_rotations, options: ConsistencyOptions):
        self.problem, self.options = problem, options
        layout = problem.model.lp.layout
        self.landmarks, self.driver, self.slots = moving_landmarks(problem)
        self.target_points = self.points(target_positions, target_rotations)
        self.coupling = (layout.coupling.toarray(), layout.coupling_lower, layout.coupling_upper)
        self.strand_weight = layout.strand_weight
        self.solver = HighsSolver(warm_start=False)
        spread = options.spread_weight / (3 * len(self.landmarks))
        self.target_weights = StepWeights(1.0, spread, options.strand_cost, 0.0, options.residual_penalty)
        self.polish_weights = StepWeights(0.0, 1.0, 0.0, options.polish_force_weight, options.residual_penalty)

    def points(self, positions, rotations) -> np.ndarray:
        """(N, 3) world positions of the landmarks of the moving bodies in the final posture."""
        steps_p, steps_r = self.problem.path(positions, rotations)
        return self.problem.model.geometry(steps_p[-1], steps_r[-1]).landmark_position[self.landmarks]

    def deviation(self, positions, rotations) -> np.ndarray:
        """(3 N,) landmark displacements from the target, mm."""
        return (self.points(positions, rotations) - self.target_points).reshape(-1)

    def merit(self, positions, rotations, forces):
        """Phase-"target" merit and the missing wrench: max|dev| + spread + strand cost + penalty |residual|."""
        missing = self.problem.missing(positions, rotations, forces)
        dev = np.abs(self.deviation(positions, rotations))
        w = self.target_weights
        value = (w.largest * dev.max() + w.spread * dev.sum() + w.strand * self.strand_weight @ forces
                 + w.penalty * np.abs(np.tile(ROW_SCALE, len(missing) // 6) * missing).sum())
        return value, missing

    def solve(self, positions, rotations, forces, radius_mm, polish: bool):
        """One linearised LP at (positions, forces): (status, dx, F, objective)."""
        problem = self.problem
        rest, strands = problem.parts(positions, rotations)
        jac = problem.jacobian(positions, rotations, forces, self.options.fd_step_mm)
        n = problem.n_unknowns
        if polish:                                   # e >= |dx|: the smallest change that closes
            deviation, mapping, weights = np.zeros(n), sp.identity(n, format="csr"), self.polish_weights
        else:
            points = self.points(positions, rotations)
            arms = points - problem.path(positions, rotations)[0][-1][self.driver]
            deviation, weights = (points - self.target_points).reshape(-1), self.target_weights
            mapping = landmark_map(arms, self.slots, len(problem.free))
        lp = step_program(rest, strands, jac, deviation, mapping, forces, radius_mm, weights, *self.coupling,
                          self.strand_weight)
        solution = self.solver.solve(lp)
        if not solution.optimal:
            return solution.status, None, None, np.nan
        new_forces = np.maximum(solution.x[n:n + len(forces)], 0.0)    # HiGHS may leave -1e-9 on a bound
        return solution.status, solution.x[:n], new_forces, solution.objective


def _target_phase(stepper: _Stepper, positions, rotations, forces, scale: float, history: list):
    """Trust-region SLP towards the target until the residual is small and the deviation settled."""
    options = stepper.options
    radius, settled = options.radius_mm, np.inf
    merit, missing = stepper.merit(positions, rotations, forces)
    for _ in range(options.max_iterations):
        residual = np.abs(missing).max() / scale
        deviation = np.abs(stepper.deviation(positions, rotations)).max()
        if residual <= options.switch_residual and abs(settled - deviation) <= options.settle_mm:
            return positions, rotations, forces, "settled"
        status, step, new_forces, objective = stepper.solve(positions, rotations, forces, radius, polish=False)
        if step is None:
            return positions, rotations, forces, f"lp_failed: {status}"
        trial = apply_step(positions, rotations, stepper.problem.free, step)
        trial_merit, trial_missing = stepper.merit(*trial, new_forces)
        predicted = merit - objective
        ratio = (merit - trial_merit) / predicted if predicted > 0 else -1.0
        accepted = ratio > 0.1
        history.append(Iteration("target", float(residual), float(deviation), float(radius), float(np.abs(step).max()),
                                 bool(accepted)))
        if accepted:
            settled = deviation
            positions, rotations = trial
            forces, merit, missing = new_forces, trial_merit, trial_missing
            if ratio > 0.75 and np.abs(step).max() > 0.99 * radius:
                radius *= 2.0
        else:
            radius = np.abs(step).max() / 4.0
    return positions, rotations, forces, "max_iterations"


def _polish_phase(stepper: _Stepper, positions, rotations, forces, scale: float, history: list):
    """Minimum-change Newton steps (LP) until the residual is at ``tol`` or stops falling."""
    options, problem = stepper.options, stepper.problem
    missing = problem.missing(positions, rotations, forces)
    for _ in range(options.polish_iterations):
        residual = np.abs(missing).max() / scale
        if residual <= options.tol:
            break
        status, step, new_forces, _ = stepper.solve(positions, rotations, forces, options.radius_mm, polish=True)
        if step is None:
            return positions, rotations, forces, f"lp_failed: {status}"
        trial = apply_step(positions, rotations, problem.free, step)
        trial_missing = problem.missing(*trial, new_forces)
        accepted = np.abs(trial_missing).max() < np.abs(missing).max()
        deviation = np.abs(stepper.deviation(positions, rotations)).max()
        history.append(Iteration("polish", float(residual), float(deviation), options.radius_mm,
                                 float(np.abs(step).max()), bool(accepted)))
        if not accepted:
            break                                      # the round-off floor
        positions, rotations = trial
        forces, missing = new_forces, trial_missing
    converged = np.abs(missing).max() / scale <= options.tol
    return positions, rotations, forces, "converged" if converged else "max_iterations"


def make_consistent(model: CompleteModel, target_positions: np.ndarray, target_rotations: np.ndarray,
                    options: ConsistencyOptions = ConsistencyOptions()) -> ConsistentPosture:
    """A posture close to a target for which the deformed LP closes without slack (exact geometry).

    Parameters
    ----------
    model : the complete model; its settings (criterion, weights, loads) fix the upright LP,
        so the posture is self-consistent for these settings only (thesis 10.3 (c))
    target_positions : (B, 3) mm; target_rotations : (B, 3, 3): the target final posture,
        bodies.csv order; ground bodies stay upright and the head rides on T1 as upright
    options : :class:`ConsistencyOptions` (``n_steps``: increments of the path)

    Returns
    -------
    ConsistentPosture (steps 0..n; status 'converged' when the largest missing wrench is at most
    ``tol`` times the largest load)
    """
    target_positions = np.asarray(target_positions, float)
    target_rotations = np.asarray(target_rotations, float)
    n_bodies = len(model.body_names)
    if target_positions.shape != (n_bodies, 3) or target_rotations.shape != (n_bodies, 3, 3):
        raise ValueError(f"target posture: expected ({n_bodies}, 3) positions and ({n_bodies}, 3, 3) rotations, "
                         f"found {target_positions.shape} and {target_rotations.shape}")
    model.lp.solver.reset()              # the same answer whatever the model solved before (no warm basis)
    problem = ConsistencyProblem(model, options.n_steps)
    stepper = _Stepper(problem, target_positions, target_rotations, options)
    start = model.run(*problem.path(target_positions, target_rotations), tables=False)
    scale = max(start.largest_load_N, 1e-300)
    history: list[Iteration] = []
    pose = _target_phase(stepper, target_positions, target_rotations, start.deformed.strand_force_N, scale, history)
    if not pose[3].startswith("lp_failed"):
        pose = _polish_phase(stepper, *pose[:3], scale, history)
    positions, rotations, forces, status = pose
    residual = float(np.abs(problem.missing(positions, rotations, forces)).max() / scale)
    steps_p, steps_r = problem.path(positions, rotations)
    result = model.run(steps_p, steps_r, tables=False)
    message = status.partition(": ")[2]
    return ConsistentPosture(steps_p, steps_r, forces, status.partition(":")[0], residual, tuple(history), result,
                             message)


def deviation_summary(model: CompleteModel, positions: np.ndarray, rotations: np.ndarray,
                      target_positions: np.ndarray, target_rotations: np.ndarray) -> dict[str, float]:
    """How far a final posture (B, ...) is from its target: largest primary-node shift (mm), body
    rotation (deg), landmark shift (mm) and change of a level's relative rotation (deg)."""
    turn = matrix_to_rotvec(rotations @ np.swapaxes(target_rotations, -1, -2))
    points = model.geometry(positions, rotations).landmark_position
    target_points = model.geometry(target_positions, target_rotations).landmark_position
    sup = model.chain_index[model.structure.superior]
    inf = model.chain_index[model.structure.inferior]

    def relative(r):
        return np.swapaxes(r[inf], -1, -2) @ r[sup]

    level = matrix_to_rotvec(relative(rotations) @ np.swapaxes(relative(target_rotations), -1, -2))
    return {"node_mm": float(np.linalg.norm(positions - target_positions, axis=-1).max()),
            "rotation_deg": float(np.degrees(np.linalg.norm(turn, axis=-1).max())),
            "landmark_mm": float(np.linalg.norm(points - target_points, axis=-1).max()),
            "level_rotation_deg": float(np.degrees(np.linalg.norm(level, axis=-1).max()))}
