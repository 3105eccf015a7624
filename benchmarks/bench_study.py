"""Benchmark: complete-model trials of a sensitivity study on the sample subject (issue 8).

Ours: ``spinal.study.trial_chunk`` (one batched pose fit per chunk, one CompleteModel per worker
with a pinned warm HiGHS basis per LP, no tables) run by ``spinal.study_exec.execute`` serially and
with 2 local worker processes. Per-stage time of one trial and the share inside HiGHS (the
``HighsSolver.solve`` calls: pass model + simplex + read solution).
Baseline (naive chain): each trial rebuilds the model, makes its noisy landmarks and fits its poses
in Python loops over landmarks, steps and bodies, and solves both LPs with a cold
``scipy.optimize.linprog(method="highs")``.
Truth: postures/consistent_small.csv (the study default); noise on the 3-D landmarks, sigma 0.1 mm and 4 mm.
Run: .venv/bin/python -m benchmarks.bench_study
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.optimize import linprog

from geometry.pose import fit_poses
from solve.lp.highs import HighsSolver, Solution
from solve.sensitivity import StudyModel
from spinal.config import load_config
from spinal.study import (
    build_spec,
    chain_metrics,
    fit_trials,
    geometry_metrics,
    measure,
    start_basis,
    trial_chunk,
    worker_context,
)
from spinal.study_exec import StudyPlan, execute, trial_seed_sequences

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "boy11"
SIGMAS = (0.1, 4.0)


class ColdLinprog:
    """The HighsSolver interface on scipy.optimize.linprog, cold every time."""

    def solve(self, lp, *, names=False):
        a = lp.matrix.tocsr()
        eq = lp.row_lower == lp.row_upper
        up, low = ~eq & np.isfinite(lp.row_upper), ~eq & np.isfinite(lp.row_lower)
        import scipy.sparse as sp
        a_ub = sp.vstack([a[up], -a[low]])
        b_ub = np.concatenate([lp.row_upper[up], -lp.row_lower[low]])
        bounds = np.column_stack([np.where(np.isfinite(lp.col_lower), lp.col_lower, None),
                                  np.where(np.isfinite(lp.col_upper), lp.col_upper, None)])
        res = linprog(lp.cost, A_ub=a_ub, b_ub=b_ub, A_eq=a[eq], b_eq=lp.row_lower[eq], bounds=bounds, method="highs")
        if res.status != 0:
            n, m = lp.shape[1], lp.shape[0]
            return Solution("infeasible", np.nan, np.full(n, np.nan), np.full(m, np.nan), np.full(m, np.nan),
                            np.full(n, np.nan))
        return Solution("optimal", float(res.fun), res.x, a @ res.x, np.zeros(lp.shape[0]), np.zeros(lp.shape[1]),
                        int(res.nit))


def naive_trial(spec, sigma, seed):
    """One trial rebuilt from nothing, loops over landmarks/steps/bodies, cold linprog."""
    t = spec.tables
    model = StudyModel(t["bodies"], t["landmarks"], t["muscles"], t["couplings"], t["elements"], t["discs"],
                       spec.settings)
    model.upright_solver = model.deformed_solver = model.lp.solver = ColdLinprog()
    rng = np.random.default_rng(seed)
    body_of = model.landmark_body
    steps, bodies = spec.truth_positions.shape[:2]
    positions, rotations = spec.truth_positions.copy(), spec.truth_rotations.copy()
    ground = {i for i, k in enumerate(t["bodies"]["kind"]) if k in ("sacrum", "pelvis")}
    for s in range(steps):
        measured = np.empty((len(body_of), 3))
        for i in range(len(body_of)):
            b = body_of[i]
            exact = spec.truth_rotations[s, b] @ model.local[i] + spec.truth_positions[s, b]
            measured[i] = exact + sigma * rng.standard_normal(3)
        for b in range(bodies):
            if b in ground:
                continue
            mine = [i for i in range(len(body_of)) if body_of[i] == b]
            fit = fit_poses(model.local[mine], measured[mine])
            positions[s, b], rotations[s, b] = fit.translation, fit.rotation
    return model.run(positions, rotations, tables=False)


class TimedSolver(HighsSolver):
    """Adds up the wall time of its solves."""
    spent = 0.0

    def __init__(self, inner):
        self.inner = inner

    def solve(self, lp, *, names=False):
        start = time.perf_counter()
        out = self.inner.solve(lp, names=names)
        TimedSolver.spent += time.perf_counter() - start
        return out


def stage_times(spec, n=60):
    """Median time per stage of one trial (ms) and the share inside HiGHS, over n trials at sigma 0.1."""
    ctx = worker_context(spec)
    start_basis(ctx, 0.1)                       # as trial_chunk does
    model = ctx.model
    model.upright_solver, model.deformed_solver = TimedSolver(model.upright_solver), TimedSolver(model.deformed_solver)
    model.lp.solver = model.deformed_solver
    seeds = trial_seed_sequences(1, 0, 0, n)
    clock = time.perf_counter
    t0 = clock()
    measured, cov = measure(ctx, 0.1, seeds)
    t1 = clock()
    P, R, _ = fit_trials(ctx, measured, cov)
    t2 = clock()
    geometry_metrics(ctx, measured, P, R)
    t3 = clock()
    parts = {"upright LP": [], "structural": [], "deformed LP (+ known reactions)": [], "metrics": [], "HiGHS": []}
    for i in range(n):
        TimedSolver.spent = 0.0
        a = clock()
        model.solve_upright(P[i, 0], R[i, 0], tables=False)
        b = clock()
        model.structural(P[i], R[i])
        TimedSolver.spent = 0.0                 # HiGHS time of model.run only (its two LPs)
        c = clock()
        result = model.run(P[i], R[i], tables=False)
        d = clock()
        highs_deformed = TimedSolver.spent
        chain_metrics(ctx, result)
        e = clock()
        parts["upright LP"].append(b - a)
        parts["structural"].append(c - b)
        parts["deformed LP (+ known reactions)"].append((d - c) - (b - a) - (c - b))
        parts["metrics"].append(e - d)
        parts["HiGHS"].append(highs_deformed)   # both LPs of model.run
    per = {"noise (batched)": (t1 - t0) / n, "pose fits (batched)": (t2 - t1) / n, "geometry metrics": (t3 - t2) / n}
    per |= {k: float(np.median(v)) for k, v in parts.items()}
    model.upright_solver, model.deformed_solver = model.upright_solver.inner, model.deformed_solver.inner
    model.lp.solver = model.deformed_solver
    return per


def throughput(spec, workers, trials, dask=False):
    plan = StudyPlan(SIGMAS, trials, 1, "landmarks", 20, "bench")
    with tempfile.TemporaryDirectory() as folder:
        out = execute(Path(folder), plan, trial_chunk, spec, workers=workers, dask_local=dask, progress=False)
    return out["trials_per_s"]


def main():
    spec = build_spec(load_config(SAMPLE / "run.toml"), SAMPLE / "postures" / "consistent_small.csv", None,
                      "landmarks")
    worker_context(spec)
    per = stage_times(spec)
    total = sum(v for k, v in per.items() if k != "HiGHS")
    print("time per stage of one trial (median, ms):")
    for k, v in per.items():
        if k != "HiGHS":
            print(f"  {k:34s} {1000 * v:7.2f}")
    print(f"  {'total':34s} {1000 * total:7.2f}")
    print(f"inside HiGHS (both LPs): {1000 * per['HiGHS']:.2f} ms = {100 * per['HiGHS'] / total:.0f} % of a trial; "
          f"outside {100 * (1 - per['HiGHS'] / total):.0f} %")
    n_naive = 20
    start = time.perf_counter()
    for i in range(n_naive):
        naive_trial(spec, 0.1, i)
    naive = (time.perf_counter() - start) / n_naive
    serial = throughput(spec, 1, 100)
    pool = throughput(spec, 2, 200)
    print(f"throughput, 2 sigmas x trials, chunks of 20, landmarks noise: serial {serial:.1f} trials/s, "
          f"2 local workers {pool:.1f} trials/s (x{pool / serial:.2f}; target >= 150)")
    print(f"naive chain: {1000 * naive:.1f} ms/trial = {1 / naive:.1f} trials/s; ours serial is x{serial * naive:.1f}, "
          f"2 workers x{pool * naive:.1f}")


if __name__ == "__main__":
    main()
