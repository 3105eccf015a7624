"""Aggregation of a study's trial table per sigma: feasible fraction, quantiles, threshold."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy.stats import chi2

from solve.reconcile_stats import ACTIVE_FORCE_N
from spinal.study.reconciled import P_LEVEL
from spinal.study.reconciled import PREFIX as RECONCILED
from spinal.study_exec import threshold_sigma, wilson_interval

QUANTILES = (0.05, 0.5, 0.95)
RARE_FRACTION = 0.01               # a group fewer trials than this use has no spread to compare its SEs with
WITHIN = (0.10, 0.20)              # group forces within 10 % and 20 % of the truth
IN_MOST_TRIALS = 0.9               # ... in 90 % of the trials


def group_names(frame: pd.DataFrame, prefix: str = "") -> list[str]:
    """Muscle groups present in a trial table (from its <prefix>force_<group>_N columns)."""
    head = prefix + "force_"
    return [c[len(head):-len("_N")] for c in frame.columns
            if c.startswith(head) and c.endswith("_N") and not c.startswith(head + "error_")
            and c != head + "total_N"]


def summarise(frame: pd.DataFrame, prediction: dict) -> pd.DataFrame:
    """One row per sigma: feasible fraction with its Wilson interval, slack and error quantiles,
    force coefficient of variation by group, and the linearised applied-force error beside the
    Monte Carlo one."""
    rows = []
    for sigma, part in frame.groupby("sigma_mm", sort=True):
        n, ok = len(part), int(part["feasible"].sum())
        low, high = wilson_interval(ok, n)
        row = {"sigma_mm": float(sigma), "trials": n, "feasible": ok, "feasible_fraction": ok / n,
               "feasible_low": low, "feasible_high": high}
        for column in ("largest_slack_force_N", "largest_slack_moment_Nmm", "largest_slack_force_pct",
                       "largest_slack_moment_pct", "total_slack_force_N", "total_slack_moment_Nmm",
                       "applied_force_rms_error_N", "landmark_rms_error_mm", "translation_rms_error_mm",
                       "rotation_rms_error_deg"):
            for q in QUANTILES:
                row[f"{column}_q{int(round(q * 100)):02d}"] = float(part[column].quantile(q))
        row["applied_force_rms_error_N_mc"] = float(np.sqrt(np.mean(part["applied_force_rms_error_N"] ** 2)))
        row["applied_force_rms_error_N_linear"] = prediction["applied_force_rms_per_mm"] * float(sigma)
        row["applied_moment_rms_error_Nmm_mc"] = float(np.sqrt(np.mean(part["applied_moment_rms_error_Nmm"] ** 2)))
        row["applied_moment_rms_error_Nmm_linear"] = prediction["applied_moment_rms_per_mm"] * float(sigma)
        for g in group_names(part):
            values = part[f"force_{g}_N"]
            spread = values.std(ddof=1) / abs(values.mean()) if n > 1 and values.mean() else math.nan
            row[f"force_cv_{g}"] = float(spread)
        row |= accuracy_row(part)
        if RECONCILED + "converged" in part.columns:
            row |= reconciled_row(part)
        rows.append(row)
    return pd.DataFrame(rows)


def _quantiles(values: pd.Series, name: str) -> dict:
    return {f"{name}_q{int(round(q * 100)):02d}": float(values.quantile(q)) for q in QUANTILES}


def _fraction(hits: int, n: int, name: str) -> dict:
    """``name``_fraction with its 95 % Wilson interval (``_low``, ``_high``)."""
    low, high = wilson_interval(hits, n)
    return {f"{name}_fraction": hits / n if n else math.nan, f"{name}_low": low, f"{name}_high": high}


def force_accuracy(part: pd.DataFrame, prefix: str = "") -> dict:
    """Muscle-force errors against the truth at one sigma, of the slack LP (prefix "") or of the
    reconciliation (``reconciled_``).

    Quantiles (5/50/95 %) of every group's and the total's force error (N and % of the truth; NaN
    rows, a reconciliation that did not converge, left out), of ``group_error_max_rel``, and the
    fraction of all trials whose group forces are all within 10 % and 20 % of the truth (a trial
    without forces counts as not within), with its 95 % Wilson interval.
    """
    n, row = len(part), {}
    for g in group_names(part, prefix) + ["total"]:
        for unit in ("N", "pct"):
            name = f"{prefix}force_error_{g}_{unit}"
            row |= _quantiles(part[name], name)
    for limit in WITHIN:
        ok = int((part[prefix + "group_error_max_rel"] <= limit).sum())
        row |= _fraction(ok, n, f"{prefix}within_{int(round(limit * 100))}pct")
    return row | _quantiles(part[prefix + "group_error_max_rel"], prefix + "group_error_max_rel")


def accuracy_row(part: pd.DataFrame) -> dict:
    """The main outcome at one sigma: the slack LP's muscle-force errors (:func:`force_accuracy`),
    the fraction of trials that close within the known reactions' uncertainty (``closes_95``,
    with its 95 % Wilson interval) and the slack as a fraction of body weight."""
    row = force_accuracy(part) | _fraction(int(part["closes_95"].sum()), len(part), "closes_95")
    for column in ("largest_slack_force_BW", "total_slack_force_BW"):
        row |= _quantiles(part[column], column)
    return row


def reconciled_row(part: pd.DataFrame) -> dict:
    """The reconciliation at one sigma: its muscle-force errors (:func:`force_accuracy`), the
    fraction of trials that converged and, of those, the fraction the global test rejects
    (p < 0.05), each with its 95 % Wilson interval; quantiles of chi2 / dof, steps and suspects."""
    converged = part[part[RECONCILED + "converged"].astype(bool)]
    row = force_accuracy(part, RECONCILED) | _fraction(len(converged), len(part), RECONCILED + "converged")
    row |= _fraction(int((converged[RECONCILED + "p_value"] < P_LEVEL).sum()), len(converged),
                     RECONCILED + "p_below_05")
    row |= _quantiles(part[RECONCILED + "chi2"] / part[RECONCILED + "dof"], RECONCILED + "chi2_per_dof")
    for column in ("steps", "suspects"):
        row |= _quantiles(part[RECONCILED + column], RECONCILED + column)
    return row | se_calibration(converged)


def se_calibration(converged: pd.DataFrame) -> dict:
    """The reconciliation's group-force SEs against the spread of its forces over the converged
    trials of one sigma (the Monte Carlo SD, ddof 1).

    Per group: ``reconciled_force_sd_<group>_N`` with its 95 % interval (``_low``, ``_high``; the
    chi-square interval of a normal SD, too narrow for a group that is zero in most trials); the
    model SE, the root mean square of the trials' SEs (Morris, White & Crowther, *Stat. Med.* 38,
    2019; the mean of the SEs would be biased low for a group that is zero in most draws,
    docs/reconcile.md), ``reconciled_model_se_<group>_N`` of the linearised SEs and, where the
    study sampled them (``--se-samples``), ``reconciled_model_se_sampled_<group>_N`` (over the
    trials with a sampled SE, ``reconciled_se_sampled_trials``: at least two draws converged); each
    over the SD, ``reconciled_se_ratio_<group>`` and ``reconciled_se_sampled_ratio_<group>``; and
    ``reconciled_active_fraction_<group>``, the fraction of the trials in which the group carries
    force. Below RARE_FRACTION (whatever the truth's force) the few trials that use the group set
    the SD, and the SD and the ratios are NaN, as with fewer than two trials or no spread.
    """
    n = len(converged)
    row = {f"{RECONCILED}se_trials": n}
    for g in group_names(converged, RECONCILED):
        forces = converged[f"{RECONCILED}force_{g}_N"]
        active = float(np.mean(forces > ACTIVE_FORCE_N)) if n else math.nan
        sd = float(forces.std(ddof=1)) if n > 1 and active >= RARE_FRACTION else math.nan
        row[f"{RECONCILED}force_sd_{g}_N"] = sd
        if n > 1:                                   # the chi-square interval of a normal SD
            row[f"{RECONCILED}force_sd_{g}_N_low"] = sd * math.sqrt((n - 1) / chi2.ppf(0.975, n - 1))
            row[f"{RECONCILED}force_sd_{g}_N_high"] = sd * math.sqrt((n - 1) / chi2.ppf(0.025, n - 1))
        row[f"{RECONCILED}active_fraction_{g}"] = active
        for kind in ("", "sampled_"):
            column = f"{RECONCILED}se_{kind}{g}_N"
            if column not in converged.columns:
                continue
            se = converged[column].dropna()           # sampled: NaN where fewer than two draws converged
            if kind:
                row[f"{RECONCILED}se_sampled_trials"] = len(se)
            model_se = float(np.sqrt(np.mean(se ** 2))) if len(se) else math.nan
            row[f"{RECONCILED}model_se_{kind}{g}_N"] = model_se
            row[f"{RECONCILED}se_{kind}ratio_{g}"] = model_se / sd if sd > 0 else math.nan
    return row


def accuracy_thresholds(summary: pd.DataFrame, prefix: str = "") -> dict:
    """Sigma (mm) at which the group forces are within 10 % / 20 % of the truth in 90 % of trials,
    of the slack LP (prefix "") or of the reconciliation (``reconciled_``).

    Interpolated in log sigma where the fraction crosses 0.9; the interval is where the Wilson
    bounds cross it (the high bound crosses at the larger sigma). NaN where not crossed.
    """
    s = summary["sigma_mm"].to_numpy()
    out = {}
    for limit in WITHIN:
        tag = f"within_{int(round(limit * 100))}pct"
        column = prefix + tag
        out[tag] = {"sigma_mm": threshold_sigma(s, summary[f"{column}_fraction"].to_numpy(), IN_MOST_TRIALS),
                    "low_mm": threshold_sigma(s, summary[f"{column}_low"].to_numpy(), IN_MOST_TRIALS),
                    "high_mm": threshold_sigma(s, summary[f"{column}_high"].to_numpy(), IN_MOST_TRIALS)}
    return out


def threshold(summary: pd.DataFrame) -> float:
    """Sigma (mm) at which half the trials are feasible, interpolated in log sigma; NaN if not crossed."""
    return threshold_sigma(summary["sigma_mm"].to_numpy(), summary["feasible_fraction"].to_numpy())
