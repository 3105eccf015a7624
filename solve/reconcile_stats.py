"""Statistics of a reconciliation: global test, measurement test, posterior covariance.

Linearised at the solution with the active set of the forces fixed (the strands the deformed LP
uses, the coupling rows that hold as equalities): unknowns z = (dx, dF_active), constraints
``K z = 0`` with ``K = [[J, -A_active], [0, C_active]]``, measurements ``y = G dx + e``, e ~ N(0, S)
(S: the reconciliation's metric covariance, with the upright's share where given, solve.reconcile_metric).
With Z a basis of the null space of K (Narasimhan & Jordache 2000, ch. 3):

* posterior covariance of z: ``Z (Z' G' S^-1 G Z)^+ Z'`` (directions the films do not see count as
  not identified and are reported, not given a variance);
* global test: chi2 = r' S^-1 r against chi-square with ``dof = 3 N - rank(G Z)``: the
  measurement components minus the independent posture directions left once the equilibrium
  binds them (the rigid-body redundancy of the landmarks plus the constraints that bind the
  poses).  With F >= 0 an active set other than the true one changes the count, so the nominal
  distribution is a mixture; Monte Carlo measures it (docs/reconcile.md);
* measurement test: each adjustment divided by its own SD, from ``S - G Cov(dx) G'``
  (Crowe 1996); components beyond the threshold name suspect landmarks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg
from scipy.stats import chi2 as chi2_distribution

from solve.consistent import ROW_SCALE
from solve.reconcile_sampling import MIN_SAMPLES

ACTIVE_FORCE_N = 1e-7


@dataclass(frozen=True)
class Statistics:
    """Global and measurement tests and posterior covariances of one reconciliation.

    chi2, dof, p_value : global test; dof_reason : how dof was counted
    adjustment_sd_mm : (N, 3) SD of each adjustment component; normalised : (N, 3) adjustment / SD
    suspects : (K,) indices into the reconciliation's landmarks with a component beyond ``threshold_sd``
    pose_covariance : (C, 6, 6) of each free body's final pose (mm^2; rotation rad^2, world tangent)
    group_names : (G,) muscle groups; group_force_N, group_se_N : (G,) total force and its SD (N)
    unidentified : posture/force directions the landmarks do not determine (0 when all are)
    group_se_sampled_N : (G,) SD of the group forces over perturbed-data reconciliations
        (:mod:`solve.reconcile_sampling`), None when not sampled; se_draws, se_converged : its draws
    group_sampled_mean_N : (G,) mean of the group forces over those reconciliations (None when not sampled)
    group_sampled_active : (G,) fraction of those reconciliations in which the group carries force
        (total above ``ACTIVE_FORCE_N``); None when not sampled. A fraction well inside (0, 1) marks a
        group at the F >= 0 bound, whose force the landmarks cannot tell from zero (docs/reconcile.md)
    se_draw_scale : the draws' multiple of the measurements' SD (the sampled SEs are their SD over it)
    """

    chi2: float
    dof: int
    p_value: float
    dof_reason: str
    adjustment_sd_mm: np.ndarray
    normalised: np.ndarray
    suspects: np.ndarray
    threshold_sd: float
    pose_covariance: np.ndarray
    group_names: tuple[str, ...]
    group_force_N: np.ndarray
    group_se_N: np.ndarray
    unidentified: int
    group_se_sampled_N: np.ndarray | None = None
    se_draws: int = 0
    se_converged: int = 0
    group_sampled_mean_N: np.ndarray | None = None
    group_sampled_active: np.ndarray | None = None
    se_draw_scale: float = 1.0

    @property
    def sampled(self) -> bool:
        """Whether the sampled SEs exist (at least two draws converged)."""
        return self.group_se_sampled_N is not None and self.se_converged >= MIN_SAMPLES

    @property
    def group_se_best_N(self) -> np.ndarray:
        """(G,) the sampled SEs where there are (calibrated, docs/reconcile.md), else the linearised."""
        return self.group_se_sampled_N if self.sampled else self.group_se_N

    @property
    def group_bias_estimate_N(self) -> np.ndarray | None:
        """(G,) the estimate's bias, extrapolated from the draws: about the truth they carry 1 + s^2 times
        the measurements' variance (s = ``se_draw_scale``), so for a bias in proportion to sigma it is
        (mean of the draws - estimate) / (sqrt(1 + s^2) - 1)
        (simulation-extrapolation, Cook & Stefanski 1994; measured against the Monte Carlo in
        docs/reconcile.md). Not subtracted from anything."""
        if not self.sampled:
            return None
        s2 = self.se_draw_scale ** 2
        return (self.group_sampled_mean_N - self.group_force_N) * (np.sqrt(1.0 + s2) + 1.0) / s2   # / (sqrt(1+s2)-1)

    @property
    def se_method(self) -> str:
        if self.group_se_sampled_N is None:
            return "linearised at the solution's active set"
        drawn = f"{self.se_converged} of {self.se_draws} perturbed-data reconciliations converged"
        if self.se_draw_scale != 1.0:
            drawn += f" (draws {self.se_draw_scale:g} times the measurements' SD, their SD divided by it)"
        return drawn if self.sampled else f"linearised at the solution's active set (only {drawn})"


def active_sets(layout, forces: np.ndarray, tol: float = 1e-8) -> tuple[np.ndarray, np.ndarray]:
    """Indices of strands carrying force and of coupling rows holding at a bound."""
    strands = np.flatnonzero(forces > ACTIVE_FORCE_N)
    value = layout.coupling @ forces
    scale = 1.0 + np.abs(value)
    rows = np.flatnonzero((np.abs(value - layout.coupling_lower) <= tol * scale)
                          | (np.abs(value - layout.coupling_upper) <= tol * scale))
    return strands, rows


def constraint_matrix(jacobian, strands, coupling, active_strands, active_rows, extra_rows=None) -> np.ndarray:
    """K = [[J, -A_active], [0, C_active], [P, 0]], equilibrium rows on the 15 mm arm; P (k, E): further
    equations on the poses alone (the pinned bars' zero force, :mod:`solve.reconcile_bars`)."""
    n = jacobian.shape[0]
    scale = np.tile(ROW_SCALE, n // 6)[:, None]
    top = np.hstack([scale * jacobian, -scale * strands[:, active_strands]])
    dense = np.asarray(coupling.todense() if hasattr(coupling, "todense") else coupling)
    c = dense[np.ix_(active_rows, active_strands)]
    bottom = np.hstack([np.zeros((len(active_rows), n)), c])
    extra = np.zeros((0, n)) if extra_rows is None else np.asarray(extra_rows, float)
    return np.vstack([top, bottom, np.hstack([extra, np.zeros((len(extra), len(active_strands)))])])


def posterior(constraint: np.ndarray, mapping: np.ndarray, weight, n_pose: int):
    """Covariance of z = (dx, dF) (n + a, n + a), rank of G Z, and not-identified directions
    (``weight``: W, dense or sparse)."""
    basis = linalg.null_space(constraint, rcond=1e-11)
    seen = mapping @ basis[:n_pose]                               # G Z
    normal = seen.T @ (weight @ seen)
    values, vectors = np.linalg.eigh(normal)
    keep = values > 1e-10 * max(values.max(initial=0.0), 1e-300)
    inverse = (vectors[:, keep] / values[keep]) @ vectors[:, keep].T
    return basis @ inverse @ basis.T, int(keep.sum()), int((~keep).sum())


def reconciliation_statistics(fit, positions, rotations, forces, jacobian, strands,
                              rotation_arm_mm: float, extra_rows=None) -> Statistics:
    """Statistics of a converged reconciliation (``fit``: solve.reconcile's measurement model;
    ``extra_rows`` (k, E): equations on the poses alone that also bind, see :func:`constraint_matrix`)."""
    layout = fit.problem.model.lp.layout
    n = fit.problem.n_unknowns
    active_strands, active_rows = active_sets(layout, forces)
    constraint = constraint_matrix(jacobian, strands, layout.coupling, active_strands, active_rows, extra_rows)
    mapping = fit.mapping(positions, rotations).toarray()
    cov, rank, unidentified = posterior(constraint, mapping, fit.weight, n)
    residual = fit.residual(positions, rotations)
    chi2 = float(residual @ (fit.weight @ residual))
    dof = int(len(residual) - rank)
    cov_x = cov[:n, :n]
    measured_var = np.diagonal(fit.covariance, axis1=1, axis2=2).reshape(-1)     # diag of S (S_eff's blocks)
    fitted_var = np.einsum("ij,ij->i", mapping @ cov_x, mapping)                 # diag of G Cov(dx) G'
    sd = np.sqrt(np.maximum(measured_var - fitted_var, 1e-300)).reshape(-1, 3)
    normalised = -residual.reshape(-1, 3) / sd
    suspects = np.flatnonzero(np.abs(normalised).max(axis=1) > fit.options.gross_error_sd)
    units = np.concatenate([np.ones(3), np.full(3, 1.0 / rotation_arm_mm)])
    blocks = cov_x.reshape(n // 6, 6, n // 6, 6)[np.arange(n // 6), :, np.arange(n // 6), :]
    groups = tuple(dict.fromkeys(layout.strand_groups))
    member = np.array([[layout.strand_groups[s] == g for s in active_strands] for g in groups],
                      float).reshape(len(groups), -1)
    cov_f = cov[n:, n:]
    total = np.array([forces[[layout.strand_groups[s] == g for s in range(len(forces))]].sum() for g in groups])
    reason = (f"{len(residual)} landmark components minus {rank} posture directions the landmarks determine "
              f"once the equilibrium with {len(active_strands)} active strands binds them")
    return Statistics(chi2, dof, float(chi2_distribution.sf(chi2, dof)) if dof > 0 else float("nan"), reason, sd,
                      normalised, suspects, fit.options.gross_error_sd,
                      blocks * units[None, :, None] * units[None, None, :], groups, total,
                      np.sqrt(np.maximum(np.einsum("ga,ab,gb->g", member, cov_f, member), 0.0)), unidentified)
