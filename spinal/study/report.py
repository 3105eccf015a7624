"""report.md of a study: the question, the set-up, the answer with numbers, why, the tables."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd


def _pick(summary: pd.DataFrame, sigma: float) -> pd.Series | None:
    hit = summary[np.isclose(summary["sigma_mm"], sigma)]
    return None if hit.empty else hit.iloc[0]


def _mm(value: float) -> str:
    return f"{value:.2g} mm" if np.isfinite(value) else "not crossed"


def active_groups(info: dict) -> list[str]:
    """The groups the truth uses (more than 0.1 % of its total muscle force), largest first."""
    truth = info["truth_group_force_N"]
    total = sum(truth.values())
    return sorted((g for g, f in truth.items() if f > 1e-3 * total), key=lambda g: -truth[g])


def headline(summary: pd.DataFrame, info: dict) -> str:
    """The answer in one sentence a clinician-researcher reads: muscle-force accuracy at 0.1 mm
    (and 4 mm) and the accuracy the group forces need."""
    t = info["accuracy_thresholds"]
    ten, twenty = t["within_10pct"], t["within_20pct"]
    need = (f"the group forces are within 10 % of the truth in 90 % of trials only below sigma = "
            f"{_mm(ten['sigma_mm'])} (95 % interval {_mm(ten['low_mm'])} to {_mm(ten['high_mm'])}; within 20 %: "
            f"below {_mm(twenty['sigma_mm'])}, {_mm(twenty['low_mm'])} to {_mm(twenty['high_mm'])})")
    row, far = _pick(summary, 0.1), _pick(summary, 4.0)
    if row is None:
        return f"For this truth {need}; sigma is a standard deviation, not a limit."
    groups = ", ".join(f"{g} {row[f'force_error_{g}_pct_q50']:+.0f} %" for g in active_groups(info)[:2])
    at4 = (f"; at SD 4 mm the total is off by {far.force_error_total_pct_q50:+.0f} %" if far is not None else "")
    errors = "film reading errors" if info.get("noise_on") == "readings" else "landmark errors"
    return (f"With {errors} of SD 0.1 mm (a standard deviation, not a limit) the total muscle force is "
            f"off by {row.force_error_total_pct_q50:+.0f} % (90 % of trials {row.force_error_total_pct_q05:+.0f} to "
            f"{row.force_error_total_pct_q95:+.0f} %; {groups}){at4}; {need}.")


def _signed(value: float, digits: str = ".3g") -> str:
    """A signed number, or n/a for NaN (no trial had a value)."""
    return f"{value:+{digits}}" if np.isfinite(value) else "n/a"


def error_cell(r: pd.Series, group: str, prefix: str = "") -> str:
    """Median force error of a group (N and % of the truth) and its 5-95 % interval (%), of the slack
    LP (prefix "") or of the reconciliation (``reconciled_``), from a summary row."""
    name = f"{prefix}force_error_{group}"
    return (f"{_signed(r[f'{name}_N_q50'])} N ({_signed(r[f'{name}_pct_q50'])} %) "
            f"[{_signed(r[f'{name}_pct_q05'])}, {_signed(r[f'{name}_pct_q95'])} %]")


def outcome_table_lines(summary: pd.DataFrame, info: dict) -> list[str]:
    """Per sigma: error of the total and of each group the truth uses, median [5-95 %], N and %."""
    truth = info["truth_group_force_N"]
    active = active_groups(info)
    head = " | ".join(f"{g} (truth {truth[g]:.4g} N)" for g in active)
    lines = ["| sigma mm | total (truth {:.4g} N) | ".format(info["truth_total_force_N"]) + head
             + " | all groups within 10 % / 20 % [95 %] | closes within uncertainty [95 %] |",
             "|---|---|" + "---|" * len(active) + "---|---|"]
    for _, r in summary.iterrows():
        lines.append(f"| {r.sigma_mm:g} | {error_cell(r, 'total')} | " + " | ".join(error_cell(r, g) for g in active)
                     + f" | {r.within_10pct_fraction:.2f} [{r.within_10pct_low:.2f}, {r.within_10pct_high:.2f}] / "
                       f"{r.within_20pct_fraction:.2f} [{r.within_20pct_low:.2f}, {r.within_20pct_high:.2f}] | "
                       f"{r.closes_95_fraction:.3f} [{r.closes_95_low:.3f}, {r.closes_95_high:.3f}] |")
    return lines + [""]


def outcome_lines(summary: pd.DataFrame, info: dict) -> list[str]:
    """The main outcome: muscle-force accuracy, the closure test, what sigma means."""
    z, level = info["closure_box_sd"], info["closure_level"]
    closes = summary["closes_95_fraction"]
    return ["## Answer: how well the muscle forces are known", "", headline(summary, info), "",
            "Error of each muscle group's total force and of the total muscle force in the deformed posture "
            "against the truth's (median, [5 %, 95 %] of the trials). A trial's group forces are *within 10 %* "
            "when every group's error is at most 10 % of its truth force, or of 5 % of the truth's total for a "
            "group the truth leaves (nearly) idle.", ""] + outcome_table_lines(summary, info) + [
            "**What sigma means.** sigma is the standard deviation of the Gaussian error added to every "
            "co-ordinate (landmarks) or film reading, not a limit: the thesis's +-4 mm and +-0.1 mm read here "
            "as sigma = 4 and 0.1 mm. A tolerance quoted as a limit of +-x mm (about 2-3 SD) is sigma of "
            "about x/2 to x/3, i.e. somewhat better accuracy than the same number read as an SD.", "",
            f"**Closure within the uncertainty of the known reactions.** The deformed LP's known reactions "
            f"carry the structural analysis' error, whose covariance is propagated from the landmark covariance "
            f"through the pose fits (linearised). A trial closes when the deformed equilibrium holds (muscles "
            f">= 0, couplings) with each equation's known wrench moved by at most {z:.3g} of its SDs: a box in "
            f"whitened co-ordinates of joint coverage {100 * level:.0f} % (Sidak). Fraction closing: "
            f"{closes.min():.3f}-{closes.max():.3f} over the sigmas studied; nominal >= {level:.2f}. "
            + ("Every sigma is at or above the nominal level: the model is consistent with its own "
               "uncertainty, and a closing trial is not thereby a correct one (see the force errors)."
               if (summary["closes_95_high"] >= level).all() else
               "Below the nominal level at some sigma: the linearised uncertainty does not cover the error "
               "there (non-linear fits, bars switching)."), "",
            "Slack of the ordinary (weighted-slack) deformed LP, as a fraction of body weight (median largest "
            "force slack): " + ", ".join(f"{r.sigma_mm:g} mm: {r.largest_slack_force_BW_q50:.3g} BW"
                                         for _, r in summary.iterrows()) + ".", ""]


def _accuracy_text(thresholds: dict) -> str:
    """'below sigma = x (95 % interval a to b)' for within 10 % and 20 % (:func:`accuracy_thresholds`)."""
    ten, twenty = thresholds["within_10pct"], thresholds["within_20pct"]
    return (f"within 10 % of the truth in 90 % of trials below sigma = {_mm(ten['sigma_mm'])} (95 % interval "
            f"{_mm(ten['low_mm'])} to {_mm(ten['high_mm'])}), within 20 % below {_mm(twenty['sigma_mm'])} "
            f"({_mm(twenty['low_mm'])} to {_mm(twenty['high_mm'])})")


def reconciled_headline(summary: pd.DataFrame, info: dict) -> str:
    """The reconciliation's answer in one sentence: its total-force error against the slack LP's at
    0.1 mm (or the smallest sigma studied), how often it converged, the accuracy its group forces need."""
    row = _pick(summary, 0.1)
    row = summary.iloc[0] if row is None else row
    median, low, high = (_signed(row[f"reconciled_force_error_total_pct_q{q}"], ".2g") for q in ("50", "05", "95"))
    slack = _signed(row.force_error_total_pct_q50)
    if np.isfinite(row.reconciled_force_error_total_pct_q50):
        error = (f"the reconciled total muscle force is off by {median} % (90 % of converged trials {low} to "
                 f"{high} %) against {slack} % for the slack LP")
    else:
        error = f"no reconciliation converged (the slack LP's total is off by {slack} %)"
    return (f"Reconciled: at SD {row.sigma_mm:g} mm {error}; converged in {row.reconciled_converged_fraction:.2f} "
            f"of the trials; the reconciled group forces are {_accuracy_text(info['reconciled_accuracy_thresholds'])}.")


def reconciled_lines(summary: pd.DataFrame, info: dict) -> list[str]:
    """Per sigma: reconciled and slack-LP muscle-force errors side by side, convergence and the global test."""
    groups = ["total"] + active_groups(info)
    lines = ["## Reconciled against the slack LP (`--reconcile`)", "", info["reconciled_headline"], "",
             "Every trial's final-posture landmarks are reconciled (docs/reconcile.md): moved as little as their "
             "covariance allows until the deformed equilibrium holds without slack, the fitted upright poses held. "
             "Per sigma: the error of each group's force and of the total against the truth, slack LP / reconciled "
             "(median, [5 %, 95 %]; the reconciled ones over the converged trials), the fraction of trials whose "
             "reconciliation converged, and of those the fraction the global chi-square test rejects at 5 % "
             "(nominally 5 %; the inequality constraints make the nominal distribution a mixture). A trial whose "
             "reconciliation did not converge has no reconciled forces and counts as not within 10 % / 20 %.", "",
             f"Slack LP: the group forces are {_accuracy_text(info['accuracy_thresholds'])}.", "",
             "| sigma mm | converged [95 %] | p < 0.05 of converged [95 %] | chi2/dof, steps (median) | "
             + " | ".join(f"{g}: slack LP / reconciled" for g in groups)
             + " | within 10 % / 20 %: slack LP / reconciled |",
             "|---|---|---|---|" + "---|" * len(groups) + "---|"]
    for _, r in summary.iterrows():
        lines.append(
            f"| {r.sigma_mm:g} | {r.reconciled_converged_fraction:.2f} [{r.reconciled_converged_low:.2f}, "
            f"{r.reconciled_converged_high:.2f}] | {r.reconciled_p_below_05_fraction:.2f} "
            f"[{r.reconciled_p_below_05_low:.2f}, {r.reconciled_p_below_05_high:.2f}] | "
            f"{r.reconciled_chi2_per_dof_q50:.3g}, {r.reconciled_steps_q50:.0f} | "
            + " | ".join(f"{error_cell(r, g)} / {error_cell(r, g, 'reconciled_')}" for g in groups)
            + f" | {r.within_10pct_fraction:.2f} / {r.reconciled_within_10pct_fraction:.2f}, "
              f"{r.within_20pct_fraction:.2f} / {r.reconciled_within_20pct_fraction:.2f} |")
    return lines + [""] + se_calibration_lines(summary)


def se_calibration_lines(summary: pd.DataFrame) -> list[str]:
    """Per sigma and group: the spread of the reconciled force over the converged trials against the
    model SE (root mean square of the trials' SEs), linearised and, with ``--se-samples``, sampled."""
    head = "reconciled_force_sd_"
    groups = [c[len(head):-len("_N")] for c in summary.columns if c.startswith(head) and c.endswith("_N")]
    sampled = any(c.startswith("reconciled_model_se_sampled_") for c in summary.columns)
    lines = ["### Group-force SEs against the spread of the trials", "",
             "Per sigma and group: the SD of the reconciled group force over the n converged trials (the Monte "
             "Carlo spread, with the 95 % interval of a normal SD: too narrow for a group that is zero in most "
             "trials) and the model SE, the root mean square of the trials' own SEs (Morris, White & Crowther "
             "2019), over the SD with the interval that the SD's gives (1: calibrated; docs/reconcile.md asks "
             "for 0.75-1.25). The linearised SEs overstate the spread where the forces are conic in the "
             "posture; " + ("the sampled ones are the reconciliations' own SEs (`--se-samples`)." if sampled else
                            "run with `--se-samples N` for the sampled SEs, the ones `spinal reconcile` reports."),
             "", "| sigma mm | n | group | carries force in | SD (N) [95 %] | linearised model SE (N), / SD [95 %] |"
             + (" sampled model SE (N), / SD [95 %] |" if sampled else ""),
             "|---|---|---|---|---|---|" + ("---|" if sampled else "")]
    for _, r in summary.iterrows():
        for g in groups:
            sd, low, high = (r.get(head + g + suffix, math.nan) for suffix in ("_N", "_N_low", "_N_high"))
            cells = [f"{r[f'reconciled_model_se_{kind}{g}_N']:.3g}, "
                     + _interval(r[f'reconciled_se_{kind}ratio_{g}'], r[f'reconciled_model_se_{kind}{g}_N'] / high,
                                 r[f'reconciled_model_se_{kind}{g}_N'] / low)
                     for kind in ("", "sampled_")[:1 + sampled]]
            lines.append(f"| {r.sigma_mm:g} | {int(r.reconciled_se_trials)} | {g} | "
                         f"{_ratio(r[f'reconciled_active_fraction_{g}'])} of the trials | "
                         f"{_interval(sd, low, high, '.3g')} | " + " | ".join(cells) + " |")
    return lines + ["", "-: no spread to compare (fewer than two converged trials, or the group carries force in "
                        "fewer than 1 % of them).", ""]


def _interval(value: float, low: float, high: float, spec: str = ".2f") -> str:
    if not np.isfinite(value):
        return "-"
    return f"{value:{spec}} [{low:{spec}}, {high:{spec}}]"


def _ratio(value: float, spec: str = ".2f") -> str:
    return format(value, spec) if np.isfinite(value) else "-"


def answer_lines(summary: pd.DataFrame, info: dict) -> list[str]:
    """Feasibility against the fixed tolerance (the thesis's question), with numbers."""
    lines = []
    for sigma in (0.1, 4.0):
        row = _pick(summary, sigma)
        if row is None:
            lines.append(f"- sigma {sigma:g} mm: not in this study.")
            continue
        lines.append(f"- sigma {sigma:g} mm: feasible in {int(row.feasible)} of {int(row.trials)} trials, "
                     f"fraction {row.feasible_fraction:.3f} (95 % Wilson interval {row.feasible_low:.3f}-"
                     f"{row.feasible_high:.3f}); median largest slack {row.largest_slack_force_N_q50:.4g} N "
                     f"({row.largest_slack_force_pct_q50:.3g} % of the largest equilibrant) and "
                     f"{row.largest_slack_moment_Nmm_q50:.4g} N mm ({row.largest_slack_moment_pct_q50:.3g} %).")
    t = info["threshold_sigma_mm"]
    s = summary["sigma_mm"]
    if np.isfinite(t):
        lines.append(f"- Threshold: half the trials are feasible at sigma = {t:.3g} mm (interpolated in log sigma).")
    elif (summary["feasible_fraction"] < 0.5).all():
        lines.append(f"- Threshold: below {s.min():g} mm; fewer than half the trials are feasible at every sigma "
                     f"studied ({s.min():g}-{s.max():g} mm).")
    else:
        lines.append(f"- Threshold: above {s.max():g} mm; at least half the trials are feasible at every "
                     "sigma studied.")
    return lines


def slack_per_mm(summary: pd.DataFrame) -> float:
    """Median largest force slack per mm of sigma (N/mm), least squares through the origin over the
    sigmas <= 1 mm (where the fits are still close to linear)."""
    s, slack = summary["sigma_mm"].to_numpy(), summary["largest_slack_force_N_q50"].to_numpy()
    use = np.isfinite(slack) & (s <= 1.0)
    return float(np.sum(s[use] * slack[use]) / np.sum(s[use] ** 2)) if use.any() else math.nan


def why_lines(summary: pd.DataFrame, info: dict) -> list[str]:
    """Why the answer is what it is: the slack and the applied-force error grow linearly with sigma."""
    slope = slack_per_mm(summary)
    tol_n = info["tolerance"] * info["force_scale_N"]
    force = info["prediction"]["applied_force_rms_per_mm"]
    return ["## Why", "",
            f"- The structural analysis turns pose errors into applied-force errors through the disc and ligament "
            f"stiffnesses: {force:.4g} N RMS per mm of sigma (linearised; the Monte Carlo values below agree while "
            f"the fits are linear). The deformed LP must balance these forces with muscles, so its slack grows in "
            f"proportion: median largest slack about {slope:.4g} N per mm of sigma (fit over sigma <= 1 mm).",
            f"- So the fixed-tolerance closure ({tol_n:.3g} N) says more about the tolerance than about the "
            f"geometry; at 0.1 mm the median largest slack is about {0.1 * slope:.3g} N, "
            f"{0.1 * slope / info['force_scale_N']:.3g} times the largest external load on a body, and the "
            "muscles take up the rest of the error (the force errors above)."]


def setup_lines(info: dict) -> list[str]:
    """The study's set-up: truth, noise, trials and seeds, the feasibility tolerance and scales."""
    tol = info["tolerance"]
    noise = ("N(0, sigma^2) on each 3-D landmark co-ordinate (the thesis's framing)." if info["noise_on"] == "landmarks"
             else "N(0, sigma^2) on each of the four film readings of a point, reconstructed by eq. 5-4..5-6 "
                  "(depth error about c/b times larger).")
    closes = (" (closes on exact geometry)." if info["truth_feasible"] else
              " (the truth is not self-consistent: the model cannot close even on exact geometry).")
    return ["## Set-up", "",
            f"- truth: {info['truth']} (known geometry); its own chain run leaves a largest slack of "
            f"{info['truth_largest_slack_force_N']:.4g} N and {info['truth_largest_slack_moment_Nmm']:.4g} N mm"
            + closes,
            f"- noise on {info['noise_on']}: {noise}",
            f"- trials per sigma: {info['trials']}; seed {info['seed']}; per-trial seeds "
            "SeedSequence(seed, spawn_key=(sigma index, trial)).",
            f"- feasible: both LPs optimal and the deformed LP's largest |slack| <= {tol:g} x scale, with scales "
            f"{info['force_scale_N']:.4g} N (largest external load on one body = largest equilibrant force) and "
            f"{info['moment_scale_Nmm']:.4g} N mm (largest equilibrant moment about a primary node), i.e. "
            f"{tol * info['force_scale_N']:.3g} N and {tol * info['moment_scale_Nmm']:.3g} N mm. Percentages are "
            "of these scales (largest) and of the sum over bodies of the equilibrant (total).", ""]


def sigma_table_lines(summary: pd.DataFrame) -> list[str]:
    """Per sigma: feasible fraction, slack quantiles, Monte Carlo and linearised force error, geometry errors."""
    lines = ["## Per sigma", "",
             "| sigma mm | feasible | fraction [95 %] | largest slack N (5/50/95 %) | largest slack N mm (50 %) "
             "| applied-force RMS error N: MC / linear | landmark RMS mm | rotation RMS deg |",
             "|---|---|---|---|---|---|---|---|"]
    for _, r in summary.iterrows():
        lines.append(f"| {r.sigma_mm:g} | {int(r.feasible)}/{int(r.trials)} | {r.feasible_fraction:.3f} "
                     f"[{r.feasible_low:.3f}, {r.feasible_high:.3f}] | {r.largest_slack_force_N_q05:.3g} / "
                     f"{r.largest_slack_force_N_q50:.3g} / {r.largest_slack_force_N_q95:.3g} | "
                     f"{r.largest_slack_moment_Nmm_q50:.3g} | {r.applied_force_rms_error_N_mc:.3g} / "
                     f"{r.applied_force_rms_error_N_linear:.3g} | {r.landmark_rms_error_mm_q50:.3g} | "
                     f"{r.rotation_rms_error_deg_q50:.3g} |")
    return lines + [""]


def cv_table_lines(summary: pd.DataFrame, info: dict) -> list[str]:
    """Coefficient of variation of each muscle group's total force, per sigma."""
    cv = [c for c in summary.columns if c.startswith("force_cv_")]
    truth_forces = ", ".join(f"{g} {f:.4g}" for g, f in info.get("truth_group_force_N", {}).items())
    lines = ["## Strand-force coefficient of variation by group", "",
             "SD / |mean| over the trials of each group's total strand force (deformed LP). The truth's group "
             f"totals (N): {truth_forces}; a group whose total is near zero has a large CV from small forces.", "",
             "| sigma mm | " + " | ".join(c[len("force_cv_"):] for c in cv) + " |", "|---|" + "---|" * len(cv)]
    for _, r in summary.iterrows():
        lines.append(f"| {r.sigma_mm:g} | " + " | ".join(f"{r[c]:.3g}" for c in cv) + " |")
    return lines + [""]


def report_markdown(summary: pd.DataFrame, info: dict) -> str:
    """report.md: question, set-up, the answer, why, the per-sigma tables, the linearised prediction."""
    prediction = info["prediction"]
    lines = ["# Sensitivity of the complete model to geometric accuracy", "",
             "Question: how well are the muscle forces known from geometry of a given accuracy (is +-4 mm "
             "good enough, or +-0.1 mm)? The thesis (ch. 10.4, ch. 11 point 2) asked whether the "
             "deformed-posture equilibrium closes; a closing solve is not a correct one (the muscles absorb "
             "the errors), so the answer here is the error of the muscle forces against the truth.", ""]
    lines += outcome_lines(summary, info)
    if "reconciled_headline" in info:
        lines += reconciled_lines(summary, info)
    lines += setup_lines(info)
    lines += ["## Closure against a fixed tolerance (the thesis's test)", "",
              "Set by the tolerance, not by the physics: with disc stiffnesses of 1000-1800 N/mm any tolerance "
              "maps to some sigma. Kept for comparison with the thesis.", ""] + answer_lines(summary, info) + [""]
    lines += why_lines(summary, info) + [""] + sigma_table_lines(summary) + cv_table_lines(summary, info)
    lines += ["## Linearised prediction", "",
              "The applied forces of the structural analysis are linearised about the truth (central differences "
              "of every movable body's pose at every step) and the fitted-pose covariance (geometry.pose, "
              f"(J^T S^-1 J)^-1) propagated: RMS applied-force error {prediction['applied_force_rms_per_mm']:.4g} N "
              f"and moment error {prediction['applied_moment_rms_per_mm']:.4g} N mm per mm of sigma. "
              "Beside the Monte Carlo values in the table: they agree while the fits stay linear; where the "
              "Monte Carlo value departs, the pose errors are no longer small (bars switching, large rotations).",
              "", "Figures: figures/group_force_error.png (the main outcome; with --reconcile "
              "figures/reconciled_group_force_error.png beside it), figures/feasible_fraction.png, "
              "figures/slack.png, figures/forces.png. "
              "Trial table: trials.parquet; per sigma: summary.csv; recording: recording.rrd.", ""]
    return "\n".join(lines)
