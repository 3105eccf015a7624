"""Self-consistent deformed postures: synthetic truth for which the complete model closes exactly.

The thesis never obtained a feasible deformed-posture LP (ch. 10): its ±4 mm geometry could not
say whether the model or the data were at fault. To test the chain we need postures for which the
answer is known: with exact geometry, the deformed LP (known reactions, thesis 10.5) must need no
slack. Such a posture is built from a target movement:

1. start from the target poses (steps 0..n) and the loads that hold them, i.e. the applied forces
   of the structural inverse analysis per increment (MJJ1);
2. run the complete model; keep the strand forces its deformed LP chooses (least slack);
3. with those forces fixed, the equations' residual is the wrench each body lacks; ask the
   structure to supply it: subtract it from the last increment's load and solve the forward
   problem (loads -> deformation, same model) from the upright posture;
4. repeat until the largest residual is below ``tol`` times the largest load.

The head has no structural elements (its joint with T1 stays unknown in the deformed LP), so the
head's slack is handed to T1, through which the free head/T1 reaction passes it on.

The forward solve is the exact inverse of the incremental analysis on its own increments, so the
posture it returns is reproduced by the analysis the chain runs; the fixed point is a posture
where elastic forces, loads and some non-negative muscle forces are in equilibrium.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solve.chain import ChainResult, CompleteModel
from solve.structural import solve_forward


@dataclass(frozen=True)
class ConsistentPosture:
    """positions (S, B, 3) mm, rotations (S, B, 3, 3) in bodies.csv order; history of the largest
    slack relative to the largest load per iteration; the final chain result; status 'converged'
    or 'max_iterations' or 'forward_failed'."""

    positions: np.ndarray
    rotations: np.ndarray
    history: tuple[float, ...]
    result: ChainResult
    status: str


def body_poses(model: CompleteModel, chain_positions: np.ndarray, chain_rotations: np.ndarray,
               upright_positions: np.ndarray, upright_rotations: np.ndarray):
    """Chain-body poses (S, C, ...) -> every body (S, B, ...): the head rides on T1, ground stays."""
    n_steps = chain_positions.shape[0]
    positions = np.repeat(upright_positions[None], n_steps, axis=0)
    rotations = np.repeat(upright_rotations[None], n_steps, axis=0)
    positions[:, model.chain_index] = chain_positions
    rotations[:, model.chain_index] = chain_rotations
    names = model.body_names
    head, t1 = names.index("head"), names.index("T1")
    rel_rot = upright_rotations[t1].T @ upright_rotations[head]
    rel_pos = upright_rotations[t1].T @ (upright_positions[head] - upright_positions[t1])
    rotations[:, head] = rotations[:, t1] @ rel_rot
    positions[:, head] = positions[:, t1] + rotations[:, t1] @ rel_pos
    return positions, rotations


def wrench_on_chain(model: CompleteModel, per_movable: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Wrenches (M, 6) on the movable bodies (LP order) -> (C, 6) on the chain bodies, moments about
    their final nodes; the head's share goes to T1, through which the free head/T1 reaction passes it."""
    wrench = np.zeros((len(model.body_names), 6))
    wrench[model.lp.layout.movable] = per_movable
    head, t1 = model.body_names.index("head"), model.body_names.index("T1")
    final = positions[-1]
    moved = wrench[head].copy()
    moved[3:] += np.cross(final[head] - final[t1], wrench[head, :3])
    wrench[t1] += moved
    return wrench[model.chain_index]


def _poses_for(model, p0, r0, loads):
    """Forward solve of a load path -> every body's poses, or None when it fails."""
    forward = solve_forward(model.structure, p0[model.chain_index], r0[model.chain_index], loads)
    if forward.status != "converged":
        return None
    return body_poses(model, forward.positions, forward.rotations, p0, r0)


def make_consistent(model: CompleteModel, positions: np.ndarray, rotations: np.ndarray, *, tol: float = 1e-10,
                    max_iter: int = 12) -> ConsistentPosture:
    """Adjust a target movement (steps 0..n, bodies.csv order) until the deformed LP needs no slack.

    The strand forces are those the deformed LP chooses at the target (least slack); they are held
    fixed while the last increment's load is corrected so that the missing wrench of every body
    vanishes. The missing wrench depends on the correction through the forward solve and the
    geometry (lines of action, moment arms of the weights): a flexible column under fixed loads is
    far from linear (a 1 N change can move T1 by tens of mm), so the correction is found by
    Newton's method with a finite-difference Jacobian, then Broyden updates, and a backtracking
    line search. At the solution those strand forces balance every body, so the deformed LP is
    feasible without slack.
    """
    positions, rotations = np.asarray(positions, float), np.asarray(rotations, float)
    p0, r0 = positions[0], rotations[0]
    first = model.run(positions, rotations, tables=False)
    forces = first.deformed.strand_force_N
    base = model.structural(positions, rotations).applied.copy()   # (n, C, 6) per increment
    movable = ~model.structure.fixed
    n_c = int(movable.sum())
    scale = max(first.largest_load_N, 1e-300)
    step_size = np.tile([1e-3, 1e-3, 1e-3, 1e-2, 1e-2, 1e-2], n_c)     # N, N mm

    def evaluate(correction):
        loads = base.copy()
        loads[-1][movable] -= correction.reshape(n_c, 6)
        poses = _poses_for(model, p0, r0, loads)
        if poses is None:
            return None, None
        missing = wrench_on_chain(model, model.equation_residual(*poses, first.upright, forces), poses[0])
        return missing[movable].reshape(-1), poses

    correction = np.zeros(6 * n_c)
    value, poses = evaluate(correction)
    history, status, jacobian = [], "max_iterations", None
    for _ in range(max_iter):
        ratio = float(np.abs(value).max()) / scale
        history.append(ratio)
        if ratio <= tol:
            status = "converged"
            break
        if jacobian is None:
            jacobian = np.column_stack([(evaluate(correction + h * e)[0] - value) / h
                                        for h, e in zip(step_size, np.eye(6 * n_c))])
        delta = np.linalg.lstsq(jacobian, -value, rcond=None)[0]
        for t in (1.0, 0.5, 0.25, 0.125, 0.0625):                 # backtracking on max |missing|
            trial, trial_poses = evaluate(correction + t * delta)
            if trial is not None and np.abs(trial).max() < np.abs(value).max():
                break
        else:
            status = "stalled"
            break
        step = t * delta
        jacobian = jacobian + np.outer(trial - value - jacobian @ step, step) / (step @ step)   # Broyden
        correction, value, poses = correction + step, trial, trial_poses
    positions, rotations = poses
    result = model.run(positions, rotations, tables=False)
    return ConsistentPosture(positions, rotations, tuple(history), result, status)
