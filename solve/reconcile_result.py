"""The outcome of a reconciliation (:func:`solve.reconcile.reconcile`): its trial steps, its result, and the
closing LP that gives the forces it reports."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from solve.chain import ChainResult, CompleteModel
from solve.reconcile_stats import Statistics

CLOSING_SLACK_WEIGHT = 1e6  # per N: the closing LP's second try, with slack columns (closing_lp)
OWN_FORCES = "the reconciliation's own iterate"   # forces_source when no closing LP's forces are reported


@dataclass(frozen=True)
class Step:
    """One trial QP step: chi-square and relative residual before it, damping (per mm^2), largest |dx|
    (mm), ratio of actual to predicted decrease, accepted."""

    chi2: float
    residual: float
    damping: float
    step_mm: float
    ratio: float
    accepted: bool


@dataclass(frozen=True)
class Reconciliation:
    """Outcome of :func:`reconcile`.

    status : 'converged', 'max_iterations' or 'stalled' (no damped step decreases the merit);
        ``message`` says why when not converged
    positions : (S, B, 3) mm; rotations : (S, B, 3, 3): the reconciled path, steps 0..n
    strand_force_N : (n_strands,) the chain's deformed-LP forces at the reconciled posture
    residual : largest |missing| relative to the largest load, with those forces
    result : the complete model run at the reconciled posture (its tables, its slack)
    landmarks : (N,) indices of the landmarks used (those of the moving bodies, measured)
    measured, reconciled : (N, 3) mm; covariance : (N, 3, 3) mm^2
    statistics : chi-square, degrees of freedom, p, normalised adjustments, posterior covariances
    history : the trial steps
    pinned_bars : bars found at their kink and held there at zero force (:mod:`solve.reconcile_bars`)
    forces_source : where ``strand_force_N`` comes from (:func:`forces_source`)
    """

    status: str
    message: str
    positions: np.ndarray
    rotations: np.ndarray
    strand_force_N: np.ndarray
    residual: float
    result: ChainResult | None
    landmarks: np.ndarray
    measured: np.ndarray
    reconciled: np.ndarray
    covariance: np.ndarray
    statistics: Statistics | None
    history: tuple[Step, ...] = field(default=())
    pinned_bars: int = 0
    forces_source: str = ""

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def forces_from_closing_lp(self) -> bool:
        """The reported forces are a closing LP's (the chain criterion's), exact or with slack within tolerance."""
        return bool(self.forces_source) and not self.forces_source.startswith(OWN_FORCES)

    @property
    def adjustment_mm(self) -> np.ndarray:
        """(N, 3) reconciled minus measured landmark positions, mm."""
        return self.reconciled - self.measured


def closing_lp(model: CompleteModel, eq, flexion_fraction: float = 0.0, tolerance: float | None = None):
    """The deformed LP at a posture without slack columns (the chain's criterion, exact equations).

    The reconciled posture lies where the balancing forces thin out (the fit pushes it to the edge of
    the feasible postures), and there HiGHS can call this LP infeasible although forces balance the
    posture to 1e-7 N (0.1 mm, through the node sets: 20 to 46 of 100 trials). With ``tolerance`` (N
    or N mm) such an LP is solved once more with slack columns at ``CLOSING_SLACK_WEIGHT`` per N, and
    that solution is kept if no equation's slack exceeds ``tolerance``. With the quadratic criterion
    that QP is solved slack first where HiGHS stalls on it (:func:`solve.lp.criterion_qp.solve_criterion_qp`).
    """
    s = model.settings
    posture = {"dead_load_N": s.dead_load_N, "appliances": s.appliances, "known_reactions": eq.known, "tables": True}
    exact = model.lp.solve(eq.geometry, model.options(flexion_fraction, slack=False), **posture)
    if exact.optimal or tolerance is None:
        return exact
    options = replace(model.options(flexion_fraction, slack=True), slack_weight=CLOSING_SLACK_WEIGHT)
    relaxed = model.lp.solve(eq.geometry, options, **posture)
    return relaxed if relaxed.optimal and np.abs(relaxed.slack).max() <= tolerance else exact


def forces_source(closing) -> str:
    """Where a reconciliation's reported forces come from: ``closing``, the closing LP whose forces are
    reported, or None (the reconciliation's own forces: not converged, or no closing LP within tolerance)."""
    if closing is None:
        return f"{OWN_FORCES} (no closing LP: not converged, or none balances the posture within tolerance)"
    if len(closing.slack) and np.abs(closing.slack).max() > 0:
        return f"the closing LP with slack columns (largest slack {np.abs(closing.slack).max():.2g} N or N mm)"
    return "the closing LP (exact equations)"
