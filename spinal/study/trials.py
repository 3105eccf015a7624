"""One chunk of trials of a sensitivity study, and the linearised prediction beside it.

One trial (:func:`trial_chunk`, a chunk of trials at one sigma):

1. truth landmarks of every step, ``world = R b + X`` (MJJ3 lines 444-446);
2. noise: either on the 3-D landmarks, N(0, sigma^2 I) per point (the thesis's framing, ch. 10.4),
   or on the four film readings of each point (projected by ``stereo.dlt.project_pair``: eq. 5-4..5-6
   inverted, or the DLT matrices of a projective or biplanar set-up, noise added, then
   ``stereo.dlt.reconstruct_pair`` with its first-order covariance);
3. pose fits of all bodies of all steps of the chunk in one batched call (``geometry.pose``);
   the ground bodies (sacrum, pelvis) keep their bodies.csv poses (the stand is the world frame);
4. the complete model (``solve.sensitivity.StudyModel``): upright LP -> structural -> deformed LP
   with known reactions and slack (thesis Fig. 77, 10.5);
5. metrics against the truth's own chain run (:func:`geometry_metrics`, :func:`chain_metrics`): the
   error of each muscle group's total force and of the total muscle force (the main outcome), the
   slack, and the uncertainty-based closure test (:func:`closure_metrics`);
6. with ``spec.reconcile`` (``spinal study --reconcile``), the reconciliation of the final posture
   (:func:`reconciled_metrics`, :mod:`spinal.study.reconciled`) and the same force errors of its forces.

The two LPs each keep their own HiGHS object and every trial starts from a fixed basis
(upright: the truth's; deformed: a reference trial's per sigma, :func:`start_basis`), so that a
trial's result depends only on (seed, sigma, trial) and not on which trials a worker solved before.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.stats import norm

from geometry.nodes import body_model, fit_postures, world_points
from geometry.pose import pose_errors
from solve.chain import ChainResult, CompleteModel
from solve.sensitivity import StudyModel, applied_jacobian, equilibrant
from spinal.reconciliation import reconcile_posture
from spinal.study.reconciled import reconciliation_columns
from spinal.study.spec import StudySpec
from stereo.dlt import project_pair, reconstruct_pair
from stereo.frames import to_anatomical, to_stereo

REFERENCE_ENTROPY = 20_261_213     # root of the reference trial's seed (start basis of the deformed LP)
IDLE_SHARE = 0.05                  # a group under this share of the truth's total is judged against it
ACTIVE_SHARE = 1e-3                # a group over this share of the truth's total gets a % error
MODEL_TABLES = ("bodies", "landmarks", "muscles", "couplings", "elements", "discs")   # CompleteModel's order


# ----------------------------------------------------------------------------------------------
# Worker state: built once per process from the spec


@dataclass
class TrialContext:
    """Per-worker state: the model with warm solvers, the truth's results and index arrays."""

    spec: StudySpec
    model: StudyModel
    bodies: object                         # geometry.nodes.BodyModel
    truth_points: np.ndarray               # (S, L, 3) mm
    clean_readings: np.ndarray | None      # (S * L, 4) mm, stereo frame (readings noise only)
    truth: ChainResult
    movable: np.ndarray                    # (M,) body indices that are fitted
    ground: np.ndarray                     # (G,) body indices kept at bodies.csv
    applied_rows: np.ndarray               # rows of applied_total of the movable chain bodies
    group_names: tuple
    group_of_strand: np.ndarray            # (S,) group index
    truth_group_force_N: np.ndarray        # (G,)
    force_scale_N: float                   # largest equilibrant force on one body, truth, deformed
    moment_scale_Nmm: float                # largest equilibrant moment about a primary node
    total_force_scale_N: float             # sum over bodies of |equilibrant force|
    total_moment_scale_Nmm: float
    deformed_start: dict = field(default_factory=dict)    # sigma -> pinned basis of the deformed LP
    row_sd_per_mm: np.ndarray | None = None   # (6 M,) SD of each deformed-LP equation's known wrench per mm
    reconcile_model: CompleteModel | None = None   # the reconciliation's own model (its own HiGHS object)


_CONTEXTS: dict[str, TrialContext] = {}


def worker_context(spec: StudySpec) -> TrialContext:
    """The cached state of this process for ``spec`` (built on first use)."""
    if spec.key not in _CONTEXTS:
        _CONTEXTS.clear()
        _CONTEXTS[spec.key] = build_context(spec)
    return _CONTEXTS[spec.key]


def build_context(spec: StudySpec) -> TrialContext:
    """Build the model, run the truth once (its bases become every trial's start) and the scales."""
    t = spec.tables
    model = StudyModel(*(t[k] for k in MODEL_TABLES), spec.settings)
    bodies = body_model(t["bodies"], t["landmarks"])
    truth = model.run(spec.truth_positions, spec.truth_rotations, spec.flexion_fraction, tables=False)
    if truth.deformed.status != "optimal" or truth.upright.status != "optimal":
        raise ValueError(f"truth {spec.truth_label}: the complete model on exact geometry is not optimal "
                         f"(upright {truth.upright.status}, deformed {truth.deformed.status})")
    model.pin()
    truth_points = world_points(bodies, spec.truth_rotations, spec.truth_positions)
    clean = None
    if spec.noise_on == "readings":
        stereo_points = to_stereo(truth_points.reshape(-1, 3), spec.view, spec.origin_mm)
        clean = project_pair(stereo_points, spec.stereo)
    chain_names = [model.body_names[i] for i in model.chain_index]
    ground_chain = np.isin(chain_names, [b for b, g in zip(bodies.bodies, bodies.ground) if g])
    groups = tuple(sorted(set(model.lp.layout.strand_groups)))
    group_of = np.array([groups.index(g) for g in model.lp.layout.strand_groups])
    wrench = equilibrant(model, spec.truth_positions, spec.truth_rotations)
    f_norm, m_norm = np.linalg.norm(wrench[:, :3], axis=1), np.linalg.norm(wrench[:, 3:], axis=1)
    # a plain model for the reconciliation: the pinned bases of the slack LPs stay as they are
    reconciler = None if spec.reconcile is None else CompleteModel(*(t[k] for k in MODEL_TABLES), spec.settings)
    return TrialContext(spec, model, bodies, truth_points, clean, truth,
                        np.flatnonzero(~bodies.ground), np.flatnonzero(bodies.ground), np.flatnonzero(~ground_chain),
                        groups, group_of, np.bincount(group_of, truth.deformed.strand_force_N, len(groups)),
                        float(f_norm.max()), float(m_norm.max()), float(f_norm.sum()), float(m_norm.sum()),
                        reconcile_model=reconciler)


# ----------------------------------------------------------------------------------------------
# One chunk of trials


def measure(ctx: TrialContext, sigma_mm: float, seeds) -> tuple[np.ndarray, np.ndarray]:
    """Noisy landmarks (T, S, L, 3) mm and their covariances (T, S, L, 3, 3) mm^2 for T trials.

    Each trial draws from its own generator (``default_rng(seed_sequence)``), so its noise does
    not depend on the chunk it is in.
    """
    shape = ctx.truth_points.shape
    if ctx.spec.noise_on == "landmarks":
        noise = np.stack([np.random.default_rng(s).standard_normal(shape) for s in seeds])
        covariance = np.broadcast_to(np.eye(3) * sigma_mm ** 2, noise.shape + (3,))
        return ctx.truth_points + sigma_mm * noise, covariance
    clean = ctx.clean_readings
    noise = np.stack([np.random.default_rng(s).standard_normal(clean.shape) for s in seeds])
    readings = (clean + sigma_mm * noise).reshape(-1, clean.shape[1])
    points, covariance = reconstruct_pair(readings, ctx.spec.stereo, sigma_mm)   # eq. 5-4..5-6 or triangulation
    points, covariance = to_anatomical(points, covariance, ctx.spec.view, ctx.spec.origin_mm)
    n = len(seeds)
    return points.reshape((n,) + shape), covariance.reshape((n,) + shape + (3,))


def fit_trials(ctx: TrialContext, measured: np.ndarray, covariance: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses (T, S, B, 3) mm and (T, S, B, 3, 3) of every trial and step, one batched fit, and their
    covariances (T, S, B, 6, 6) (tangent, mm and rad).

    The ground bodies keep their true (bodies.csv) poses, with zero covariance.
    """
    n, steps = measured.shape[:2]
    flat = fit_postures(ctx.bodies, measured.reshape((-1,) + measured.shape[2:]),
                        covariance.reshape((-1,) + covariance.shape[2:]))
    positions = flat.translation.reshape(n, steps, -1, 3).copy()
    rotations = flat.rotation.reshape(n, steps, -1, 3, 3).copy()
    pose_covariance = flat.covariance.reshape(n, steps, -1, 6, 6).copy()
    g = ctx.ground
    positions[:, :, g] = ctx.spec.truth_positions[:, g]
    rotations[:, :, g] = ctx.spec.truth_rotations[:, g]
    pose_covariance[:, :, g] = 0.0
    return positions, rotations, pose_covariance


def geometry_metrics(ctx: TrialContext, measured, positions, rotations) -> dict[str, np.ndarray]:
    """Landmark and pose errors (T,) of each trial against the truth (all steps, movable bodies)."""
    landmark = np.linalg.norm(measured - ctx.truth_points, axis=-1).reshape(len(measured), -1)
    m = ctx.movable
    err = pose_errors(rotations[:, :, m], positions[:, :, m],
                      ctx.spec.truth_rotations[:, m], ctx.spec.truth_positions[:, m]).reshape(len(measured), -1, 6)
    move, turn = np.linalg.norm(err[..., :3], axis=-1), np.degrees(np.linalg.norm(err[..., 3:], axis=-1))
    rms = lambda a: np.sqrt(np.mean(a ** 2, axis=1))  # noqa: E731
    return {"landmark_rms_error_mm": rms(landmark), "landmark_max_error_mm": landmark.max(axis=1),
            "translation_rms_error_mm": rms(move), "translation_max_error_mm": move.max(axis=1),
            "rotation_rms_error_deg": rms(turn), "rotation_max_error_deg": turn.max(axis=1)}


def chain_metrics(ctx: TrialContext, result: ChainResult) -> dict:
    """Force, slack and feasibility metrics of one trial's chain run against the truth's."""
    # applied forces of the structural analysis (MJJ1 lines 561-569), final posture, against the truth's
    applied = result.structural.applied_total[ctx.applied_rows] - ctx.truth.structural.applied_total[ctx.applied_rows]
    force_error, moment_error = np.linalg.norm(applied[:, :3], axis=1), np.linalg.norm(applied[:, 3:], axis=1)
    row = {"applied_force_rms_error_N": float(np.sqrt(np.mean(force_error ** 2))),
           "applied_force_max_error_N": float(force_error.max()),
           "applied_moment_rms_error_Nmm": float(np.sqrt(np.mean(moment_error ** 2))),
           "applied_moment_max_error_Nmm": float(moment_error.max())}
    deformed = result.deformed
    optimal = deformed.status == "optimal" and result.upright.status == "optimal"
    # thesis 10.5: the slack of each equation is the wrench the model is missing to close that body
    slack = np.abs(deformed.slack.reshape(-1, 6)) if optimal else np.full((1, 6), np.nan)
    largest_f, largest_m = float(slack[:, :3].max()), float(slack[:, 3:].max())
    total_f = float(np.linalg.norm(slack[:, :3], axis=1).sum())
    total_m = float(np.linalg.norm(slack[:, 3:], axis=1).sum())
    tol = ctx.spec.tolerance
    closes = largest_f <= tol * ctx.force_scale_N and largest_m <= tol * ctx.moment_scale_Nmm
    row |= {"feasible": bool(optimal and closes),
            "upright_status": result.upright.status, "deformed_status": deformed.status,
            "largest_slack_force_N": largest_f, "largest_slack_moment_Nmm": largest_m,
            "total_slack_force_N": total_f, "total_slack_moment_Nmm": total_m,
            "largest_slack_force_pct": 100 * largest_f / ctx.force_scale_N,
            "largest_slack_moment_pct": 100 * largest_m / ctx.moment_scale_Nmm,
            "total_slack_force_pct": 100 * total_f / ctx.total_force_scale_N,
            "total_slack_moment_pct": 100 * total_m / ctx.total_moment_scale_Nmm,
            "objective_upright": float(result.upright.objective), "objective_deformed": float(deformed.objective)}
    weight = ctx.spec.body_weight_N
    row |= {"largest_slack_force_BW": largest_f / weight, "total_slack_force_BW": total_f / weight}
    return row | force_error_metrics(ctx, deformed.strand_force_N if optimal else None)


def force_error_metrics(ctx: TrialContext, strand_force_N: np.ndarray | None) -> dict:
    """The main outcome of a trial: each group's total force and the total against the truth's.

    ``force_error_<group>_N`` and ``_pct`` (of the truth's group force; NaN for a group carrying
    less than 0.1 % of the truth's total),
    ``force_error_total_N`` / ``_pct``, and ``group_error_max_rel``: the largest |error| over the
    groups divided by max(truth group force, 5 % of the truth's total), so that a group the truth
    leaves (nearly) idle is judged against a twentieth of the total and not against nothing. The
    group forces are "within 10 %" of the truth when this is <= 0.10.
    """
    n_groups = len(ctx.group_names)
    groups = (np.bincount(ctx.group_of_strand, strand_force_N, n_groups) if strand_force_N is not None
              else np.full(n_groups, np.nan))
    truth = ctx.truth_group_force_N
    total_truth = float(truth.sum())
    error = groups - truth
    row = {}
    for name, value, dev, t in zip(ctx.group_names, groups, error, truth):
        row[f"force_{name}_N"] = float(value)
        row[f"force_error_{name}_N"] = float(dev)
        row[f"force_error_{name}_pct"] = float(100 * dev / t) if t > ACTIVE_SHARE * total_truth else float("nan")
    total = float(groups.sum())
    row |= {"force_total_N": total, "force_error_total_N": total - total_truth,
            "force_error_total_pct": 100 * (total - total_truth) / total_truth,
            "group_error_max_rel": float(np.max(np.abs(error) / np.maximum(truth, IDLE_SHARE * total_truth)))}
    return row


def box_half_width(level: float, n_rows: int) -> float:
    """Half-width in SDs of a box holding a zero-mean Gaussian vector with probability >= ``level``.

    Sidak: each of the n rows at coverage level^(1/n); by Sidak's inequality the joint coverage of
    the box is at least ``level`` for any correlation between the rows.
    """
    return float(norm.ppf(0.5 + 0.5 * level ** (1.0 / n_rows)))


def closure_bounds(ctx: TrialContext, sigma_mm: float) -> np.ndarray:
    """(6 M,) the largest slack each deformed-LP equation may take and still close at this sigma.

    z SDs of the equation's known wrench (structural applied-force covariance, :func:`row_sd_per_mm`,
    times sigma), with z the box half-width at ``spec.closure_level``; never below the fixed
    tolerance (so that the exact truth closes at sigma -> 0 and rows without structural
    uncertainty, the head's, keep the old test).
    """
    sd = equation_sd_per_mm(ctx)
    floor = ctx.spec.tolerance * np.tile([ctx.force_scale_N] * 3 + [ctx.moment_scale_Nmm] * 3, len(sd) // 6)
    return np.maximum(closure_half_width(ctx) * sigma_mm * sd, floor)


def equation_sd_per_mm(ctx: TrialContext) -> np.ndarray:
    """:func:`row_sd_per_mm`, computed once per worker."""
    if ctx.row_sd_per_mm is None:
        ctx.row_sd_per_mm = row_sd_per_mm(ctx)
    return ctx.row_sd_per_mm


def closure_half_width(ctx: TrialContext) -> float:
    """Half-width (SDs) of the closure box over the equations with a structural uncertainty."""
    return box_half_width(ctx.spec.closure_level, int(np.count_nonzero(equation_sd_per_mm(ctx))))


def closure_metrics(ctx: TrialContext, sigma_mm: float, positions, rotations, result: ChainResult) -> dict:
    """Uncertainty-based closure of one trial (whitened box of the known reactions).

    The deformed LP's known reactions carry the error of the structural analysis, whose covariance
    is the linearised one propagated from the landmark covariance through the pose fits. A trial
    *closes* when some muscle forces (F >= 0, the couplings) balance every body with the known
    wrench of each equation moved by at most :func:`closure_bounds`: the deformed LP with its
    slack columns bounded by them is feasible. ``whitened_slack_max`` is the largest |slack| /
    bound of the ordinary (weighted-slack) solution; at or below 1 the trial closes without the
    bounded solve.
    """
    bounds = closure_bounds(ctx, sigma_mm)
    deformed = result.deformed
    if deformed.status != "optimal" or result.upright.status != "optimal":
        return {"closes_95": False, "whitened_slack_max": float("nan")}
    ratio = float(np.max(np.abs(deformed.slack) / bounds))
    if ratio <= 1.0:
        return {"closes_95": True, "whitened_slack_max": ratio}
    model, s = ctx.model, ctx.model.settings
    geometry = model.geometry(positions[-1], rotations[-1])
    loads = model.lp.loads(geometry, s.dead_load_N, s.appliances)
    lp, _, _ = model.lp.program(geometry, model.options(ctx.spec.flexion_fraction, slack=True), loads,
                                result.known_reactions)                # head/T1 stays free (NaN)
    m = len(bounds)
    lp.col_upper[-2 * m:-m] = bounds
    lp.col_upper[-m:] = bounds
    # the deformed LP's own solver: it restarts from its pinned basis, so the outcome does not depend
    # on the trials solved before
    return {"closes_95": model.deformed_solver.solve(lp).status == "optimal", "whitened_slack_max": ratio}


def reference_seed(sigma_mm: float) -> np.random.SeedSequence:
    """Seed of the reference trial of a sigma: a function of sigma only (its float64 bits)."""
    bits = int.from_bytes(np.float64(sigma_mm).tobytes(), "little")
    return np.random.SeedSequence(REFERENCE_ENTROPY, spawn_key=(bits,))


def start_basis(ctx: TrialContext, sigma_mm: float) -> None:
    """Start the deformed LP of every trial at this sigma from the optimal basis of one reference trial.

    The truth's basis has (for a self-consistent truth) no slack column in it, and a noisy trial
    needs a slack on nearly every equation: starting from a noisy reference saves about a third of
    the deformed LP's dual-simplex iterations (bench_study). The reference depends on (spec, sigma)
    only, so results stay independent of how trials are spread over workers. The upright LP keeps
    the truth's basis (a noisy one does not help it).
    """
    solver = ctx.model.deformed_solver
    if sigma_mm not in ctx.deformed_start:
        solver.pinned = ctx.deformed_start.setdefault("truth", solver.pinned)
        measured, covariance = measure(ctx, sigma_mm, [reference_seed(sigma_mm)])
        positions, rotations, _ = fit_trials(ctx, measured, covariance)
        result = ctx.model.run(positions[0], rotations[0], ctx.spec.flexion_fraction, tables=False)
        if result.deformed.status == "optimal":
            solver.pin()
        ctx.deformed_start[sigma_mm] = solver.pinned
    solver.pinned = ctx.deformed_start[sigma_mm]


def trial_chunk(spec: StudySpec, sigma_mm: float, trials, seeds) -> list[dict]:
    """Rows (one per trial) of a chunk at one sigma; the function ``spinal.study_exec`` runs."""
    ctx = worker_context(spec)
    start_basis(ctx, sigma_mm)
    trials, seeds = list(trials), list(seeds)
    measured, covariance = measure(ctx, sigma_mm, seeds)
    positions, rotations, pose_covariance = fit_trials(ctx, measured, covariance)
    geometry = geometry_metrics(ctx, measured, positions, rotations)
    rows = []
    for t, trial in enumerate(trials):
        result = ctx.model.run(positions[t], rotations[t], spec.flexion_fraction, tables=False)
        row = {"sigma_mm": float(sigma_mm), "trial": int(trial)}
        chain = chain_metrics(ctx, result)
        row["feasible"] = chain.pop("feasible")
        row |= closure_metrics(ctx, sigma_mm, positions[t], rotations[t], result)
        row |= {k: float(v[t]) for k, v in geometry.items()} | chain
        if spec.reconcile is not None:
            row |= reconciled_metrics(ctx, positions[t], rotations[t], measured[t], covariance[t],
                                      pose_covariance[t, 0], se_seed=trial_se_seed(spec.reconcile, seeds[t]))
        rows.append(row)
    return rows


def trial_se_seed(options, seed: np.random.SeedSequence) -> int:
    """The seed of one trial's SE draws: a function of the trial's own seed and ``[reconcile] se_seed``,
    so that the draws' errors are independent from trial to trial (and of the trial's noise)."""
    return int(np.random.SeedSequence([options.se_seed, *seed.generate_state(4)]).generate_state(1, np.uint64)[0])


def reconciled_metrics(ctx: TrialContext, positions, rotations, measured, covariance, upright_covariance,
                       se_seed: int = 0) -> dict:
    """The reconciled columns of one trial (:mod:`spinal.study.reconciled`).

    positions : (S, B, 3) mm, rotations : (S, B, 3, 3): the trial's fitted poses (step 0 held, the
    last step the start); measured : (S, L, 3) mm and covariance : (S, L, 3, 3) mm^2: its noisy
    landmarks, of which the final posture's are reconciled; upright_covariance : (B, 6, 6) the
    fitted upright poses' (their share enters the metric, solve.reconcile_metric); se_seed : the seed
    of its SE draws (:func:`trial_se_seed`; with ``se_samples`` > 0). The reconciliation is
    :func:`spinal.reconciliation.reconcile_posture` (``solve.reconcile.reconcile``) on the worker's
    own model (``reconcile`` restarts its solver cold), with one BLAS thread: the outcome of a
    reconciliation near its convergence test can change with the rounding of a multi-threaded BLAS
    (converged or stalled on the same trial), so one thread makes it a function of the trial only,
    whatever the process (``spinal`` asks for one thread per process, but a Dask worker or a test
    runner may have loaded numpy first) and the number of workers.
    """
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1, user_api="blas"):
        rec = reconcile_posture(ctx.reconcile_model, positions, rotations, measured[-1], covariance[-1],
                                replace(ctx.spec.reconcile, se_seed=se_seed), upright_covariance=upright_covariance)
    forces = force_error_metrics(ctx, rec.strand_force_N if rec.converged else None)
    return reconciliation_columns(rec, forces, ctx.group_names, sampled=ctx.spec.reconcile.se_samples > 0)


def sampled_trial(spec: StudySpec, sigma_mm: float, seed: np.random.SeedSequence):
    """Measured landmarks (S, L, 3), poses and the chain result of one trial (for the recording)."""
    ctx = worker_context(spec)
    start_basis(ctx, sigma_mm)
    measured, covariance = measure(ctx, sigma_mm, [seed])
    positions, rotations, _ = fit_trials(ctx, measured, covariance)
    return measured[0], positions[0], rotations[0], ctx.model.run(positions[0], rotations[0],
                                                                  spec.flexion_fraction, tables=False)


# ----------------------------------------------------------------------------------------------
# Linearised prediction of the applied-force error (first-order propagation of the pose covariance)


def unit_pose_covariance(ctx: TrialContext) -> np.ndarray:
    """(S, B, 6, 6) covariance of the fitted poses at sigma = 1 mm (mm, rad; geometry.pose tangent space).

    Landmarks: sigma^2 I per point; readings: the first-order covariance of ``stereo.reconstruct``.
    Both scale with sigma^2, so the prediction at any sigma is this one times sigma^2.
    """
    points = ctx.truth_points
    if ctx.spec.noise_on == "landmarks":
        covariance = np.broadcast_to(np.eye(3), points.shape + (3,))
    else:
        _, stereo_cov = reconstruct_pair(ctx.clean_readings, ctx.spec.stereo, 1.0)
        _, covariance = to_anatomical(points.reshape(-1, 3), stereo_cov, ctx.spec.view, ctx.spec.origin_mm)
        covariance = covariance.reshape(points.shape + (3,))
    return fit_postures(ctx.bodies, points, covariance).covariance


def applied_covariance(ctx: TrialContext) -> np.ndarray:
    """(A*6, A*6) covariance of the structural analysis' applied wrenches of the movable chain bodies
    at sigma = 1 mm, ``J C J^T`` (C block diagonal: the poses of different bodies and steps are
    fitted independently); N^2, N^2 mm, N^2 mm^2."""
    spec = ctx.spec
    cov = unit_pose_covariance(ctx)[:, ctx.movable].reshape(-1, 6, 6)
    jac = applied_jacobian(ctx.model.structural, spec.truth_positions, spec.truth_rotations, ctx.movable,
                           ctx.applied_rows).reshape(-1, len(cov), 6)        # (A*6, S*M, 6)
    return np.einsum("aqi,qij,bqj->ab", jac, cov, jac)


def row_sd_per_mm(ctx: TrialContext) -> np.ndarray:
    """(6 M,) SD per mm of sigma of the known wrench in each equation of the deformed LP.

    A body's known reactions change with the structural analysis exactly as its applied wrench
    does (same forces, moments about the same primary node), so the SD of an equation is that of
    its body's applied-wrench component; rows of bodies outside the structural chain (the head,
    whose reaction stays unknown) get 0.
    """
    model = ctx.model
    diag = np.sqrt(np.clip(np.diag(applied_covariance(ctx)), 0.0, None)).reshape(-1, 6)
    bodies = model.chain_index[ctx.applied_rows]
    sd = np.zeros(model.lp.layout.n_equilibrium_rows)
    rows = model.lp.layout.body_row[bodies]
    keep = rows >= 0
    sd[(rows[keep][:, None] + np.arange(6)).ravel()] = diag[keep].ravel()
    return sd


def linearised_prediction(spec: StudySpec) -> dict:
    """Predicted RMS applied-force and -moment errors per unit sigma (N / mm, N mm / mm).

    The RMS over bodies of |dF| is sqrt(mean_k trace C_F,k) of :func:`applied_covariance`, the
    quantity ``applied_force_rms_error_N`` estimates by Monte Carlo.
    """
    diag = np.diag(applied_covariance(worker_context(spec))).reshape(-1, 6)
    return {"applied_force_rms_per_mm": float(np.sqrt(diag[:, :3].sum(axis=1).mean())),
            "applied_moment_rms_per_mm": float(np.sqrt(diag[:, 3:].sum(axis=1).mean()))}
