"""The study's figures (matplotlib, Agg): feasible fraction, slack and force deviation against sigma."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from spinal.study.reconciled import PREFIX as RECONCILED
from spinal.study.summary import group_names


def write_figures(folder: Path, frame: pd.DataFrame, summary: pd.DataFrame, tolerance_N: float,
                  truth_group_force_N: dict | None = None) -> list[Path]:
    """group_force_error.png, feasible_fraction.png, slack.png, forces.png in ``folder`` (atomically),
    and reconciled_group_force_error.png for a study with ``--reconcile``."""
    import matplotlib
    matplotlib.use("Agg")
    folder.mkdir(parents=True, exist_ok=True)
    truth = truth_group_force_N or {}
    paths = [_save(group_error_figure(summary, truth), folder / "group_force_error.png"),
             _save(feasible_figure(summary), folder / "feasible_fraction.png"),
             _save(slack_figure(summary, tolerance_N), folder / "slack.png"),
             _save(forces_figure(frame), folder / "forces.png")]
    if RECONCILED + "converged_fraction" in summary.columns:
        figure = group_error_figure(summary, truth, RECONCILED, "reconciled muscle-force error (converged trials)")
        paths.append(_save(figure, folder / "reconciled_group_force_error.png"))
    return paths


def group_error_figure(summary: pd.DataFrame, truth_group_force_N: dict, prefix: str = "",
                       title: str = "muscle-force error against geometric accuracy (median, 5-95 %)"):
    """The main outcome: |error| of the total and of each group the truth uses, % of the truth,
    median and 5-95 % band against sigma (log-log), with the 10 % and 20 % lines; of the slack LP
    (prefix "") or of the reconciliation (``reconciled_``)."""
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    s = summary["sigma_mm"].to_numpy()
    total = sum(truth_group_force_N.values())
    active = [g for g, f in truth_group_force_N.items() if f > 1e-3 * total]
    drawn = [g for g in ["total"] + active if summary[f"{prefix}force_error_{g}_pct_q50"].notna().any()]
    for g in drawn:
        name = f"{prefix}force_error_{g}_pct"
        cols = [summary[f"{name}_q{q}"].abs() for q in ("05", "50", "95")]
        low = np.where(np.sign(summary[f"{name}_q05"]) != np.sign(summary[f"{name}_q95"]),
                       np.nan, np.minimum(cols[0], cols[2]))
        truth_N = total if g == "total" else truth_group_force_N[g]
        line, = ax.plot(s, cols[1], marker="o", lw=2 if g == "total" else 1, label=f"{g} (truth {truth_N:.0f} N)")
        ax.fill_between(s, low, np.maximum(cols[0], cols[2]), color=line.get_color(), alpha=0.15)
    for limit in (10, 20):
        ax.axhline(limit, color="k", lw=0.8, ls=":")
    ax.set(xscale="log", yscale="log" if drawn else "linear", xlabel="sigma (mm, SD of the landmark error)",
           ylabel="|group force - truth| (% of truth)", title=title)
    if drawn:
        ax.legend(fontsize=7)
    else:                                   # e.g. no reconciliation converged
        ax.text(0.5, 0.5, "no force errors: no trial has forces", transform=ax.transAxes, ha="center")
    return fig


def feasible_figure(summary: pd.DataFrame):
    """Feasible fraction against sigma (log), with 95 % Wilson intervals."""
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    s, f = summary["sigma_mm"].to_numpy(), summary["feasible_fraction"].to_numpy()
    bars = np.clip([f - summary["feasible_low"], summary["feasible_high"] - f], 0.0, None)   # rounding at 0, 1
    ax.errorbar(s, f, yerr=bars, marker="o", capsize=3)
    ax.axhline(0.5, color="grey", lw=0.8, ls="--")
    ax.set(xscale="log", ylim=(-0.05, 1.05), xlabel="sigma (mm)", ylabel="feasible fraction (95 % Wilson)",
           title="deformed-posture LP closes (largest slack under tolerance)")
    return fig


def slack_figure(summary: pd.DataFrame, tolerance_N: float):
    """Largest slack force and moment against sigma, log-log, median and 5-95 % band."""
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    s = summary["sigma_mm"].to_numpy()
    for column, label in (("largest_slack_force_N", "largest slack force (N)"),
                          ("largest_slack_moment_Nmm", "largest slack moment (N mm)")):
        positive = lambda q, column=column: summary[f"{column}_q{q}"].where(summary[f"{column}_q{q}"] > 0)  # noqa: E731  log axis
        ax.fill_between(s, positive("05"), positive("95"), alpha=0.25)
        ax.plot(s, positive("50"), marker="o", label=label + ", median, 5-95 % (zeros not drawn)")
    ax.axhline(tolerance_N, color="k", lw=0.8, ls=":", label="force tolerance (N)")
    ax.set(xscale="log", yscale="log", xlabel="sigma (mm)", ylabel="slack", title="slack of the deformed LP")
    ax.legend(fontsize=7)
    return fig


def forces_figure(frame: pd.DataFrame):
    """Box plots of each muscle group's force deviation from the truth, one panel per sigma."""
    import matplotlib.pyplot as plt
    groups = group_names(frame)
    sigmas = sorted(frame["sigma_mm"].unique())
    ncols = min(5, len(sigmas))
    nrows = -(-len(sigmas) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.2 * ncols, 3.6 * nrows), squeeze=False)
    for ax in axes.flat[len(sigmas):]:
        ax.set_visible(False)
    short = [g.replace("iliocostalis_", "ilio_").replace("quadratus_", "quadr_").replace("internal_", "int_")
             for g in groups]
    for ax, sigma in zip(axes.flat, sigmas):
        part = frame[frame["sigma_mm"] == sigma]
        ax.boxplot([part[f"force_error_{g}_N"].dropna().to_numpy() for g in groups], showfliers=False)
        ax.set_xticks(range(1, len(groups) + 1), short, rotation=70, fontsize=7)
        ax.set_title(f"sigma {sigma:g} mm", fontsize=9)
        ax.axhline(0.0, color="grey", lw=0.8)
    for row in axes:
        row[0].set_ylabel("group force - truth (N)")
    fig.suptitle("strand-force deviation by muscle group")
    return fig


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    from spinal.output import write_atomic
    fig.tight_layout()
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=110))
    plt.close(fig)
    return path
