"""The outcome of a reconciliation (:func:`solve.reconcile.reconcile`): its trial steps and its result."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from solve.chain import ChainResult
from solve.reconcile_stats import Statistics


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

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def adjustment_mm(self) -> np.ndarray:
        """(N, 3) reconciled minus measured landmark positions, mm."""
        return self.reconciled - self.measured
