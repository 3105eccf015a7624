"""The end of a study: collect the trial parts and write every result file of the study folder."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from spinal.output import write_atomic, write_text_atomic
from spinal.study.figures import write_figures
from spinal.study.reconciled import PREFIX as RECONCILED
from spinal.study.record import write_recording
from spinal.study.report import headline, reconciled_headline, report_markdown
from spinal.study.spec import StudySpec
from spinal.study.summary import accuracy_thresholds, summarise, threshold
from spinal.study.trials import TrialContext, closure_half_width, linearised_prediction, worker_context
from spinal.study_exec import collect, read_state


def append_timings(path: Path, session: dict) -> None:
    """Append one execution session's wall-clock figures to timings.json (never to the trial table)."""
    sessions = read_state(path, list) if path.exists() else []
    write_text_atomic(path, json.dumps(sessions + [session], indent=2))


def study_info(ctx: TrialContext, plan, summary, prediction: dict) -> dict:
    """The set-up and scalar results the report, the recording and summary.json share."""
    spec = ctx.spec
    truth_slack = np.abs(ctx.truth.deformed.slack.reshape(-1, 6))
    info = {"truth": spec.truth_label, "noise_on": spec.noise_on, "trials": plan.trials, "seed": plan.seed,
            "tolerance": spec.tolerance, "force_scale_N": ctx.force_scale_N, "moment_scale_Nmm": ctx.moment_scale_Nmm,
            "truth_largest_slack_force_N": float(truth_slack[:, :3].max()),
            "truth_largest_slack_moment_Nmm": float(truth_slack[:, 3:].max()),
            "prediction": prediction, "threshold_sigma_mm": threshold(summary),
            "truth_group_force_N": dict(zip(ctx.group_names, map(float, ctx.truth_group_force_N))),
            "truth_total_force_N": float(ctx.truth_group_force_N.sum()), "body_weight_N": spec.body_weight_N,
            "accuracy_thresholds": accuracy_thresholds(summary), "closure_level": spec.closure_level,
            "closure_box_sd": closure_half_width(ctx)}
    info["truth_feasible"] = bool(info["truth_largest_slack_force_N"] <= spec.tolerance * ctx.force_scale_N
                                  and info["truth_largest_slack_moment_Nmm"] <= spec.tolerance * ctx.moment_scale_Nmm)
    return info


def finish_study(out: Path, spec: StudySpec, plan) -> dict:
    """Collect the parts, write trials.parquet, summary.csv, report.md, figures/, recording.rrd, summary.json."""
    frame = collect(out)
    write_atomic(out / "trials.parquet", lambda p: frame.to_parquet(p, index=False))
    prediction = linearised_prediction(spec)
    summary = summarise(frame, prediction)
    write_atomic(out / "summary.csv", lambda p: summary.to_csv(p, index=False, float_format="%.10g"))
    ctx = worker_context(spec)
    info = study_info(ctx, plan, summary, prediction)
    info["headline"] = headline(summary, info)
    if spec.reconcile is not None:
        info["reconciled_accuracy_thresholds"] = accuracy_thresholds(summary, RECONCILED)
        info["reconciled_headline"] = reconciled_headline(summary, info)
    report = report_markdown(summary, info)
    write_text_atomic(out / "report.md", report)
    write_figures(out / "figures", frame, summary, spec.tolerance * ctx.force_scale_N, info["truth_group_force_N"])
    numbers = info | {"sigmas_mm": list(plan.sigmas_mm),
                      "feasible_fraction": summary["feasible_fraction"].tolist(),
                      "closes_95_fraction": summary["closes_95_fraction"].tolist(),
                      "within_10pct_fraction": summary["within_10pct_fraction"].tolist(),
                      "within_20pct_fraction": summary["within_20pct_fraction"].tolist()}
    if spec.reconcile is not None:
        numbers |= {RECONCILED + name: summary[RECONCILED + name].tolist()
                    for name in ("converged_fraction", "p_below_05_fraction", "within_10pct_fraction",
                                 "within_20pct_fraction", "force_error_total_pct_q50")}
    write_recording(out / "recording.rrd", spec, plan, frame, summary, report, numbers)
    write_text_atomic(out / "summary.json", json.dumps(numbers, indent=2, sort_keys=True))
    return numbers
