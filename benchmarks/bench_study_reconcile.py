"""Benchmark: throughput of ``spinal study --reconcile`` on the sample subject (issue 15, item 4).

Ours: ``spinal.study.trial_chunk`` with every trial also reconciled (``spec.reconcile``, the
options of the sample's [reconcile] section), run by ``spinal.study_exec.execute`` serially and
with 2 local worker processes. Baseline: the same study without reconciliation (the slack LP
only), 2 workers. Prints trials/s of each and the ratios, the issue's target (5 trials/s with 2
workers), and the share of the reconciliations that converged.
Truth: postures/consistent_small.csv (the study default); noise on the 3-D landmarks, sigma 0.1 mm.
Run: .venv/bin/python -m benchmarks.bench_study_reconcile
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from spinal.config import load_config
from spinal.study import build_spec, trial_chunk
from spinal.study.session import Reconcile
from spinal.study_exec import StudyPlan, collect, execute

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "boy11"
SIGMA_MM = 0.1
TRIALS = 40               # per run with 2 workers: 8 chunks of 5 (half of them serially)


def throughput(spec, workers: int, trials: int, reconcile: bool, chunk: int = 5) -> tuple[float, float]:
    """(trials per second, fraction of reconciliations converged) of one study run."""
    plan = StudyPlan((SIGMA_MM,), trials, 1, "landmarks", chunk, "bench", reconcile)
    with tempfile.TemporaryDirectory() as folder:
        out = execute(Path(folder), plan, trial_chunk, spec, workers=workers, progress=False)
        frame = collect(Path(folder))
    converged = float(frame["reconciled_converged"].mean()) if reconcile else float("nan")
    return out["trials_per_s"], converged


def main():
    config = load_config(SAMPLE / "run.toml")
    truth = SAMPLE / "postures" / "consistent_small.csv"
    plain = build_spec(config, truth, None, "landmarks")
    reconciled = build_spec(config, truth, None, "landmarks", reconcile=Reconcile(True).options(config))
    slack_only, _ = throughput(plain, 2, 200, False, chunk=20)      # bench_study's chunks
    serial, _ = throughput(reconciled, 1, TRIALS // 2, True)
    pool, converged = throughput(reconciled, 2, TRIALS, True)
    print(f"spinal study --reconcile, sigma {SIGMA_MM:g} mm, landmarks noise: serial {serial:.3f} trials/s, "
          f"2 local workers {pool:.3f} trials/s (x{pool / serial:.2f}; target >= 5); "
          f"{100 * converged:.0f} % of {TRIALS} reconciliations converged")
    print(f"the same study without --reconcile, 2 workers: {slack_only:.1f} trials/s; "
          f"--reconcile costs x{slack_only / pool:.0f}")


if __name__ == "__main__":
    main()
