"""Derivative of the deformed-posture equations with respect to the poses, without re-running the chain.

The deformed LP's rows (thesis eq. 10-1, MJJ4) for every movable body read
``missing = -W_loads - W_reactions(K) - A F``: the loads, the known reactions K (upright R0 carried
with the inferior body + the structural change dR, MJJ1) and the strands.  Every term is a force at
a point that moves with a body, so its change under a small motion of the bodies is closed-form.
A body's motion is its tangent ``xi = (dt, dtheta)``: translation of the primary node (mm, world)
and a rotation vector (rad, world, left-multiplied); a point q of the body moves by
``dq = dt + dtheta x (q - t)``.

* A force f at point q on body b adds ``[f; (q - t_b) x f]``; with f fixed (weights, point loads)
  the change is ``[0; [f]x [q - t_b]x dtheta_b]``.
* A strand of tension T pulls each path point p_k with ``T (u_k - u_{k-1})`` (solve.lp.paths;
  a straight strand is a path of two points); ``du_k = (I - u_k u_k^T) / L_k (dp_{k+1} - dp_k)``.
  A fixed-direction link turns with its body: ``du = dtheta x u``.
* A known reaction acts at the joint centre c (midpoint of the endplate landmarks): on the
  superior body ``[K_f; K_m + (c - t_s) x K_f]``, the opposite on the inferior one.  Its carried
  upright part turns with the inferior body; the structural part dR (MJJ1) is differentiated level
  by level: a level's forces depend on its two bodies only, so the bodies are split into two
  colours (no level joins two bodies of one colour) and one batched evaluation of the
  incremental analysis per colour, component and sign gives every level's derivative
  (24 analyses whatever the number of bodies, central differences; the analysis is affine in the
  displacement per increment up to the exact rigid map, so the truncation error is small).

Units: rows N and N mm; columns per mm of translation and per rad of rotation.
"""

from __future__ import annotations

import numpy as np

from geometry.rotations import matrix_to_rotvec, rotvec_to_matrix, skew
from solve.lp.assemble import Layout, strand_geometry
from solve.structural.incremental import joint_reaction_totals
from solve.structural.level import SpineModel

FD_STEP = 1e-5          # structural central differences: mm, and rad on a 1 mm arm


def point_maps(arms: np.ndarray) -> np.ndarray:
    """(..., 3, 6) ``dq = [I, -[arm]x] xi``: motion of points at ``arms`` (mm) from their body's node."""
    out = np.zeros(arms.shape[:-1] + (3, 6))
    out[..., :, :3] = np.eye(3)
    out[..., :, 3:] = -skew(arms)
    return out


def _add(jac: np.ndarray, rows: np.ndarray, cols: np.ndarray, blocks: np.ndarray, keep: np.ndarray | None = None
         ) -> None:
    """Add (n, 6, 6) ``blocks`` to ``jac`` (B, 6, B, 6) at body pairs (rows, cols) where ``keep`` (all if
    None; repeated pairs summed: one bincount, several times faster than ``np.add.at`` on four indices)."""
    n_b = jac.shape[0]
    if keep is not None:
        rows, cols, blocks = rows[keep], cols[keep], blocks[keep]
    if len(rows) and min(rows.min(), cols.min()) < 0:
        raise ValueError(f"body indices: expected >= 0 where kept, found {min(rows.min(), cols.min())}")
    pair = (rows * n_b + cols)[:, None] * 36 + np.arange(36)
    flat = np.bincount(pair.ravel(), weights=blocks.reshape(-1), minlength=n_b * n_b * 36)
    jac += flat.reshape(n_b, n_b, 6, 6).transpose(0, 2, 1, 3)


def _wrench_of_force(arms: np.ndarray) -> np.ndarray:
    """(..., 6, 3) ``[I; [arm]x]``: wrench about the node of a force at ``arms``."""
    out = np.zeros(arms.shape[:-1] + (6, 3))
    out[..., :3, :] = np.eye(3)
    out[..., 3:, :] = skew(arms)
    return out


def _turn_block(force: np.ndarray, arms: np.ndarray) -> np.ndarray:
    """(..., 6, 6) change of ``[f; arm x f]`` when the point turns with its body (f fixed)."""
    out = np.zeros(force.shape[:-1] + (6, 6))
    out[..., 3:, 3:] = skew(force) @ skew(arms)
    return out


def strand_jacobian(layout: Layout, geometry, forces: np.ndarray) -> np.ndarray:
    """(B, 6, B, 6) derivative of the strands' wrench ``A F`` on every body (at fixed F).

    Parameters
    ----------
    layout : the LP layout; geometry : solve.lp Geometry of the posture; forces : (S,) N
    """
    points, pulls = strand_geometry(layout, geometry)                       # (S, P, 3)
    body = getattr(layout, "path_body", layout.strand_body)
    valid = (body >= 0) & np.isfinite(points).all(axis=-1)
    arms = np.nan_to_num(points - geometry.body_position[np.maximum(body, 0)])
    n_b = geometry.body_position.shape[0]
    jac = np.zeros((n_b, 6, n_b, 6))
    _add_segments(jac, body, points, arms, valid[:, 1:] & valid[:, :-1], forces)
    s, k = np.nonzero(valid)                          # every path point: its pull turns with its body
    own = _turn_block(forces[s, None] * pulls[s, k], arms[s, k])
    link = (valid.sum(axis=1) == 1)[s]                # fixed direction in its body: du = dtheta x u
    tw = forces[s[link], None, None] * _wrench_of_force(arms[s[link], k[link]])
    own[link, :, 3:] -= tw @ skew(pulls[s[link], k[link]])
    _add(jac, body[s, k], body[s, k], own)
    return jac


def _add_segments(jac, body, points, arms, present, forces) -> None:
    """The segments' part of :func:`strand_jacobian`: a segment k -> k+1 of tension T pulls its ends
    with ``+-T u``, ``du = Q (dp_{k+1} - dp_k)``, ``Q = (I - u u') / L``; so it adds ``-+T W_a Q M_b``
    to the blocks of its end points' bodies a, b (W: wrench of a force at a point, M: the point's motion;
    minus where a = b)."""
    s, k = np.nonzero(present)
    segment = points[s, k + 1] - points[s, k]
    length = np.linalg.norm(segment, axis=-1)
    unit = segment / length[:, None]
    q = (np.eye(3) - unit[:, :, None] * unit[:, None, :]) * (forces[s] / length)[:, None, None]
    ends = (k, k + 1)
    for i, a in enumerate(ends):
        wq = _wrench_of_force(arms[s, a]) @ q
        for j, b in enumerate(ends):
            sign = -1.0 if i == j else 1.0
            _add(jac, body[s, a], body[s, b], sign * (wq @ point_maps(arms[s, b])))


def load_jacobian(geometry, loads) -> np.ndarray:
    """(B, 6, B, 6) derivative of the loads' wrench: forces fixed in the world at points of their bodies."""
    n_b = geometry.body_position.shape[0]
    jac = np.zeros((n_b, 6, n_b, 6))
    arms = loads.point - geometry.body_position[loads.body]
    _add(jac, loads.body, loads.body, _turn_block(loads.force, arms))
    return jac


def joint_centre_maps(layout: Layout, geometry) -> tuple[np.ndarray, np.ndarray]:
    """Bodies (J, 2) and (J, 2, 3, 6) maps of the joint centre's motion (half of each point's)."""
    lm = layout.joint_landmarks
    have = (lm >= 0).all(axis=1) & ~layout.joint_is_head
    sup, inf = layout.joint_superior, layout.joint_inferior
    owner = np.where(have[:, None], layout.landmark_body[np.maximum(lm, 0)], np.stack([sup, inf], axis=1))
    points = np.where(have[:, None, None], geometry.landmark_position[np.maximum(lm, 0)],
                      geometry.body_position[owner])
    maps = 0.5 * point_maps(points - geometry.body_position[owner])
    maps[layout.joint_is_head] = 0.0
    maps[layout.joint_is_head, 0] = 2 * point_maps(np.zeros(3))             # the head node itself
    return owner, maps


def reaction_jacobian(layout: Layout, geometry, known: np.ndarray, centres: np.ndarray,
                      known_jacobian: np.ndarray) -> np.ndarray:
    """(B, 6, B, 6) derivative of the known reactions' wrench on their two bodies.

    known : (J, 6) world, at ``centres`` (J, 3) (NaN = free, counted as 0);
    known_jacobian : (J, 6, B, 6) derivative of ``known`` itself
    """
    known = np.nan_to_num(known)
    n_b = geometry.body_position.shape[0]
    jac = np.zeros((n_b, 6, n_b, 6))
    owner, maps = joint_centre_maps(layout, geometry)
    for side, body in ((1.0, layout.joint_superior), (-1.0, layout.joint_inferior)):
        arms = centres - geometry.body_position[body]
        move = np.zeros((len(body), 6, 6))                                # (dc - dt_body) x K_f
        for k in range(2):
            block = np.zeros_like(move)
            block[:, 3:] = -skew(known[:, :3]) @ maps[:, k]
            _add(jac, body, owner[:, k], side * block)
        move[:, 3:, :3] = skew(known[:, :3])
        _add(jac, body, body, side * move)
        carry = np.zeros((len(body), 6, 6))
        carry[:, :3, :3] = np.eye(3)
        carry[:, 3:, 3:] = np.eye(3)
        carry[:, 3:, :3] = skew(arms)
        jac[body] += side * np.einsum("jab,jbcd->jacd", carry, known_jacobian)
    return jac


def body_colours(superior: np.ndarray, inferior: np.ndarray, n_bodies: int) -> np.ndarray:
    """(n_bodies,) colour of each body such that no level joins two bodies of one colour (greedy)."""
    colour = np.full(n_bodies, -1)
    neighbours = [set() for _ in range(n_bodies)]
    for s, i in zip(superior, inferior):    # once per model: the level graph (~20 bodies)
        neighbours[s].add(int(i))
        neighbours[i].add(int(s))
    for body in range(n_bodies):
        used = {colour[n] for n in neighbours[body]}
        colour[body] = min(c for c in range(n_bodies) if c not in used)
    return colour


def perturbed_poses(positions: np.ndarray, rotations: np.ndarray, bodies_mask: np.ndarray, step: float):
    """(6, 2, ...) copies of poses (..., B, ...) with the masked bodies moved by +-step along each tangent axis."""
    p = np.broadcast_to(positions, (6, 2) + positions.shape).copy()
    r = np.broadcast_to(rotations, (6, 2) + rotations.shape).copy()
    for axis in range(3):
        for k, sign in enumerate((1.0, -1.0)):
            p[axis, k, ..., bodies_mask, axis] += sign * step
            turn = rotvec_to_matrix(sign * step * np.eye(3)[axis])
            r[3 + axis, k, ..., bodies_mask, :, :] = turn @ rotations[..., bodies_mask, :, :]
    return p, r


def structural_jacobian(model: SpineModel, positions: np.ndarray, rotations: np.ndarray, step_index: int,
                        bar_active: np.ndarray, fd_step: float = FD_STEP) -> np.ndarray:
    """(L, 6, Bc, 6) derivative of the levels' total reaction change by the poses of one step.

    positions : (S, Bc, 3), rotations : (S, Bc, 3, 3), the movement in the structure's body order;
    step_index : the step whose poses are varied (1..S-1); bar_active : (S-1, L, B) the bars held
    on (the derivative of the tension-only rule's smooth piece)
    """
    colours = body_colours(model.superior, model.inferior, model.n_bodies)
    free = ~np.asarray(model.fixed, bool)
    n_l = len(model.superior)
    out = np.zeros((n_l, 6, model.n_bodies, 6))
    levels = np.arange(n_l)
    batch_p, batch_r = [], []
    for c in range(colours.max() + 1):
        mask = (colours == c) & free
        p, r = perturbed_poses(positions[step_index], rotations[step_index], mask, fd_step)
        seq_p = np.broadcast_to(positions, (6, 2) + positions.shape).copy()
        seq_r = np.broadcast_to(rotations, (6, 2) + rotations.shape).copy()
        seq_p[:, :, step_index], seq_r[:, :, step_index] = p, r
        batch_p.append(seq_p)
        batch_r.append(seq_r)
    totals = joint_reaction_totals(model, np.stack(batch_p), np.stack(batch_r), bar_active)   # (C, 6, 2, L, 6)
    for c in range(colours.max() + 1):
        mask = (colours == c) & free
        derivative = (totals[c, :, 0] - totals[c, :, 1]) / (2 * fd_step)           # (6, L, 6)
        for ends in (model.superior, model.inferior):
            hit = mask[ends]
            out[levels[hit], :, ends[hit], :] = np.moveaxis(derivative[:, hit], 0, -1)
    return out


def carried_jacobian(layout: Layout, carried: np.ndarray, n_bodies: int) -> np.ndarray:
    """(J, 6, B, 6) derivative of the upright reactions carried with the inferior body: ``dtheta_i x K``."""
    out = np.zeros((len(carried), 6, n_bodies, 6))
    j = np.arange(len(carried))
    out[j, :3, layout.joint_inferior, 3:] = -skew(carried[:, :3])
    out[j, 3:, layout.joint_inferior, 3:] = -skew(carried[:, 3:])
    return out


def level_change_jacobian(model, eq, layout: Layout, structure_jacobian: np.ndarray, final: bool) -> np.ndarray:
    """(J, 6, B, 6) derivative of the structural part of the known reactions (moved to the LP's centres).

    ``K = [dR_f; dR_m + (p - c) x dR_f]`` with p the structure's joint point (on the superior body)
    and c the LP's joint centre; ``structure_jacobian`` (L, 6, Bc, 6) is dR's derivative by one step's
    poses; ``final``: that step is the final one (p and c move with it).
    """
    n_b = len(model.body_names)
    chain = model.chain_index
    out = np.zeros((layout.joint_names.__len__(), 6, n_b, 6))
    j = model.joint_of_level
    total = eq.structural.joint_reaction_total
    point = eq.structural.joint_point[-1]
    shift = np.zeros((len(j), 6, 6))
    shift[:, :3, :3] = shift[:, 3:, 3:] = np.eye(3)
    shift[:, 3:, :3] = skew(point - eq.centres[j])
    out[j[:, None], :, chain[None, :], :] = np.einsum("lab,lbcd->lcad", shift, structure_jacobian)
    if final:
        sup = chain[model.structure.superior]
        grip = -skew(total[:, :3])                                          # -[dR_f]x (dp - dc)
        own = point_maps(point - eq.geometry.body_position[sup])
        np.add.at(out, (j, slice(3, 6), sup), grip @ own)
        owner, maps = joint_centre_maps(layout, eq.geometry)
        for k in range(2):
            np.add.at(out, (j, slice(3, 6), owner[j, k]), -grip @ maps[j, k])
    return out


def rows_jacobian(problem, eq, forces: np.ndarray) -> np.ndarray:
    """(M, 6, B, 6) derivative of every movable body's missing wrench by the final poses of all bodies,
    and (list over intermediate steps k = 1..n-1) by the poses of step k."""
    model = problem.model
    layout = model.lp.layout
    n_b = len(model.body_names)
    chain = model.chain_index
    carried = np.nan_to_num(eq.known) - _level_change(model, eq, len(layout.joint_names))
    struct_p, struct_r = eq.positions[:, chain], eq.rotations[:, chain]
    n = len(eq.positions) - 1
    active = eq.structural.bar_active
    finals = structural_jacobian(model.structure, struct_p, struct_r, n, active)
    known_jac = (carried_jacobian(layout, carried, n_b) * ~layout.joint_is_head[:, None, None, None]
                 + level_change_jacobian(model, eq, layout, finals, final=True))
    wrench = (strand_jacobian(layout, eq.geometry, forces) + load_jacobian(eq.geometry, eq.loads)
              + reaction_jacobian(layout, eq.geometry, eq.known, eq.centres, known_jac))
    movable = np.asarray(layout.movable)
    steps = []
    for k in range(1, n):
        structural_k = structural_jacobian(model.structure, struct_p, struct_r, k, active)
        jac_k = level_change_jacobian(model, eq, layout, structural_k, final=False)
        steps.append(-reaction_jacobian(layout, eq.geometry, np.zeros_like(eq.known), eq.centres, jac_k)[movable])
    return -wrench[movable], steps


def _level_change(model, eq, n_joints: int) -> np.ndarray:
    """(J, 6) the structural part of the known reactions, at the LP's joint centres."""
    out = np.zeros((n_joints, 6))
    j = model.joint_of_level
    total = eq.structural.joint_reaction_total
    out[j, :3] = total[:, :3]
    out[j, 3:] = total[:, 3:] + np.cross(eq.structural.joint_point[-1] - eq.centres[j], total[:, :3])
    return out


def fold_jacobian(problem, rows: np.ndarray | None, jac: np.ndarray, final_positions: np.ndarray) -> np.ndarray:
    """Riders' rows moved onto their carriers, as :meth:`ConsistencyProblem.fold`, differentiated.

    rows : (M, 6) missing wrench of every movable body (None: columns of a step other than the
    final one, which does not move the arms); jac : (M, 6, B, 6) -> (C, 6, B, 6)
    """
    out = jac[problem.row_of].copy()
    arms = problem.rider_arms(final_positions)
    rider = jac[problem.rider_rows]                                         # (H, 6, B, 6)
    moved = rider.copy()
    moved[:, 3:] += np.einsum("hab,hbcd->hacd", skew(arms), rider[:, :3])
    if rows is not None:
        force = rows[problem.rider_rows, :3]
        h = np.arange(len(arms))
        moved[h, 3:, problem.riders, :3] -= skew(force)                    # d arm = dt_rider - dt_carrier
        moved[h, 3:, problem.carriers, :3] += skew(force)
    np.add.at(out, problem.carrier_slots, moved)
    return out


def unknown_map(problem, final_positions: np.ndarray, rotation_arm_mm: float) -> np.ndarray:
    """(B, 6, C, 6) tangent of every body's final pose per unknown (mm; rotations on the arm)."""
    n_b = final_positions.shape[0]
    free = problem.free
    out = np.zeros((n_b, 6, len(free), 6))
    c = np.arange(len(free))
    out[free, :3, c, :3] = np.eye(3)
    out[free, 3:, c, 3:] = np.eye(3) / rotation_arm_mm
    slot = problem.carrier_slots
    out[problem.riders] = out[problem.carriers]
    arms = problem.rider_arms(final_positions)
    out[problem.riders, :3, slot, 3:] = -skew(arms) / rotation_arm_mm
    return out


def step_maps(problem, positions: np.ndarray, rotations: np.ndarray, rotation_arm_mm: float,
              step: float = 1e-4) -> np.ndarray:
    """(n-1, B, 6, C, 6) tangents of the intermediate steps' poses per unknown (central differences
    of the column interpolation alone, no chain evaluation); empty for one increment."""
    n_c = len(problem.free)
    if problem.n_steps == 1:
        return np.zeros((0, positions.shape[0], 6, n_c, 6))
    out = np.zeros((problem.n_steps - 1, positions.shape[0], 6, n_c * 6))
    for u in range(6 * n_c):                    # the interpolation only: ~1 ms each
        sides = []
        for sign in (1.0, -1.0):
            delta = np.zeros(6 * n_c)
            delta[u] = sign * step
            p, r = positions.copy(), rotations.copy()
            moved = delta.reshape(-1, 6)
            p[problem.free] += moved[:, :3]
            r[problem.free] = rotvec_to_matrix(moved[:, 3:] / rotation_arm_mm) @ rotations[problem.free]
            sides.append(problem.path(p, r))
        (pp, rp), (pm, rm) = sides
        out[:, :, :3, u] = (pp[1:-1] - pm[1:-1]) / (2 * step)
        turn = rp[1:-1] @ np.swapaxes(rm[1:-1], -1, -2)
        out[:, :, 3:, u] = matrix_to_rotvec(turn) / (2 * step)
    return out.reshape(problem.n_steps - 1, positions.shape[0], 6, n_c, 6)


def missing_jacobian(problem, positions: np.ndarray, rotations: np.ndarray, forces: np.ndarray,
                     rotation_arm_mm: float, bar_active: np.ndarray | None = None):
    """Missing wrench (E,) of :meth:`ConsistencyProblem.missing` and its derivative (E, 6 C) by the
    unknowns of :func:`solve.consistent.apply_step` (mm; rotations on ``rotation_arm_mm``), with the
    posture equations (:class:`solve.consistent.PostureEquations`) they came from; ``bar_active``
    holds the structure's bars on or off (default: the tension-only rule at these poses)."""
    eq = problem.equations(positions, rotations, bar_active)
    rows = eq.rest - eq.strands @ forces
    final_jac, step_jacs = rows_jacobian(problem, eq, forces)
    final = eq.positions[-1]
    jac = np.einsum("rabc,bcud->raud", fold_jacobian(problem, rows, final_jac, final),
                    unknown_map(problem, final, rotation_arm_mm))
    for k, maps in enumerate(step_maps(problem, positions, rotations, rotation_arm_mm) if step_jacs else ()):
        jac += np.einsum("rabc,bcud->raud", fold_jacobian(problem, None, step_jacs[k], final), maps)
    arms = problem.rider_arms(final)
    missing = problem.fold(rows[..., None], arms)[..., 0].reshape(-1)
    n = problem.n_unknowns
    return missing, jac.reshape(n, n), eq


def finite_difference_jacobian(problem, positions, rotations, forces, rotation_arm_mm: float, bar_active=None,
                               step: float = 1e-6):
    """The baseline: forward differences of the missing wrench, one chain evaluation per unknown
    (as :meth:`solve.consistent.ConsistencyProblem.jacobian`), same return values as
    :func:`missing_jacobian`."""
    from solve.consistent import apply_step

    eq = problem.equations(positions, rotations, bar_active)
    base = problem.missing(positions, rotations, forces, bar_active)
    columns = [problem.missing(*apply_step(positions, rotations, problem.free, step * unit), forces, bar_active)
               for unit in np.eye(problem.n_unknowns)]
    return base, (np.array(columns) - base).T / step, eq
