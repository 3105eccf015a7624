"""Execution of a sensitivity study: seeds, chunks, workers, streamed Parquet parts, resume.

The science of a trial lives elsewhere (``spinal.study``); this module runs any
picklable ``trial_chunk(spec, sigma_mm, trials, seeds) -> list[dict]`` over
sigmas x trials and keeps the results safe:

- per-trial seeds are ``SeedSequence(seed, spawn_key=(sigma_index, trial))``,
  so a trial's result depends only on (seed, sigma, trial), never on the
  number of workers or the order of completion;
- trials run in chunks (a Dask task costs about 2 ms here), each chunk's rows
  written atomically as one Parquet part ``DIR/parts/s<sigma>-t<first>.parquet``;
- a study started again in the same folder skips the parts that exist, so a
  killed study resumes where it stopped and every trial appears exactly once;
- ``DIR/study.json`` records what the study is; a folder holding a different
  study is refused.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import MISSING, asdict, dataclass, fields
from pathlib import Path

import numpy as np
import pandas as pd

from spinal.errors import InputError
from spinal.output import check_output_folder, claim_folder, remove_stale, write_atomic, write_text_atomic
from spinal.tables import not_utf8

SCHEDULER_TIMEOUT_S = 5.0


@dataclass(frozen=True)
class StudyPlan:
    """What a study is: everything that decides its results (and nothing that does not)."""

    sigmas_mm: tuple[float, ...]
    trials: int
    seed: int
    noise_on: str
    chunk: int
    config: str            # identity of the model configuration (path and content hash)
    reconcile: bool = False   # every trial also reconciled (spinal study --reconcile)

    def chunks(self) -> list[tuple[int, int, int]]:
        """(sigma index, first trial, stop trial) of every chunk."""
        return [(s, first, min(first + self.chunk, self.trials))
                for s in range(len(self.sigmas_mm)) for first in range(0, self.trials, self.chunk)]


PLAN_DEFAULTS = {f.name: f.default for f in fields(StudyPlan) if f.default is not MISSING}


def trial_seed_sequences(seed: int, sigma_index: int, first: int, stop: int) -> list[np.random.SeedSequence]:
    """Independent seed sequences of trials first..stop-1 at one sigma."""
    return [np.random.SeedSequence(seed, spawn_key=(sigma_index, t)) for t in range(first, stop)]


def part_path(folder: Path, sigma_index: int, first: int) -> Path:
    return folder / "parts" / f"s{sigma_index:03d}-t{first:07d}.parquet"


def read_state(path: Path, kind: type):
    """A study's own JSON state file (study.json: an object, timings.json: a list); one line naming it if damaged."""
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise not_utf8(path, exc) from None
    except json.JSONDecodeError as exc:
        raise InputError(path, f"not valid JSON ({exc.msg}, column {exc.colno})", line=exc.lineno,
                         expected="the study's own state file; remove it (timings.json) or the folder") from None
    if not isinstance(value, kind):
        raise InputError(path, "wrong content", line=1, expected="a JSON " + ("object" if kind is dict else "list"),
                         found=type(value).__name__)
    return value


def check_folder(folder: Path, plan: StudyPlan) -> None:
    """Create the study folder, or check it holds this same study; refuse a different one or any other folder.

    A folder is used when it is new, empty or an earlier study (its marker, spinal.output); the parts
    of chunks a killed study was writing are removed.
    """
    check_output_folder(folder, "study")
    manifest = folder / "study.json"
    if manifest.exists():
        # a manifest written before a key with a default existed holds that default
        earlier = PLAN_DEFAULTS | read_state(manifest, dict)
        remove_stale(folder / "parts", "*.tmp-*", "tmp")
        if earlier != asdict(plan) | {"sigmas_mm": list(plan.sigmas_mm)}:
            differs = [k for k in earlier if earlier.get(k) != (list(plan.sigmas_mm) if k == "sigmas_mm"
                                                                else asdict(plan).get(k))]
            # "config" is a content hash of everything else that decides the results
            inputs = (" (config: the configuration file and its content, the subject's files, --truth, "
                      "--final-step, --tolerance and the reconciliation's options: --max-iterations, "
                      "--gross-error-sd, --se-samples, [reconcile])" if "config" in differs else "")
            raise InputError(manifest, "the output folder holds a different study", key=",".join(differs),
                             expected="the same sigmas, trials, seed, noise, config and --reconcile" + inputs
                                      + ", or a new --out folder")
        return
    claim_folder(folder, "study")
    (folder / "parts").mkdir(exist_ok=True)
    write_text_atomic(manifest, json.dumps(asdict(plan) | {"sigmas_mm": list(plan.sigmas_mm)}, indent=2))


def write_part(path: Path, rows: list[dict]) -> None:
    """Write one chunk's rows atomically (temporary name, then rename; nothing left on failure)."""
    # a killed study's temporaries are removed when it resumes
    write_atomic(path, lambda tmp: pd.DataFrame(rows).to_parquet(tmp, index=False))


def pending_chunks(folder: Path, plan: StudyPlan) -> list[tuple[int, int, int]]:
    """Chunks whose part file does not exist yet."""
    return [c for c in plan.chunks() if not part_path(folder, c[0], c[1]).exists()]


def run_chunk(trial_chunk: Callable, spec, plan: StudyPlan, chunk: tuple[int, int, int]) -> tuple[tuple, list[dict]]:
    """Run one chunk in a worker; rows carry sigma_mm and trial first."""
    s, first, stop = chunk
    seeds = trial_seed_sequences(plan.seed, s, first, stop)
    rows = trial_chunk(spec, plan.sigmas_mm[s], range(first, stop), seeds)
    return chunk, rows


def connect_scheduler(address: str):
    """A Dask client for an existing scheduler; fails within SCHEDULER_TIMEOUT_S with a one-line error."""
    from distributed import Client
    try:
        return Client(address, timeout=f"{SCHEDULER_TIMEOUT_S}s")
    except (OSError, TimeoutError) as exc:
        raise InputError(None, f"cannot reach the Dask scheduler at {address} within {SCHEDULER_TIMEOUT_S:g} s "
                         f"({type(exc).__name__})", key="--scheduler") from None


def executor_results(trial_chunk, spec, plan, chunks, workers: int, scheduler: str | None,
                     dask_local: bool) -> Iterable[tuple[tuple, list[dict]]]:
    """Yield (chunk, rows) as chunks complete, serially, in local processes or on Dask.

    Never more local workers than chunks: a process per pending chunk at most.
    """
    workers = max(1, min(workers, len(chunks)))
    if scheduler or dask_local:
        from distributed import Client, LocalCluster
        from distributed import as_completed as dask_completed
        cluster = None
        if scheduler:
            client = connect_scheduler(scheduler)
        else:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                                   host="127.0.0.1")
            client = Client(cluster)
        try:
            spec_future = client.scatter(spec, broadcast=True)
            futures = [client.submit(run_chunk, trial_chunk, spec_future, plan, c, pure=False) for c in chunks]
            for future in dask_completed(futures):
                yield future.result()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    elif workers <= 1:
        for c in chunks:
            yield run_chunk(trial_chunk, spec, plan, c)
    else:
        pool = ProcessPoolExecutor(max_workers=workers)
        try:
            futures = [pool.submit(run_chunk, trial_chunk, spec, plan, c) for c in chunks]
            for future in as_completed(futures):
                yield future.result()
        except BaseException:       # a failed chunk or an interrupt: do not run the rest first
            pool.shutdown(wait=True, cancel_futures=True)
            raise
        pool.shutdown(wait=True)


def execute(folder: Path, plan: StudyPlan, trial_chunk: Callable, spec, *, workers: int = 1,
            scheduler: str | None = None, dask_local: bool = False, progress: bool = True) -> dict:
    """Run every pending chunk, streaming parts to ``folder``; returns timing figures."""
    check_folder(folder, plan)
    chunks = pending_chunks(folder, plan)
    total = len(chunks) and sum(stop - first for _, first, stop in chunks)
    from tqdm import tqdm
    bar = tqdm(total=total, unit="trial", disable=not progress, desc="study", smoothing=0.1)
    start = time.perf_counter()
    done = 0
    for (s, first, stop), rows in executor_results(trial_chunk, spec, plan, chunks, workers, scheduler, dask_local):
        write_part(part_path(folder, s, first), rows)
        done += stop - first
        bar.update(stop - first)
    bar.close()
    elapsed = time.perf_counter() - start
    return {"trials_run": done, "elapsed_s": elapsed, "trials_per_s": done / elapsed if elapsed > 0 else math.nan,
            "workers": workers, "executor": "dask" if (scheduler or dask_local) else
            ("serial" if workers <= 1 else "processes")}


def collect(folder: Path) -> pd.DataFrame:
    """All trial rows of a study folder, sorted by sigma and trial."""
    parts = sorted((folder / "parts").glob("s*.parquet"))   # not the hidden temporaries of a killed writer
    if not parts:
        return pd.DataFrame()
    frame = pd.concat([read_part(p) for p in parts], ignore_index=True)
    return frame.sort_values(["sigma_mm", "trial"], kind="stable").reset_index(drop=True)


def read_part(path: Path) -> pd.DataFrame:
    """One Parquet part; a damaged one is named (removing it makes the study run its trials again)."""
    try:
        return pd.read_parquet(path)
    except (ValueError, OSError) as exc:
        raise InputError(path, f"not a readable Parquet part ({type(exc).__name__})",
                         expected="a part written by this study; remove it to run its trials again") from None


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % by default)."""
    if n == 0:
        return (math.nan, math.nan)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def threshold_sigma(sigmas_mm: np.ndarray, feasible_fraction: np.ndarray, level: float = 0.5) -> float:
    """Sigma at which the feasible fraction crosses ``level``, interpolated in log sigma; NaN if it never does."""
    order = np.argsort(sigmas_mm)
    s, f = np.log(np.asarray(sigmas_mm, dtype=float)[order]), np.asarray(feasible_fraction, dtype=float)[order]
    for i in range(len(s) - 1):
        if (f[i] - level) * (f[i + 1] - level) <= 0 and f[i] != f[i + 1]:
            t = (f[i] - level) / (f[i] - f[i + 1])
            return float(np.exp(s[i] + t * (s[i + 1] - s[i])))
    return math.nan
