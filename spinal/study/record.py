"""recording.rrd of a study (rerun; timeline "trial" = sigma index x trials + trial, a global index)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from spinal.study.spec import StudySpec
from spinal.study.trials import sampled_trial

TRIAL_TIMELINE = "trial"
SAMPLED_TRIALS = 3                 # trials per sigma logged in full to the recording


def global_index(frame: pd.DataFrame, sigmas_mm, trials: int) -> np.ndarray:
    """Global trial index of each row: sigma index x trials + trial."""
    order = {float(s): i for i, s in enumerate(sigmas_mm)}
    return frame["sigma_mm"].map(order).to_numpy(int) * trials + frame["trial"].to_numpy(int)


def write_recording(path: Path, spec: StudySpec, plan, frame: pd.DataFrame, summary: pd.DataFrame,
                    report: str, numbers: dict) -> Path:
    """recording.rrd: every trial's slack and errors, per-sigma summaries, a few trials in full.

    Entities: /study/trials/<metric> (Scalars, every trial), /study/sigma/<metric> (Scalars at the
    first trial of each sigma), /study/vs_sigma/<metric> (BarChart, one bar per sigma at log10 sigma),
    /study/slack_distribution/<sigma index> (BarChart, trials per log10 bin of the largest force slack),
    and for SAMPLED_TRIALS trials per sigma the spine of the final step (/world/landmarks,
    /world/vertebrae/<body> with its solid, /world/discs) and the deformed LP's slack (/lp/deformed/slack);
    /summary holds the report. The file opens on spinal.blueprints.study_blueprint. Written to a
    temporary name and renamed when closed.
    """
    from spinal.blueprints import study_blueprint
    from spinal.output import write_atomic
    from spinal.record import Recorder
    metrics = record_against_sigma_entities(summary, frame)
    labels = [f"{s:g} mm" for s in plan.sigmas_mm]

    def write(tmp: Path) -> None:
        rec = Recorder(tmp, application_id="spinal_study", blueprint=study_blueprint(metrics, labels))
        record_trials(rec, frame, plan)
        record_sigmas(rec, summary, plan)
        record_against_sigma(rec, summary, frame, plan)
        record_sampled_trials(rec, spec, plan)
        rec.summary(report, numbers)
        rec.close()
    return write_atomic(path, write)


def record_trials(rec, frame: pd.DataFrame, plan) -> None:
    """One scalar per trial and metric, sent as columns on the global trial index."""
    import rerun as rr
    index = [rr.TimeColumn(TRIAL_TIMELINE, sequence=global_index(frame, plan.sigmas_mm, plan.trials))]
    for column in ("feasible", "largest_slack_force_N", "largest_slack_moment_Nmm", "applied_force_rms_error_N",
                   "landmark_rms_error_mm", "reconciled_force_error_total_pct", "reconciled_chi2"):
        if column not in frame.columns:            # the reconciled ones: --reconcile only
            continue
        rec.stream.send_columns(f"study/trials/{column}", indexes=index,
                                columns=rr.Scalars.columns(scalars=frame[column].to_numpy(float)))


def record_sigmas(rec, summary: pd.DataFrame, plan) -> None:
    """Per-sigma summaries at the global index of the sigma's first trial."""
    for _, row in summary.iterrows():
        rec.stream.set_time(TRIAL_TIMELINE, sequence=int(plan.sigmas_mm.index(row.sigma_mm) * plan.trials))
        for column in ("sigma_mm", "feasible_fraction", "feasible_low", "feasible_high",
                       "largest_slack_force_N_q50", "applied_force_rms_error_N_mc", "applied_force_rms_error_N_linear"):
            rec.scalar(f"study/sigma/{column}", row[column])


def muscle_force_error(summary: pd.DataFrame, frame: pd.DataFrame) -> tuple[np.ndarray, str]:
    """Per sigma, the median over trials of the largest muscle-group force error (% of the truth's group
    force, ``group_error_max_rel_q50`` of the summary, spinal.study.summary), and what it is.

    Without that column: the RMS over trials of the norm of the group force errors
    (``force_error_<group>_N`` of the trial table), N.
    """
    if "group_error_max_rel_q50" in summary.columns:
        return (100.0 * summary["group_error_max_rel_q50"].to_numpy(float),
                "median largest muscle-group force error (% of the truth's group force)")
    errors = [c for c in frame.columns if c.startswith("force_error_") and c.endswith("_N") and "total" not in c]
    norm = np.sqrt((frame[errors].to_numpy(float) ** 2).sum(axis=1)) if errors else np.full(len(frame), np.nan)
    by_sigma = pd.Series(norm ** 2).groupby(frame["sigma_mm"].to_numpy()).mean() ** 0.5
    return by_sigma.reindex(summary["sigma_mm"].to_numpy()).to_numpy(float), "muscle group force error, RMS (N)"


AGAINST_SIGMA = (("feasible_fraction", "feasible fraction", False),
                 ("largest_slack_force_N_q50", "log10 of the median largest force slack (N)", True),
                 ("within_10pct_fraction", "fraction of trials with every muscle group within 10 % of the truth",
                  False),
                 ("reconciled_within_10pct_fraction", "reconciled: fraction of trials with every muscle group within "
                  "10 % of the truth", False),
                 ("reconciled_converged_fraction", "fraction of trials whose reconciliation converged", False))


def record_against_sigma_entities(summary: pd.DataFrame, frame: pd.DataFrame) -> list[tuple[str, str]]:
    """(entity, view name) of each chart against sigma (spinal.blueprints.study_blueprint)."""
    sigmas = ", ".join(f"{s:g}" for s in summary["sigma_mm"])
    charts = [(entity, f"{name} against log10 sigma (sigma {sigmas} mm)") for entity, name, _ in AGAINST_SIGMA
              if entity in summary.columns]
    return charts + [("muscle_force_error", f"{muscle_force_error(summary, frame)[1]} against log10 sigma")]


def record_against_sigma(rec, summary: pd.DataFrame, frame: pd.DataFrame, plan) -> None:
    """Bars at log10 sigma: feasible fraction, median largest slack, muscle-force error; and per sigma
    the distribution of the largest force slack over trials (counts per log10 N bin, shared bins)."""
    x = np.log10(summary["sigma_mm"].to_numpy(float))
    width = 0.6 * float(np.min(np.diff(np.sort(x)))) if len(x) > 1 else 0.6
    for entity, _, logarithmic in AGAINST_SIGMA:
        if entity not in summary.columns:
            continue
        values = summary[entity].to_numpy(float)
        values = np.log10(np.clip(values, 1e-12, None)) if logarithmic else values
        rec.bars(f"study/vs_sigma/{entity}", values, abscissa=x, widths=width, static=True)
    rec.bars("study/vs_sigma/muscle_force_error", muscle_force_error(summary, frame)[0], abscissa=x, widths=width,
             static=True)
    slack = np.log10(np.clip(frame["largest_slack_force_N"].to_numpy(float), 1e-12, None))
    edges = np.histogram_bin_edges(slack[np.isfinite(slack)], bins=20)
    for i, sigma in enumerate(plan.sigmas_mm):
        counts, _ = np.histogram(slack[frame["sigma_mm"].to_numpy(float) == float(sigma)], bins=edges)
        rec.bars(f"study/slack_distribution/{i}", counts.astype(float), abscissa=0.5 * (edges[1:] + edges[:-1]),
                 widths=0.9 * float(edges[1] - edges[0]), static=True)


def record_sampled_trials(rec, spec: StudySpec, plan) -> None:
    """The first SAMPLED_TRIALS trials of each sigma again, in full: landmarks, poses, solids, discs, slack."""
    from geometry.rotations import matrix_to_quaternion
    from spinal.record_shapes import body_mesh
    from spinal.run_record import body_points, disc_meshes, disc_pairs, name_positions
    from spinal.study_exec import trial_seed_sequences
    names = spec.tables["bodies"]["body"].tolist()
    labels = spec.tables["landmarks"]["landmark"].tolist()
    points = body_points(spec.tables["landmarks"], names)
    pairs = disc_pairs(spec.tables["discs"])
    rec.solids({b: body_mesh(p) for b, p in points.items() if p}, name_positions(points))
    sampled = min(SAMPLED_TRIALS, plan.trials)
    for s, sigma in enumerate(plan.sigmas_mm):
        for trial, seq in zip(range(sampled), trial_seed_sequences(plan.seed, s, 0, sampled)):
            measured, positions, rotations, result = sampled_trial(spec, sigma, seq)
            rec.stream.set_time(TRIAL_TIMELINE, sequence=s * plan.trials + trial)
            rec.landmarks(measured[-1], labels)
            rec.vertebrae(names, positions[-1], matrix_to_quaternion(rotations[-1]))
            rec.discs(disc_meshes(points, pairs, names, positions[-1], rotations[-1]))
            if result.deformed.status == "optimal":
                rec.bars("lp/deformed/slack", result.deformed.slack)
