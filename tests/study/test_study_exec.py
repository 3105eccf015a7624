"""Study execution: reproducible per-trial seeds across executors, resume, refusal, intervals."""

import json

import cloudpickle
import numpy as np
import pandas as pd
import pytest

from spinal.errors import InputError
from spinal.study_exec import (
    SCHEDULER_TIMEOUT_S,
    StudyPlan,
    collect,
    execute,
    part_path,
    pending_chunks,
    threshold_sigma,
    wilson_interval,
)
from tests.study import toy_trials

cloudpickle.register_pickle_by_value(toy_trials)   # Dask workers cannot import the tests folder
SPEC = {"n": 20, "tol": 1.0}


def plan(**kw):
    base = dict(sigmas_mm=(0.1, 0.3, 1.0), trials=40, seed=7, noise_on="landmarks", chunk=8, config="toy")
    return StudyPlan(**(base | kw))


def run(folder, **kw):
    execute(folder, plan(), toy_trials.toy_chunk, SPEC, progress=False, **kw)
    return collect(folder)


def test_results_identical_serial_and_processes(tmp_path):
    # the Dask LocalCluster is tested once, with the real trials (test_study_trials.py)
    serial = run(tmp_path / "a")
    pool = run(tmp_path / "b", workers=2)
    assert len(serial) == 120 and serial["trial"].tolist()[:3] == [0, 1, 2]
    pd.testing.assert_frame_equal(serial, pool)


def test_killed_study_resumes_with_every_trial_once(tmp_path):
    folder = tmp_path / "s"
    full = run(tmp_path / "ref")
    p = plan()
    execute(folder, p, toy_trials.toy_chunk, SPEC, progress=False)
    for s, first, _ in p.chunks()[7:]:            # as if killed after 7 of 15 chunks
        part_path(folder, s, first).unlink()
    assert len(pending_chunks(folder, p)) == 8
    again = run(folder)
    assert len(again) == 120 and not again.duplicated(["sigma_mm", "trial"]).any()
    pd.testing.assert_frame_equal(full, again)


def test_folder_with_a_different_study_is_refused(tmp_path):
    run(tmp_path / "s")
    with pytest.raises(InputError, match="different study"):
        execute(tmp_path / "s", plan(seed=8), toy_trials.toy_chunk, SPEC, progress=False)


def test_a_manifest_from_before_the_reconcile_key_resumes_as_without_it(tmp_path):
    folder = tmp_path / "s"
    full = run(folder)
    manifest = folder / "study.json"
    earlier = json.loads(manifest.read_text())
    manifest.write_text(json.dumps({k: v for k, v in earlier.items() if k != "reconcile"}))
    pd.testing.assert_frame_equal(run(folder), full)                  # the same study: resumes
    with pytest.raises(InputError, match="different study.*reconcile"):
        execute(folder, plan(reconcile=True), toy_trials.toy_chunk, SPEC, progress=False)


def test_unreachable_scheduler_is_refused_naming_the_timeout(tmp_path):
    # the time it takes is a figure of benchmarks/bench_study_scheduler.py, not a test
    with pytest.raises(InputError, match=f"cannot reach the Dask scheduler .* within {SCHEDULER_TIMEOUT_S:g} s"):
        execute(tmp_path / "s", plan(), toy_trials.toy_chunk, SPEC, progress=False, scheduler="tcp://127.0.0.1:9")
    assert not (tmp_path / "s" / "trials.parquet").exists()


def test_wilson_interval():
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-4) and hi == pytest.approx(0.5962, abs=1e-4)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)
    assert wilson_interval(0, 10)[1] == pytest.approx(0.2775, abs=1e-4)


def test_threshold_sigma_interpolates_in_log_sigma():
    assert threshold_sigma(np.array([0.1, 1.0]), np.array([1.0, 0.0])) == pytest.approx(np.sqrt(0.1))
    assert np.isnan(threshold_sigma(np.array([0.1, 1.0]), np.array([1.0, 0.9])))
