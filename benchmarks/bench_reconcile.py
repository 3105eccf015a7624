"""Benchmark: data reconciliation (solve.reconcile), semi-analytic derivative against finite differences.

Problem: the small self-consistent truth (postures/consistent_small.csv), its final landmarks with
0.1 mm isotropic noise (seeds 1-5) and that covariance, started from the truth's poses.  Ours: the
semi-analytic derivative (solve.wrench_derivative); baseline: the same iteration with the
forward-difference derivative of solve/consistent.py (one chain evaluation per pose component, as
its sequential LP uses), on seed 1.  Prints the median time of one Jacobian (5 runs), each
reconciliation (time, steps, status, chi-square, bars pinned), the median time and steps of ours
and the ratio against the baseline on the same problem.

    .venv/bin/python -m benchmarks.bench_reconcile
"""

import statistics
import time
from pathlib import Path

import numpy as np

from geometry.rotations import quaternion_to_matrix
from solve.chain import CompleteModel
from solve.consistent import ROTATION_ARM_MM, ConsistencyProblem
from solve.reconcile import ReconcileOptions, reconcile
from solve.wrench_derivative import finite_difference_jacobian, missing_jacobian
from spinal.lp_io import read_poses, step_poses
from spinal.subject import load_subject

ROOT = Path(__file__).resolve().parent.parent
SEEDS = (1, 2, 3, 4, 5)


def truth(subject, step):
    p, q = step_poses(read_poses(ROOT / "sample_data/boy11/postures/consistent_small.csv"), step, subject.bodies)
    return p, quaternion_to_matrix(q)


def median_time(fn, repeat=5):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main():
    subject = load_subject(ROOT / "sample_data/boy11")
    model = CompleteModel.from_subject(subject)
    upright, final = truth(subject, 0), truth(subject, 1)
    problem = ConsistencyProblem(model, 1)
    forces = model.run(*problem.path(*final), tables=False).deformed.strand_force_N
    ours = median_time(lambda: missing_jacobian(problem, *final, forces, ROTATION_ARM_MM))
    base = median_time(lambda: finite_difference_jacobian(problem, *final, forces, ROTATION_ARM_MM), repeat=3)
    print(f"derivative of the missing wrench (102 x 102): semi-analytic {ours * 1e3:.0f} ms, "
          f"finite differences {base * 1e3:.0f} ms, ratio {base / ours:.1f}")
    landmarks = model.geometry(*final).landmark_position
    cov = np.broadcast_to(np.eye(3) * 0.01, (len(landmarks), 3, 3)).copy()
    runs = {"semi_analytic": [], "finite_difference": []}
    for seed in SEEDS:
        noisy = landmarks + np.random.default_rng(seed).normal(0.0, 0.1, landmarks.shape)
        for name in runs if seed == SEEDS[0] else ("semi_analytic",):
            t = time.perf_counter()
            out = reconcile(model, upright, final, noisy, cov, ReconcileOptions(derivative=name))
            runs[name].append((time.perf_counter() - t, len(out.history)))
            chi2 = out.statistics.chi2 if out.statistics else float("nan")
            print(f"reconciliation (seed {seed}), {name}: {runs[name][-1][0]:.2f} s, {len(out.history)} steps, "
                  f"{out.status}, chi2 {chi2:.1f}, residual {out.residual:.1e} of the largest load, "
                  f"{out.pinned_bars} bars pinned")
    ours = statistics.median(t for t, _ in runs["semi_analytic"])
    steps = statistics.median(k for _, k in runs["semi_analytic"])
    base, base_steps = runs["finite_difference"][0]
    same = runs["semi_analytic"][0]
    print(f"ours: median {ours:.2f} s and {steps:.0f} steps over seeds {SEEDS} (target under 0.5 s); "
          f"seed {SEEDS[0]}: finite-difference derivative {base:.2f} s / {base_steps} steps against ours "
          f"{same[0]:.2f} s / {same[1]} steps, ratio {base / same[0]:.1f}")


if __name__ == "__main__":
    main()
