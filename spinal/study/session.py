"""A whole study from a run configuration: build the spec, execute the pending trials, finish."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path

from solve.reconcile import ReconcileOptions
from spinal.config import load_config
from spinal.errors import InputError
from spinal.reconciliation import reconcile_options
from spinal.study.finish import append_timings, finish_study
from spinal.study.spec import DEFAULT_CHUNK, DEFAULT_TOLERANCE, DEFAULT_TRUTH, build_spec
from spinal.study.trials import trial_chunk
from spinal.study_exec import StudyPlan, connect_scheduler, execute


@dataclass(frozen=True)
class Execution:
    """How the trials run: local worker processes, a Dask LocalCluster or an existing scheduler."""

    workers: int = 1
    scheduler: str | None = None
    dask: bool = False
    chunk: int = DEFAULT_CHUNK
    progress: bool = True


@dataclass(frozen=True)
class Reconcile:
    """``--reconcile`` and its overrides of the configuration's [reconcile] section (None: as there).

    se_samples : perturbed-data reconciliations per trial for the sampled group-force SEs (count;
        ``--se-samples``). Not the configuration's: the study measures the spread over its own
        trials, so by default (0) it does not pay se_samples more reconciliations per trial and its
        SE columns are the linearised ones; with N >= 2 they are sampled as well, and the report sets
        both against the spread of the trials (:func:`spinal.study.summary.se_calibration`).
    """

    enabled: bool = False
    gross_error_sd: float | None = None
    max_iterations: int | None = None
    se_samples: int = 0

    def options(self, config) -> ReconcileOptions | None:
        """The reconciliation's options ([reconcile] of the run configuration, or defaults), None when off."""
        if not self.enabled:
            return None
        options = reconcile_options(config.reconcile, self.gross_error_sd, self.max_iterations)
        return replace(options, se_samples=self.se_samples)


def run_study(config_path: str | Path, out: Path, sigmas_mm, trials: int, *, noise_on: str = "landmarks",
              seed: int = 0, truth: Path | None = None, final_step: int | None = None,
              tolerance: float = DEFAULT_TOLERANCE, execution: Execution = Execution(),
              reconcile: Reconcile = Reconcile()) -> tuple[dict, dict]:
    """Run (or resume) a study into ``out``; returns (this session's timing figures, summary.json's content).

    truth : posture file of the truth (default SUBJECT/postures/consistent_small.csv); sigmas_mm in mm.
    reconcile : also reconcile every trial (a different study from the same one without)
    """
    config = load_config(config_path)
    truth = truth if truth is not None else Path(config.subject.path) / DEFAULT_TRUTH
    if not truth.is_file():
        raise InputError(truth, "truth posture file not found", key="--truth",
                         expected="a posture CSV (e.g. --truth sample_data/boy11/postures/flexion.csv --final-step 1)")
    spec = build_spec(config, truth.resolve(), final_step, noise_on, tolerance, reconcile.options(config))
    if execution.scheduler:                  # fail fast (and before writing anything) on a bad address
        connect_scheduler(execution.scheduler).close()
    plan = StudyPlan(tuple(float(s) for s in sigmas_mm), trials, seed, noise_on, execution.chunk,
                     f"{Path(config_path).resolve()}#{spec.key}", reconcile.enabled)
    timing = execute(out, plan, trial_chunk, spec, workers=execution.workers, scheduler=execution.scheduler,
                     dask_local=execution.dask, progress=execution.progress)
    append_timings(out / "timings.json", timing | {"finished_unix_s": time.time()})
    return timing, finish_study(out, spec, plan)
