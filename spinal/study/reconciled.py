"""The reconciled columns of a study's trial table (``spinal study --reconcile``; docs/reconcile.md).

Every trial is reconciled as well as solved by the slack LP: its noisy final-posture landmarks
(with their covariance: sigma^2 I per point for landmark noise, the first-order covariance of
``stereo.dlt.reconstruct_pair`` for readings noise) are adjusted as little as that covariance
allows until the deformed equilibrium holds with zero slack (:func:`solve.reconcile.reconcile`,
Narasimhan & Jordache 2000; design.md section 12). The trial's fitted upright poses (step 0) are
held, its fitted final poses are the start.

The columns carry the prefix ``reconciled_`` before the slack LP's own names
(``reconciled_force_error_<group>_N`` beside ``force_error_<group>_N``), so that the summary and
the thresholds of the slack LP apply to them unchanged (:mod:`spinal.study.summary`).
"""

from __future__ import annotations

import math

import numpy as np

from solve.reconcile import Reconciliation

PREFIX = "reconciled_"           # of every reconciled column of the trial table
P_LEVEL = 0.05                   # the global test rejects at this p


def reconciliation_columns(rec: Reconciliation, force_row: dict, group_names, sampled: bool = False) -> dict:
    """One trial's reconciled columns.

    rec : the trial's reconciliation
    force_row : :func:`spinal.study.trials.force_error_metrics` of its strand forces (NaN forces when
        it did not converge)
    group_names : (G,) the muscle groups of the force columns
    sampled : the study samples the SEs (``--se-samples``): add ``reconciled_se_sampled_<group>_N``

    Returns ``reconciled_`` + the force columns (N, % of the truth), ``reconciled_se_<group>_N``
    (linearised posterior SE, N), with ``sampled`` ``reconciled_se_sampled_<group>_N`` (the SD over
    the perturbed-data reconciliations, N; NaN where fewer than two converged),
    ``reconciled_converged`` (bool), ``reconciled_status``,
    ``reconciled_steps`` (trial SQP steps), ``reconciled_chi2``, ``reconciled_dof``,
    ``reconciled_p_value``, ``reconciled_suspects`` (landmarks beyond the gross-error threshold),
    ``reconciled_largest_adjustment_mm`` and ``reconciled_closing_lp`` (bool: the forces are the
    closing LP's, :attr:`solve.reconcile.Reconciliation.forces_from_closing_lp`); the statistics are
    NaN when it did not converge
    (they are computed only at a converged solution).
    """
    stats = rec.statistics if rec.converged else None
    row = {PREFIX + name: value for name, value in force_row.items()}
    se = dict(zip(stats.group_names, stats.group_se_N)) if stats is not None else {}
    row |= {f"{PREFIX}se_{g}_N": float(se.get(g, math.nan)) for g in group_names}
    if sampled:
        drawn = dict(zip(stats.group_names, stats.group_se_sampled_N)) if stats is not None and stats.sampled else {}
        row |= {f"{PREFIX}se_sampled_{g}_N": float(drawn.get(g, math.nan)) for g in group_names}
    nan = math.nan
    largest = float(np.linalg.norm(rec.adjustment_mm, axis=1).max()) if rec.converged and len(rec.measured) else nan
    row |= {f"{PREFIX}converged": bool(rec.converged), f"{PREFIX}status": rec.status,
            f"{PREFIX}steps": len(rec.history),
            f"{PREFIX}chi2": float(stats.chi2) if stats is not None else nan,
            f"{PREFIX}dof": float(stats.dof) if stats is not None else nan,          # float: NaN when not converged
            f"{PREFIX}p_value": float(stats.p_value) if stats is not None else nan,
            f"{PREFIX}suspects": float(len(stats.suspects)) if stats is not None else nan,
            f"{PREFIX}largest_adjustment_mm": largest, f"{PREFIX}closing_lp": rec.forces_from_closing_lp}
    return row
