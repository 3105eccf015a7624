"""Sensitivity of the complete model to geometric accuracy (thesis ch. 10.4, ch. 11 point 2).

The thesis concluded that its +-4 mm geometry made the complete model infeasible (the deformed
posture's equilibrium did not close with the structural analysis's forces) and that +-0.1 mm
would be needed; it could not test this. A study here does: a known *truth* (a posture file,
steps 0..n, ideally self-consistent so that the chain closes with zero slack on exact geometry)
is measured many times with controlled error, and each measurement goes through the chain.

Modules, by concern:

- :mod:`spinal.study.spec`: what a study is (:class:`StudySpec`, built from a run configuration);
- :mod:`spinal.study.trials`: one chunk of trials (noise, pose fits, the complete model, metrics)
  and the linearised prediction; the solver pieces are in :mod:`solve.sensitivity`;
- :mod:`spinal.study.reconciled`: the reconciled columns of ``--reconcile`` (every trial also
  reconciled, :func:`~spinal.study.trials.reconciled_metrics`);
- :mod:`spinal.study.summary`, :mod:`spinal.study.report`, :mod:`spinal.study.figures`: the
  aggregation per sigma, report.md and the figures;
- :mod:`spinal.study.record`: recording.rrd;
- :mod:`spinal.study.finish`: every result file of a finished study;
- execution (seeds, chunks, workers, resume) is :mod:`spinal.study_exec`.

Departures and choices (docs/study.md): every step of the truth file is measured (no
interpolated steps); no registration of the ground landmarks (the measurement frame is the world
frame, so only the landmark noise enters); the two LPs each keep their own HiGHS object and
every trial starts from a fixed basis (upright: the truth's; deformed: a reference trial's per
sigma, :func:`~spinal.study.trials.start_basis`), so that a trial's result depends only on
(seed, sigma, trial) and not on which trials a worker solved before.
"""

from spinal.study.finish import append_timings, finish_study, study_info
from spinal.study.spec import (
                               DEFAULT_CHUNK,
                               DEFAULT_TOLERANCE,
                               DEFAULT_TRUTH,
                               NOISE_TARGETS,
                               StudySpec,
                               build_spec,
                               content_hash,
                               truth_poses,
)
from spinal.study.summary import accuracy_thresholds, group_names, summarise, threshold
from spinal.study.trials import (
                               TrialContext,
                               build_context,
                               chain_metrics,
                               fit_trials,
                               geometry_metrics,
                               linearised_prediction,
                               measure,
                               sampled_trial,
                               start_basis,
                               trial_chunk,
                               unit_pose_covariance,
                               worker_context,
)

__all__ = ["accuracy_thresholds", "DEFAULT_CHUNK", "DEFAULT_TOLERANCE", "DEFAULT_TRUTH", "NOISE_TARGETS", "StudySpec",
           "TrialContext", "append_timings", "build_context", "build_spec", "chain_metrics", "content_hash",
           "finish_study",
           "fit_trials", "geometry_metrics", "group_names", "linearised_prediction", "measure", "sampled_trial",
           "start_basis", "study_info", "summarise", "threshold", "trial_chunk", "truth_poses",
           "unit_pose_covariance", "worker_context"]
