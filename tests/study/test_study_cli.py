"""``spinal study``: outputs (report, figures, recording, timings), malformed options, kill and resume."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from spinal.cli import main
from spinal.study_exec import SCHEDULER_TIMEOUT_S
from tests.study.study_helpers import CONFIG, FLEXION, bar_values, still_posture

BASE = ["study", str(CONFIG), "--truth", str(FLEXION), "--final-step", "1", "--no-progress"]


@pytest.fixture(scope="module")
def closing_study(tmp_path_factory):
    """A small study on a truth that closes exactly (step 1 = step 0): 1e-7 mm feasible, 1 mm not."""
    folder = tmp_path_factory.mktemp("study")
    truth = still_posture(folder)
    out = folder / "out"
    argv = ["study", str(CONFIG), "--truth", str(truth), "--sigma-mm", "1e-7", "--sigma-mm", "1e-5",
            "--sigma-mm", "1", "--trials", "4", "--chunk", "2", "--seed", "5", "--no-progress", "--out", str(out)]
    assert main(argv) == 0
    return out


def test_report_answers_with_numbers(closing_study):
    report = (closing_study / "report.md").read_text()
    summary = pd.read_csv(closing_study / "summary.csv")
    assert summary["feasible_fraction"].tolist()[0] == 1.0 and summary["feasible_fraction"].tolist()[-1] == 0.0
    numbers = json.loads((closing_study / "summary.json").read_text())
    assert 1e-7 < numbers["threshold_sigma_mm"] < 1.0
    assert f"sigma = {numbers['threshold_sigma_mm']:.3g} mm" in report
    assert "sigma 0.1 mm: not in this study" in report and "| 1e-07 | 4/4 | 1.000 [0.510, 1.000]" in report
    # the main outcome: muscle-force errors per sigma and the accuracy the group forces need
    assert "## Answer: how well the muscle forces are known" in report and numbers["headline"] in report
    assert "not a limit" in report and "closes within uncertainty" in report
    assert {"force_error_total_pct_q50", "force_error_multifidus_N_q05", "force_error_multifidus_pct_q95",
            "within_10pct_fraction", "within_20pct_low", "closes_95_fraction", "largest_slack_force_BW_q50"} \
        <= set(summary.columns)
    assert summary["within_10pct_fraction"].iloc[0] == 1.0 and summary["within_10pct_fraction"].iloc[-1] < 1.0
    assert set(numbers["accuracy_thresholds"]) == {"within_10pct", "within_20pct"}


def test_trial_table_figures_timings(closing_study):
    trials = pd.read_parquet(closing_study / "trials.parquet")
    assert len(trials) == 12 and not trials.duplicated(["sigma_mm", "trial"]).any()
    assert {"sigma_mm", "trial", "feasible", "landmark_rms_error_mm", "rotation_rms_error_deg",
            "applied_force_rms_error_N", "largest_slack_force_pct", "total_slack_moment_Nmm",
            "force_error_multifidus_N", "objective_deformed", "force_error_multifidus_pct", "force_error_total_N",
            "force_error_total_pct", "group_error_max_rel", "closes_95", "whitened_slack_max",
            "largest_slack_force_BW", "total_slack_force_BW"} <= set(trials.columns)
    for name in ("group_force_error", "feasible_fraction", "slack", "forces"):
        assert (closing_study / "figures" / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    timings = json.loads((closing_study / "timings.json").read_text())
    assert timings[0]["trials_run"] == 12 and timings[0]["trials_per_s"] > 0


def test_recording_holds_every_trial_and_sampled_spines(closing_study):
    from rerun.chunk import RrdReader
    index = {}
    for chunk in RrdReader(str(closing_study / "recording.rrd")).store().stream().to_chunks():
        batch = chunk.to_record_batch()
        if "trial" in batch.schema.names:
            values = batch.column(batch.schema.names.index("trial")).to_pylist()
            index.setdefault(chunk.entity_path, set()).update(values)
    assert index["/study/trials/largest_slack_force_N"] == set(range(12))      # global trial index
    assert index["/study/sigma/feasible_fraction"] == {0, 4, 8}
    assert {0, 1, 2, 4, 8} <= index["/world/landmarks"]
    values = bar_values(closing_study / "recording.rrd")
    summary = pd.read_csv(closing_study / "summary.csv", comment="#")
    np.testing.assert_allclose(values["/study/vs_sigma/feasible_fraction"], summary["feasible_fraction"])
    np.testing.assert_allclose(values["/study/vs_sigma/muscle_force_error"], 100 * summary["group_error_max_rel_q50"])
    assert sum(values["/study/slack_distribution/0"]) == 4                    # the 4 trials of the first sigma
    assert "/world/vertebrae/T7/bone" in values["entities"] and "/world/discs" in values["entities"]


@pytest.mark.parametrize("extra, expected", [
    (["--sigma-mm", "0", "--trials", "3"], "--sigma-mm"),
    (["--sigma-mm", "-1", "--trials", "3"], "--sigma-mm"),
    (["--sigma-mm", "0.1", "--trials", "0"], "--trials"),
    (["--sigma-mm", "0.1", "--trials", "x"], "--trials"),
    (["--sigma-mm", "0.1", "--trials", "3", "--noise-on", "films"], "--noise-on"),
    (["--sigma-mm", "0.1", "--trials", "3", "--workers", "0"], "--workers"),
    (["--sigma-mm", "0.1", "--trials", "3", "--final-step", "9"], "step"),
])
def test_malformed_options_exit_2_with_one_line_and_write_nothing(tmp_path, capsys, extra, expected):
    out = tmp_path / "out"
    status = cli(BASE + extra + ["--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1 and expected in err
    assert not out.exists()


def cli(argv):
    """Exit status of ``spinal ARGV`` (argparse's own errors raise SystemExit)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def test_unreachable_scheduler_exits_2_with_one_line_naming_the_timeout(tmp_path, capsys):
    # how long it takes is measured in benchmarks/bench_study_scheduler.py, not asserted here
    out = tmp_path / "out"
    status = main(BASE + ["--sigma-mm", "0.1", "--trials", "2", "--scheduler", "tcp://127.0.0.1:9", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1 and not out.exists()
    assert f"cannot reach the Dask scheduler at tcp://127.0.0.1:9 within {SCHEDULER_TIMEOUT_S:g} s" in err


def test_folder_holding_a_different_study_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(BASE + ["--sigma-mm", "0.1", "--trials", "2", "--out", str(out)]) == 0
    before = (out / "trials.parquet").read_bytes()
    capsys.readouterr()
    assert main(BASE + ["--sigma-mm", "0.1", "--trials", "2", "--seed", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "different study" in err and "seed" in err
    assert (out / "trials.parquet").read_bytes() == before


def test_killed_study_resumes_with_every_trial_exactly_once(tmp_path):
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "spinal.cli"] + BASE + ["--sigma-mm", "0.05", "--sigma-mm", "1", "--trials", "40",
                                                          "--chunk", "4", "--seed", "2", "--out", str(out)]
    child = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    parts = out / "parts"
    deadline = time.monotonic() + 600          # a guard against a hung child only, not a speed requirement
    while child.poll() is None and time.monotonic() < deadline and (
            not parts.is_dir() or len(list(parts.glob("s*.parquet"))) < 10):
        time.sleep(0.01)
    os.killpg(child.pid, signal.SIGKILL)       # killed about half way (10 of 20 parts)
    child.wait()
    done = len(list(parts.glob("s*.parquet")))           # finished parts, not a killed writer's temporary
    assert 10 <= done < 20 and not (out / "trials.parquet").exists()
    again = subprocess.run(argv, capture_output=True, text=True)
    assert again.returncode == 0, again.stderr[-2000:]
    trials = pd.read_parquet(out / "trials.parquet")
    assert len(trials) == 80 and not trials.duplicated(["sigma_mm", "trial"]).any()
    assert sorted(trials["trial"].unique()) == list(range(40))
    timings = json.loads((out / "timings.json").read_text())
    assert timings[-1]["trials_run"] == 80 - 4 * done      # the second run did only what was missing


@pytest.mark.parametrize("defect, expected", [
    (lambda f: f.drop(columns=["qw"]), "qw"),                                   # a column missing
    (lambda f: f[~((f["step"] == 1) & (f["body"] == "L3"))], "L3"),             # a body missing at step 1
    (lambda f: f.assign(X_mm=f["X_mm"].astype(object).where(f.index != 5, "abc")), "X_mm"),   # not a number
    (lambda f: f[f["step"] == 0], "step"),                                      # no deformed step
])
def test_malformed_truth_file_exit_2_naming_file_and_column(tmp_path, capsys, defect, expected):
    good = pd.read_csv(FLEXION, comment="#")
    path = tmp_path / "truth.csv"
    defect(good[good["step"] <= 1]).to_csv(path, index=False)
    out = tmp_path / "out"
    status = cli(["study", str(CONFIG), "--truth", str(path), "--sigma-mm", "0.1", "--trials", "2", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1 and "truth.csv" in err and expected in err, err
    assert not out.exists()
