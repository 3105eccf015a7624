"""``spinal study --reconcile``: the flag and its options, the reconciled columns, non-converged trials,
the report, identity and resume, and results independent of the number of workers."""

import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from solve.reconcile import ReconcileOptions
from spinal.cli import build_parser, main
from spinal.config import ReconcileConfig, load_config
from spinal.study import build_spec, trial_chunk
from spinal.study.session import Reconcile
from spinal.study_exec import StudyPlan, collect, execute, trial_seed_sequences
from tests.study.study_helpers import CONFIG, SAMPLE, bar_values

TRUTH = SAMPLE / "postures" / "consistent_small.csv"      # self-consistent: closes with zero slack exactly
BASE = ["study", str(CONFIG), "--truth", str(TRUTH), "--no-progress"]
SIGMAS = (0.03, 0.1)
TRIALS = 3


@pytest.fixture(scope="module")
def reconciled_study(tmp_path_factory):
    """2 sigmas x 3 trials, every trial reconciled (serial)."""
    out = tmp_path_factory.mktemp("reconciled") / "out"
    argv = BASE + ["--sigma-mm", str(SIGMAS[0]), "--sigma-mm", str(SIGMAS[1]), "--trials", str(TRIALS),
                   "--seed", "4", "--chunk", "2", "--reconcile", "--out", str(out)]
    assert main(argv) == 0
    return out, argv


def cli(argv):
    """Exit status of ``spinal ARGV`` (argparse's own errors raise SystemExit)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def test_the_flag_parses_and_is_off_by_default():
    parser = build_parser()
    args = parser.parse_args(BASE + ["--sigma-mm", "0.1", "--trials", "2", "--out", "x"])
    assert args.reconcile is False and args.gross_error_sd is None and args.max_iterations is None
    args = parser.parse_args(BASE + ["--sigma-mm", "0.1", "--trials", "2", "--reconcile", "--max-iterations", "5",
                                     "--gross-error-sd", "3.5", "--out", "x"])
    assert args.reconcile is True and args.max_iterations == 5 and args.gross_error_sd == 3.5


def test_options_come_from_the_reconcile_section_with_the_command_line_over_it():
    config = load_config(CONFIG)
    assert Reconcile(False).options(config) is None
    assert Reconcile(True).options(config) == ReconcileOptions()          # the sample's section holds the defaults
    # its se_samples = 20 is not used: a study measures the spread over its trials (linearised SE columns)
    assert config.reconcile.se_samples == 20 and Reconcile(True).options(config).se_samples == 0
    assert Reconcile(True, se_samples=5).options(config) == ReconcileOptions(se_samples=5)   # --se-samples
    edited = replace(config, reconcile=ReconcileConfig(gross_error_sd=3.0, max_iterations=7, bar_rounds=2, tol=1e-7))
    assert Reconcile(True).options(edited) == ReconcileOptions(gross_error_sd=3.0, max_iterations=7, bar_rounds=2,
                                                               tol=1e-7)
    assert Reconcile(True, 5.0, 9).options(edited) == ReconcileOptions(gross_error_sd=5.0, max_iterations=9,
                                                                       bar_rounds=2, tol=1e-7)


def test_the_se_sampling_keys_are_part_of_the_study_identity_only_when_it_samples():
    """Without sampled SEs the identity is the options' repr without those keys (a study made before
    they existed resumes), tagged with the metric (the upright's error in it), so that trials
    reconciled with the upright exact do not mix in; with them, every SE key counts."""
    from spinal.study.spec import reconcile_identity

    assert reconcile_identity(ReconcileOptions()).decode() == repr(ReconcileOptions()).replace(
        ", se_samples=0, se_seed=0, se_draw_scale=1.0", "") + ", upright=effective"
    assert reconcile_identity(ReconcileOptions(se_seed=3, se_draw_scale=2.0)) == reconcile_identity(
        ReconcileOptions())
    assert reconcile_identity(ReconcileOptions(max_iterations=7)) != reconcile_identity(ReconcileOptions())
    sampled = {reconcile_identity(ReconcileOptions(se_samples=n, se_seed=seed, se_draw_scale=scale))
               for n, seed, scale in ((20, 0, 1.0), (30, 0, 1.0), (20, 3, 1.0), (20, 0, 2.0))}
    assert len(sampled) == 4 and reconcile_identity(ReconcileOptions()) not in sampled


def test_reconciliation_is_part_of_the_study_identity():
    config = load_config(CONFIG)
    keys = {build_spec(config, TRUTH, None, "landmarks", 1e-3, options).key
            for options in (None, ReconcileOptions(), ReconcileOptions(max_iterations=1))}
    assert len(keys) == 3


def test_reconciled_columns_exist_with_sane_values(reconciled_study):
    out, _ = reconciled_study
    trials = pd.read_parquet(out / "trials.parquet")
    assert len(trials) == len(SIGMAS) * TRIALS
    groups = ["multifidus", "semispinalis", "longissimus"]
    names = {"reconciled_force_total_N", "reconciled_force_error_total_N", "reconciled_force_error_total_pct",
             "reconciled_chi2", "reconciled_dof", "reconciled_p_value", "reconciled_converged", "reconciled_steps",
             "reconciled_suspects", "reconciled_status", "reconciled_group_error_max_rel"}
    names |= {f"reconciled_{kind}_{g}_{unit}" for g in groups for kind, unit in
              (("force", "N"), ("force_error", "N"), ("force_error", "pct"), ("se", "N"))}
    assert names <= set(trials.columns)
    assert trials["reconciled_converged"].dtype == bool and (trials["reconciled_steps"] >= 1).all()
    assert trials["reconciled_closing_lp"].dtype == bool
    assert (trials["reconciled_closing_lp"] == trials["reconciled_converged"]).all()   # the criterion's forces
    done = trials[trials["reconciled_converged"]]
    # all 6 converge here (100 of 100 trials of benchmarks/mc_reconcile.py do at 0.1 mm)
    assert len(done) == len(trials), trials["reconciled_status"].tolist()
    assert (done["reconciled_status"] == "converged").all()
    assert (done["reconciled_chi2"] > 0).all() and (done["reconciled_dof"] > 0).all()
    assert done["reconciled_p_value"].between(0, 1).all() and (done["reconciled_suspects"] >= 0).all()
    # the group errors are the slack LP's definition applied to the reconciled forces
    for g in groups:
        truth = done[f"force_{g}_N"] - done[f"force_error_{g}_N"]
        assert np.allclose(done[f"reconciled_force_{g}_N"] - truth, done[f"reconciled_force_error_{g}_N"],
                           rtol=0, atol=1e-9)
    # the main outcome: the slack LP lets the muscles absorb the geometric error (its total +46..+91 % of
    # the 533 N at 0.03 mm, +169..+408 % at 0.1 mm in these trials); the reconciled total stays within
    # +5..+12 % and +9..+15 % (10 trials of seed 0 at 0.1 mm: 5-95 % +7..+23 %). Bounds at about twice
    # the largest measured, and the slack LP at least twice as far off as the reconciliation (3.9x here).
    for sigma, bound_pct in zip(SIGMAS, (25.0, 50.0)):
        part = done[np.isclose(done["sigma_mm"], sigma)]
        assert (part["reconciled_force_error_total_pct"].abs() < bound_pct).all()
        assert (part["force_error_total_pct"].abs() > 2 * part["reconciled_force_error_total_pct"].abs()).all()
    rest = trials[~trials["reconciled_converged"]]
    assert rest[[f"reconciled_force_{g}_N" for g in groups] + ["reconciled_chi2"]].isna().all().all()


def test_report_and_summary_set_reconciled_and_slack_lp_errors_side_by_side(reconciled_study):
    out, _ = reconciled_study
    summary = pd.read_csv(out / "summary.csv")
    report = (out / "report.md").read_text()
    numbers = json.loads((out / "summary.json").read_text())
    for column in ("reconciled_force_error_total_pct_q50", "reconciled_force_error_multifidus_pct_q05",
                   "reconciled_force_error_semispinalis_N_q95", "reconciled_converged_fraction",
                   "reconciled_p_below_05_fraction", "reconciled_within_10pct_fraction",
                   "reconciled_within_20pct_high", "force_error_total_pct_q50"):
        assert column in summary.columns, column
    assert summary["reconciled_converged_fraction"].between(0, 1).all()
    assert set(numbers["reconciled_accuracy_thresholds"]) == {"within_10pct", "within_20pct"}
    assert "## Reconciled against the slack LP" in report and numbers["reconciled_headline"] in report
    assert "multifidus: slack LP / reconciled" in report and "| 0.03 |" in report and "| 0.1 |" in report
    assert (out / "figures" / "reconciled_group_force_error.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    values = bar_values(out / "recording.rrd")
    np.testing.assert_allclose(values["/study/vs_sigma/reconciled_converged_fraction"],
                               summary["reconciled_converged_fraction"])
    assert "/study/trials/reconciled_force_error_total_pct" in values["entities"]


def test_same_trials_with_1_and_2_workers(reconciled_study, tmp_path):
    out, _ = reconciled_study
    plan = json.loads((out / "study.json").read_text())
    plan = StudyPlan(**(plan | {"sigmas_mm": tuple(plan["sigmas_mm"])}))
    config = load_config(CONFIG)
    spec = build_spec(config, TRUTH.resolve(), None, "landmarks", 1e-3, Reconcile(True).options(config))
    execute(tmp_path / "pool", plan, trial_chunk, spec, workers=2, progress=False)
    serial = collect(out).to_parquet(index=False)
    assert collect(tmp_path / "pool").to_parquet(index=False) == serial


def test_a_finished_study_resumes_only_with_the_same_flag(reconciled_study, capsys):
    out, argv = reconciled_study
    before = (out / "trials.parquet").read_bytes()
    assert main(argv) == 0                                           # resumes: nothing left to run
    assert json.loads((out / "timings.json").read_text())[-1]["trials_run"] == 0
    capsys.readouterr()
    without = [a for a in argv if a != "--reconcile"]
    assert cli(without) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "different study" in err and "reconcile" in err
    assert (out / "trials.parquet").read_bytes() == before


def test_a_reconciliation_that_does_not_converge_is_a_row_with_nan_forces(tmp_path):
    out = tmp_path / "out"
    argv = BASE + ["--sigma-mm", "0.05", "--trials", "2", "--reconcile", "--max-iterations", "1", "--out", str(out)]
    assert main(argv) == 0
    trials = pd.read_parquet(out / "trials.parquet")
    assert not trials["reconciled_converged"].any()
    assert set(trials["reconciled_status"]) <= {"max_iterations", "stalled"}
    assert (trials["reconciled_steps"] <= 1).all()
    assert not trials["reconciled_closing_lp"].any()                # no closing LP without convergence
    reconciled = [c for c in trials.columns if c.startswith("reconciled_force") or c.startswith("reconciled_se_")]
    assert trials[reconciled + ["reconciled_chi2", "reconciled_dof", "reconciled_p_value"]].isna().all().all()
    assert trials["force_total_N"].notna().all()                    # the slack LP's columns are unaffected
    summary = pd.read_csv(out / "summary.csv")
    assert summary["reconciled_converged_fraction"].tolist() == [0.0]
    assert summary["reconciled_within_10pct_fraction"].tolist() == [0.0]   # no forces: not within
    report = (out / "report.md").read_text()
    assert "| 0.05 | 0.00 [0.00, 0.66]" in report and "at SD 0.05 mm no reconciliation converged" in report


def test_direct_options_reach_every_trial():
    config = load_config(CONFIG)
    spec = build_spec(config, TRUTH, None, "landmarks", 1e-3, ReconcileOptions(max_iterations=1))
    rows = trial_chunk(spec, 0.05, range(1), trial_seed_sequences(0, 0, 0, 1))
    assert rows[0]["reconciled_converged"] is False and rows[0]["reconciled_steps"] <= 1


@pytest.mark.parametrize("extra, expected", [
    (["--reconcile", "--gross-error-sd", "0"], "--gross-error-sd"),
    (["--reconcile", "--gross-error-sd", "nan"], "--gross-error-sd"),
    (["--reconcile", "--gross-error-sd", "1e9"], "--gross-error-sd"),
    (["--reconcile", "--gross-error-sd", "x"], "--gross-error-sd"),
    (["--reconcile", "--max-iterations", "0"], "--max-iterations"),
    (["--reconcile", "--max-iterations", "1.5"], "--max-iterations"),
    (["--reconcile", "--max-iterations", "1000000000"], "--max-iterations"),
    (["--max-iterations", "3"], "--max-iterations"),                  # without --reconcile
    (["--gross-error-sd", "3"], "--gross-error-sd"),
    (["--se-samples", "3"], "--se-samples"),                          # without --reconcile
    (["--reconcile", "--se-samples", "1"], "--se-samples"),           # one draw has no spread
    (["--reconcile", "--se-samples", "-2"], "--se-samples"),
    (["--reconcile", "--se-samples", "2.5"], "--se-samples"),
    (["--reconcile", "--se-samples", "100000"], "--se-samples"),
])
def test_bad_reconcile_options_exit_2_with_one_line_and_write_nothing(tmp_path, capsys, extra, expected):
    out = tmp_path / "out"
    status = cli(BASE + ["--sigma-mm", "0.1", "--trials", "2"] + extra + ["--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1 and expected in err, err
    assert not out.exists()


def test_each_trial_is_reconciled_with_its_upright_fit_covariance(monkeypatch):
    """The study passes each trial's fitted upright pose covariances (ground zero) into the metric."""
    import spinal.study.trials as trials_module

    seen, real = [], trials_module.reconcile_posture

    def spy(*args, **keywords):
        seen.append(keywords.get("upright_covariance"))
        return real(*args, **keywords)

    monkeypatch.setattr(trials_module, "reconcile_posture", spy)
    spec = build_spec(load_config(CONFIG), TRUTH, None, "landmarks", 1e-3, ReconcileOptions())
    seeds = trial_seed_sequences(4, 0, 0, 1)
    rows = trial_chunk(spec, 0.1, [0], seeds)
    ctx = trials_module.worker_context(spec)
    measured, covariance = trials_module.measure(ctx, 0.1, seeds)
    expected = trials_module.fit_trials(ctx, measured, covariance)[2][0, 0]
    assert len(seen) == 1 and rows[0]["reconciled_converged"]
    assert np.array_equal(seen[0], expected)
    movable = np.ones(len(expected), bool)
    movable[ctx.ground] = False
    assert np.all(expected[~movable] == 0) and np.all(np.diagonal(expected[movable], axis1=1, axis2=2) > 0)


def test_sampled_ses_are_columns_and_the_report_sets_both_kinds_against_the_spread(tmp_path):
    """``--se-samples 2``: every trial's sampled SEs (its own draws) beside the linearised ones; the
    summary's model SE is the root mean square of the trials' SEs, over the SD of their forces."""
    out = tmp_path / "out"
    argv = BASE + ["--sigma-mm", "0.1", "--trials", "3", "--seed", "4", "--reconcile", "--se-samples", "2",
                   "--out", str(out)]
    assert main(argv) == 0
    trials = pd.read_parquet(out / "trials.parquet")
    assert trials["reconciled_converged"].all()
    sampled = trials[[f"reconciled_se_sampled_{g}_N" for g in ("multifidus", "semispinalis")]]
    assert (sampled > 0).all().all()
    summary = pd.read_csv(out / "summary.csv")
    forces = trials["reconciled_force_multifidus_N"]
    for kind in ("", "sampled_"):
        model_se = np.sqrt(np.mean(trials[f"reconciled_se_{kind}multifidus_N"] ** 2))
        assert summary[f"reconciled_model_se_{kind}multifidus_N"][0] == pytest.approx(model_se, rel=1e-9)
        assert summary[f"reconciled_se_{kind}ratio_multifidus"][0] == pytest.approx(model_se / forces.std(), rel=1e-9)
    report = (out / "report.md").read_text()
    assert "Group-force SEs against the spread" in report and "sampled model SE (N), / SD" in report
    row = next(line for line in report.splitlines() if line.startswith("| 0.1 | 3 | multifidus |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[3] == "1.00 of the trials"
    assert float(cells[4].split()[0]) == pytest.approx(forces.std(), rel=5e-3)       # printed to 3 digits


def test_each_trial_draws_its_ses_from_its_own_seed(monkeypatch):
    """The seed reaching each trial's reconciliation is the trial's own (:func:`trial_se_seed`), the same
    however the trials are chunked, and moves with ``[reconcile] se_seed``."""
    import spinal.study.trials as trials_module
    from spinal.study.trials import trial_se_seed

    seen, real = [], trials_module.reconcile_posture

    def spy(model, positions, rotations, measured, covariance, options, **keywords):
        seen.append(options.se_seed)
        return real(model, positions, rotations, measured, covariance, replace(options, se_samples=0), **keywords)

    monkeypatch.setattr(trials_module, "reconcile_posture", spy)
    options = ReconcileOptions(se_samples=2)
    spec = build_spec(load_config(CONFIG), TRUTH, None, "landmarks", 1e-3, options)
    trial_chunk(spec, 0.1, range(3), trial_seed_sequences(4, 0, 0, 3))
    trial_chunk(spec, 0.1, [2], trial_seed_sequences(4, 0, 2, 3))           # trial 2 alone in its chunk
    expected = [trial_se_seed(options, s) for s in trial_seed_sequences(4, 0, 0, 3)]
    assert seen == expected + expected[2:] and len(set(expected)) == 3
    assert min(expected) >= 2 ** 32                  # 64-bit seeds (a 32-bit one is below with certainty)
    assert trial_se_seed(replace(options, se_seed=1), trial_seed_sequences(4, 0, 0, 1)[0]) != expected[0]


def test_se_calibration_is_the_rms_se_over_the_sd_and_skips_rare_groups():
    from spinal.study.summary import se_calibration

    frame = pd.DataFrame({"reconciled_force_a_N": [1.0, 3.0, 5.0], "reconciled_se_a_N": [1.0, 2.0, 2.0],
                          "reconciled_se_sampled_a_N": [3.0, np.nan, 4.0],
                          "reconciled_force_b_N": [0.0, 0.0, 0.0], "reconciled_se_b_N": [0.5, 0.5, 0.5]})
    row = se_calibration(frame)
    assert row["reconciled_force_sd_a_N"] == pytest.approx(2.0)
    assert row["reconciled_model_se_a_N"] == pytest.approx(np.sqrt(3.0))
    assert row["reconciled_se_ratio_a"] == pytest.approx(np.sqrt(3.0) / 2.0)
    assert row["reconciled_model_se_sampled_a_N"] == pytest.approx(np.sqrt(12.5))   # the NaN trial left out
    assert row["reconciled_active_fraction_a"] == 1.0 and row["reconciled_active_fraction_b"] == 0.0
    assert np.isnan(row["reconciled_force_sd_b_N"]) and np.isnan(row["reconciled_se_ratio_b"])
    assert "reconciled_model_se_sampled_b_N" not in row
    assert row["reconciled_se_trials"] == 3 and row["reconciled_se_sampled_trials"] == 2
    assert row["reconciled_force_sd_a_N_low"] < 2.0 < row["reconciled_force_sd_a_N_high"]


@pytest.mark.parametrize("active, compared", [(1, False), (2, True)])
def test_a_group_carrying_force_in_fewer_than_1_percent_of_the_trials_is_not_compared(active, compared):
    from spinal.study.summary import se_calibration

    forces = np.zeros(200)
    forces[:active] = 1.0                     # 1 of 200 trials (0.5 %) or 2 (1 %)
    row = se_calibration(pd.DataFrame({"reconciled_force_a_N": forces, "reconciled_se_a_N": np.full(200, 0.1)}))
    assert row["reconciled_active_fraction_a"] == active / 200
    assert np.isfinite(row["reconciled_se_ratio_a"]) == compared
