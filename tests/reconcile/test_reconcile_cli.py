"""``spinal reconcile`` on ``spinal nodes`` output of exact landmarks, and its bad input."""

import json

import numpy as np
import pandas as pd
import pytest

from spinal.cli import main
from tests.reconcile.conftest import SAMPLE

COVARIANCE = {"cov_XX_mm2": 0.01, "cov_XY_mm2": 0.0, "cov_XZ_mm2": 0.0, "cov_YY_mm2": 0.01, "cov_YZ_mm2": 0.0,
              "cov_ZZ_mm2": 0.04}


@pytest.fixture(scope="module")
def exact(tmp_path_factory):
    """Exact landmarks of the small truth with a stated covariance, and their node sets."""
    folder = tmp_path_factory.mktemp("exact")
    truth = pd.read_csv(SAMPLE / "consistent" / "truth" / "landmarks.csv", comment="#")
    truth = truth[truth["posture"].isin(["small.0", "small.1"])].assign(**COVARIANCE)
    truth.to_csv(folder / "landmarks.csv", index=False, float_format="%.17g")
    assert main(["nodes", str(folder / "landmarks.csv"), "--subject", str(SAMPLE), "--upright", "small.0",
                 "--final", "small.1", "-o", str(folder / "nodes")]) == 0
    return folder


def _no_nan(token):
    raise ValueError(f"not JSON: {token}")


def test_reconcile_returns_the_truth(exact, capsys):
    out = exact / "reconciled"
    code = main(["reconcile", str(exact / "nodes"), str(exact / "landmarks.csv"), "--subject", str(SAMPLE),
                 "--final", "small.1", "--config", str(SAMPLE / "consistent" / "run_small.toml"), "--se-samples", "0",
                 "-o", str(out)])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text(), parse_constant=_no_nan)     # strict JSON
    assert summary["status"] == "converged"
    assert max(summary["largest_adjustments_mm"].values()) < 1e-6
    adjustments = pd.read_csv(out / "adjustments.csv")
    assert adjustments["adjust_mm"].max() < 1e-6 and not adjustments["suspect"].any()
    residuals = pd.read_csv(out / "residuals.csv")
    assert residuals["slack"].abs().max() < 1e-6
    groups = pd.read_csv(out / "groups.csv")
    assert {"reconciled_force_N", "reconciled_se_N", "slack_lp_force_N"} <= set(groups.columns)
    # --se-samples 0: the linearised SEs only
    assert groups["reconciled_se_sampled_N"].isna().all()
    assert groups["reconciled_se_N"].equals(groups["reconciled_se_linearised_N"])
    assert "linearised" in summary["se_method"]
    assert "chi2" in capsys.readouterr().out


def test_unknown_final_posture_is_one_line_error(exact, capsys, tmp_path):
    code = main(["reconcile", str(exact / "nodes"), str(exact / "landmarks.csv"), "--subject", str(SAMPLE),
                 "--final", "nope", "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "nope" in err and "posture" in err
    assert not (tmp_path / "out").exists()


def small_config_text() -> str:
    """The sample's run_small.toml with its paths made absolute (so that it works from tmp_path)."""
    text = (SAMPLE / "consistent" / "run_small.toml").read_text().replace('path = ".."', f'path = "{SAMPLE}"')
    text = text.replace('"../stereo/setup.toml"', f'"{SAMPLE / "stereo" / "setup.toml"}"')
    text = text.replace('"readings.csv"', f'"{SAMPLE / "consistent" / "readings.csv"}"')
    return text.replace('"fiducials.csv"', f'"{SAMPLE / "consistent" / "fiducials.csv"}"')


def test_run_with_reconcile_writes_reconciled_beside_deformed(tmp_path, capsys, monkeypatch):
    """`spinal run` with [reconcile] enabled on the film readings of the small truth: it converges, the
    equilibrium holds without slack, summary.json carries the test and the group forces, and the
    upright's error enters the metric: the fits' own pose covariances, which with the upright
    registration's common error (registration.csv, step 0) make those of nodes/primary.csv, and the
    final readings' registration error."""
    import spinal.reconciliation as stage
    from geometry.nodes import registration_pose_jacobian
    from geometry.rotations import quaternion_to_matrix
    from spinal.reconciliation import UPRIGHT_COUNTED, covariance_block

    passed, real = [], stage.reconcile_posture

    def spy(*args, **keywords):
        passed.append(keywords)
        return real(*args, **keywords)

    monkeypatch.setattr(stage, "reconcile_posture", spy)
    (tmp_path / "run.toml").write_text(small_config_text() + "\n[reconcile]\nenabled = true\nse_samples = 3\n")
    assert main(["run", str(tmp_path / "run.toml"), "-o", str(tmp_path / "out")]) == 0
    out = tmp_path / "out"
    primary = pd.read_csv(out / "nodes" / "primary.csv")
    upright = primary[primary["step"] == 0].set_index("body")
    registration = pd.read_csv(out / "nodes" / "registration.csv")
    bodies = pd.read_csv(SAMPLE / "bodies.csv", comment="#")["body"]
    assert len(passed) == 1
    own, shared = passed[0]["upright_covariance"], passed[0]["upright_registration"]
    assert own.shape == shared.jacobian.shape == (len(bodies), 6, 6)
    row = int(np.flatnonzero(registration["step"] == 0)[0])
    assert np.allclose(shared.covariance, covariance_block(registration, row, "registration"), rtol=1e-12, atol=0)
    turn = quaternion_to_matrix(registration.loc[row, ["qw", "qx", "qy", "qz"]].to_numpy(float))  # the upright's G
    fitted = np.abs(shared.jacobian).max(axis=(1, 2)) > 0
    positions = upright.loc[bodies[fitted], ["X_mm", "Y_mm", "Z_mm"]].to_numpy(float)
    assert np.allclose(shared.jacobian[fitted], registration_pose_jacobian(turn, positions), rtol=1e-9, atol=1e-12)
    total = own + shared.jacobian @ shared.covariance @ np.swapaxes(shared.jacobian, 1, 2)
    for i, body in enumerate(bodies):
        expected = upright.loc[body, "cov_tx_tx_mm2"] if body in upright.index else 0.0
        assert np.isclose(total[i, 0, 0], expected, rtol=1e-9, atol=0), body
        assert own[i, 0, 0] < 0.95 * expected or expected == 0.0, body
    assert (own[:, 0, 0] > 0).sum() >= 17
    final = passed[0]["final_registration"]
    assert final.jacobian.shape[1:] == (3, 6) and final.covariance.shape == (6, 6) and final.covariance[0, 0] > 0
    assert (out / "deformed").is_dir() and (out / "reconciled" / "adjustments.csv").is_file()
    block = json.loads((out / "summary.json").read_text(), parse_constant=_no_nan)["reconcile"]
    assert block["status"] == "converged" and block["upright_error"] == UPRIGHT_COUNTED
    assert block["forces_source"].startswith("the closing LP")                 # the criterion's forces
    assert 800 < block["dof"] < 873 and 0.0 <= block["p_value"] <= 1.0
    residuals = pd.read_csv(out / "reconciled" / "residuals.csv")
    assert residuals["slack"].abs().max() < 1e-6
    groups = pd.read_csv(out / "reconciled" / "groups.csv").set_index("group")
    assert groups.loc["multifidus", "reconciled_se_sampled_N"] > 0                  # 3 perturbed reconciliations
    assert groups.loc["multifidus", "reconciled_se_N"] == groups.loc["multifidus", "reconciled_se_sampled_N"]
    assert groups.loc["multifidus", "reconciled_se_linearised_N"] > 0
    assert np.isfinite(groups.loc["multifidus", ["sampled_mean_N", "bias_estimate_N"]].to_numpy(float)).all()
    assert groups["sampled_active_fraction"].between(0.0, 1.0).all()
    assert groups.loc["multifidus", "sampled_active_fraction"] == 1.0
    assert "3 of 3 perturbed-data reconciliations converged" in block["se_method"]
    printed = capsys.readouterr().out
    assert "reconcile: converged" in printed and "chi2" in printed and "3 of 3 perturbed" in printed


def test_config_section_is_validated(tmp_path):
    from spinal.config import load_config
    from spinal.errors import InputError

    text = small_config_text()
    (tmp_path / "ok.toml").write_text(text + "\n[reconcile]\nenabled = true\ngross_error_sd = 3.5\n")
    config = load_config(tmp_path / "ok.toml")
    assert config.reconcile.enabled and config.reconcile.gross_error_sd == 3.5
    (tmp_path / "bad.toml").write_text(text + "\n[reconcile]\nenabled = 1\n")
    with pytest.raises(InputError, match="reconcile.enabled"):
        load_config(tmp_path / "bad.toml")
    (tmp_path / "bad2.toml").write_text(text + "\n[reconcile]\nmax_iterations = 0\n")
    with pytest.raises(InputError, match="reconcile.max_iterations"):
        load_config(tmp_path / "bad2.toml")
    assert config.reconcile.se_samples == 20 and config.reconcile.se_seed == 0         # the defaults
    for value, problem in (("-1", "out of range"), ("1", "out of range"), ("2.5", "wrong type"),
                           ("20000", "out of range"), ("true", "wrong type")):
        (tmp_path / "bad3.toml").write_text(text + f"\n[reconcile]\nse_samples = {value}\n")
        with pytest.raises(InputError, match=f"reconcile.se_samples.*{problem}|{problem}.*reconcile.se_samples"):
            load_config(tmp_path / "bad3.toml")
    assert config.reconcile.se_draw_scale == 1.0
    from spinal.reconciliation import reconcile_options

    (tmp_path / "scaled.toml").write_text(text + "\n[reconcile]\nse_draw_scale = 2\n")
    scaled = load_config(tmp_path / "scaled.toml").reconcile
    assert scaled.se_draw_scale == 2.0 and reconcile_options(scaled).se_draw_scale == 2.0      # reaches the options
    for value, problem in (("0.0", "out of range"), ("0.05", "out of range"), ("-2.0", "out of range"),
                           ("11.0", "out of range"), ('"2"', "wrong type"), ("inf", "not finite")):
        (tmp_path / "bad4.toml").write_text(text + f"\n[reconcile]\nse_draw_scale = {value}\n")
        with pytest.raises(InputError, match=f"reconcile.se_draw_scale.*{problem}|{problem}.*reconcile.se_draw_scale"):
            load_config(tmp_path / "bad4.toml")
    # the command line's limits hold in the file too
    for key, value in (("max_iterations", "1000000000000"), ("gross_error_sd", "1e308"), ("tol", "1e30"),
                       ("bar_rounds", "1000000000"), ("se_seed", "100000000000000000000")):
        (tmp_path / "bad5.toml").write_text(text + f"\n[reconcile]\n{key} = {value}\n")
        with pytest.raises(InputError, match=f"reconcile.{key}.*out of range: expected at most"):
            load_config(tmp_path / "bad5.toml")


def moved_rigidly(frame: pd.DataFrame, posture: str, degrees=(1.0, 0.5, -0.7), shift_mm=(3.0, -2.0, 4.0)
                  ) -> pd.DataFrame:
    """The readings of one posture moved as one rigid body (by default 4-5 mm and about 1.3 degrees),
    covariances turned."""
    from geometry.rotations import rotvec_to_matrix
    from spinal.landmarks_io import COV_COLUMNS, COV_INDEX, covariance_matrices

    frame = frame.copy()
    frame[list(COV_COLUMNS)] = frame[list(COV_COLUMNS)].astype(float)
    final = frame["posture"] == posture
    turn, shift = rotvec_to_matrix(np.radians(degrees)), np.asarray(shift_mm, float)
    columns = ["X_mm", "Y_mm", "Z_mm"]
    frame.loc[final, columns] = frame.loc[final, columns].to_numpy() @ turn.T + shift
    cov = turn @ covariance_matrices(frame[final]) @ turn.T
    for name, (i, j) in zip(COV_COLUMNS, COV_INDEX):
        frame.loc[final, name] = cov[:, i, j]
    return frame


def nodes_and_reconcile(landmarks: pd.DataFrame, folder) -> dict:
    """``spinal nodes`` then ``spinal reconcile`` (no SE draws) on these readings; the summary."""
    folder.mkdir()
    landmarks.to_csv(folder / "landmarks.csv", index=False, float_format="%.17g")
    assert main(["nodes", str(folder / "landmarks.csv"), "--subject", str(SAMPLE), "--upright", "small.0",
                 "--final", "small.1", "-o", str(folder / "nodes")]) == 0
    assert main(["reconcile", str(folder / "nodes"), str(folder / "landmarks.csv"), "--subject", str(SAMPLE),
                 "--final", "small.1", "--config", str(SAMPLE / "consistent" / "run_small.toml"), "--se-samples", "0",
                 "-o", str(folder / "reconciled")]) == 0
    return json.loads((folder / "reconciled" / "summary.json").read_text())


def test_a_patient_who_moved_between_the_films_is_registered(exact, tmp_path):
    """The final films see the whole patient 4 mm and 1 degree away from the upright's: the readings are
    registered on the sacrum and pelvis (as ``spinal nodes`` registers the poses), so the truth comes back.
    Unregistered, this reconciliation adjusted landmarks by up to 9 mm (chi2 31718 on 837 dof)."""
    summary = nodes_and_reconcile(moved_rigidly(pd.read_csv(exact / "landmarks.csv"), "small.1"), tmp_path / "moved")
    assert summary["status"] == "converged" and max(summary["largest_adjustments_mm"].values()) < 1e-6


def test_noisy_readings_reconcile_alike_wherever_the_patient_stood(exact, tmp_path):
    """Noisy readings of both postures (anisotropic covariance), and the same with the final posture moved
    rigidly: the registered readings and their turned covariances give the same chi-square and normalised
    adjustments; and the command's chi-square is that of ``reconcile`` given the upright fits' own
    covariances and both registrations' common errors, which change it: without the upright's error it
    is larger, with each body counting its own copy of the registration's error (as before) different."""
    from geometry.nodes import upright_frame_readings
    from solve.chain import CompleteModel
    from solve.reconcile import ReconcileOptions, reconcile
    from spinal.config import chain_settings, load_config
    from spinal.landmarks_io import read_landmarks
    from spinal.node_sets import compute_nodes
    from spinal.reconciliation import final_error, registered_upright
    from spinal.subject import load_subject

    frame = pd.read_csv(exact / "landmarks.csv")
    rng = np.random.default_rng(11)
    sd = np.sqrt([COVARIANCE["cov_XX_mm2"], COVARIANCE["cov_YY_mm2"], COVARIANCE["cov_ZZ_mm2"]])
    frame[["X_mm", "Y_mm", "Z_mm"]] += rng.normal(0.0, 1.0, (len(frame), 3)) * sd
    still = nodes_and_reconcile(frame, tmp_path / "still")
    moved = nodes_and_reconcile(moved_rigidly(frame, "small.1"), tmp_path / "moved")
    assert still["status"] == moved["status"] == "converged" and still["dof"] == moved["dof"]
    assert np.isclose(still["chi2"], moved["chi2"], rtol=1e-6)
    # both films' frames far from the subject's (about 17 degrees and 50 mm for the upright): a registration
    # rotation written, read or used transposed, or the final's used for the upright, changes chi-square
    both = moved_rigidly(moved_rigidly(frame, "small.0", (12.0, -8.0, 10.0), (40.0, -30.0, 25.0)), "small.1",
                         (-6.0, 9.0, 4.0), (-20.0, 35.0, 10.0))
    turned = nodes_and_reconcile(both, tmp_path / "turned")
    assert turned["status"] == "converged" and np.isclose(still["chi2"], turned["chi2"], rtol=1e-6)
    a = pd.read_csv(tmp_path / "still" / "reconciled" / "adjustments.csv")
    b = pd.read_csv(tmp_path / "moved" / "reconciled" / "adjustments.csv")
    assert np.allclose(a[["adjust_X_sd", "adjust_Y_sd", "adjust_Z_sd"]], b[["adjust_X_sd", "adjust_Y_sd",
                                                                            "adjust_Z_sd"]], rtol=0, atol=1e-5)
    subject = load_subject(SAMPLE)
    nodes = compute_nodes(tmp_path / "still" / "landmarks.csv", subject, upright="small.0", final="small.1").nodes
    readings = read_landmarks(tmp_path / "still" / "landmarks.csv", list(subject.landmarks["landmark"]))
    k = readings.postures.index("small.1")
    final = upright_frame_readings(nodes.model, readings.measured[k], readings.covariance[k])
    model = CompleteModel.from_subject(subject, chain_settings(load_config(SAMPLE / "consistent" / "run_small.toml")))
    pose = (nodes.translation, nodes.rotation)
    registered = registered_upright(nodes.covariance[0], nodes.translation[0],
                                    (nodes.registration.rotation[0], nodes.registration.covariance[0]))
    cases = [registered | {"final_registration": final_error(final)}, {"upright_covariance": nodes.covariance[0]}, {}]
    direct = [reconcile(model, (pose[0][0], pose[1][0]), (pose[0][-1], pose[1][-1]), final.points, final.covariance,
                        ReconcileOptions(), **errors).statistics.chi2 for errors in cases]
    assert np.isclose(still["chi2"], direct[0], rtol=1e-6) and direct[2] > 1.05 * direct[0]
    assert abs(direct[1] - direct[0]) > 1e-3 * direct[0]


def _reconcile_args(nodes, landmarks, out):
    return ["reconcile", str(nodes), str(landmarks), "--subject", str(SAMPLE), "--final", "small.1",
            "--se-samples", "0", "-o", str(out)]


def test_a_pose_covariance_that_is_not_positive_semidefinite_is_one_line_error(exact, tmp_path, capsys):
    import shutil

    shutil.copytree(exact / "nodes", tmp_path / "nodes")
    primary = pd.read_csv(tmp_path / "nodes" / "primary.csv")
    row = int(np.flatnonzero((primary["step"] == 0) & (primary["body"] == "L3"))[0])
    primary.loc[row, "cov_tx_tx_mm2"] = -1.0
    primary.to_csv(tmp_path / "nodes" / "primary.csv", index=False, float_format="%.17g")
    code = main(_reconcile_args(tmp_path / "nodes", exact / "landmarks.csv", tmp_path / "out"))
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "primary.csv" in err and f"row {row + 1}" in err
    assert "L3" in err and "positive semi-definite" in err and "cov_tx_tx_mm2" in err
    assert not (tmp_path / "out").exists()


def test_a_final_posture_without_ground_landmarks_is_one_line_error(exact, tmp_path, capsys):
    frame = pd.read_csv(exact / "landmarks.csv")
    ground = frame["landmark"].str.startswith(("sacrum.", "pelvis.")) & (frame["posture"] == "small.1")
    frame[~ground].to_csv(tmp_path / "landmarks.csv", index=False, float_format="%.17g")
    code = main(_reconcile_args(exact / "nodes", tmp_path / "landmarks.csv", tmp_path / "out"))
    err = capsys.readouterr().err.strip()
    assert ground.sum() >= 3 and code == 2 and len(err.splitlines()) == 1
    assert "landmarks.csv" in err and "small.1" in err and "sacrum" in err and "row" in err
    assert "found 0" in err and not (tmp_path / "out").exists()


def test_node_sets_without_registration_count_the_upright_per_body(exact, tmp_path, capsys):
    """Node sets of an earlier version (no registration.csv) are still reconciled, their upright pose
    covariances each carrying the registration's error, and the summary says how it was counted."""
    import shutil

    shutil.copytree(exact / "nodes", tmp_path / "nodes")
    (tmp_path / "nodes" / "registration.csv").unlink()
    assert main(_reconcile_args(tmp_path / "nodes", exact / "landmarks.csv", tmp_path / "out")) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert "per body" in summary["upright_error"] and summary["status"] == "converged"
    assert "the upright's error: upright pose covariances per body" in capsys.readouterr().out


def _spoilt(column, value):
    def spoil(table):
        table[column] = table[column].astype(object)
        table.loc[0, column] = value
        return table
    return spoil


def _inflated(table):
    """The upright's rotation variance about X a million times larger: larger than each body's share of it."""
    table.loc[0, "cov_rx_rx_rad2"] *= 1e6
    return table


def _second_upright(table):
    """A second row registering step 0 (under another posture's name)."""
    extra = table.iloc[[0]].assign(posture="small.0b")
    return pd.concat([table, extra], ignore_index=True)


@pytest.mark.parametrize("defect, column, words", [
    (_spoilt("cov_rx_rx_rad2", -1.0), "cov_rx_rx_rad2", "not positive semi-definite"),
    (_spoilt("qw", "x"), "qw", "qw"),
    (_inflated, "cov_rx_rx_rad2", "larger than the step-0 pose covariance of"),
    (_second_upright, "step", "a second registration of the upright"),
], ids=["not_psd", "text", "larger_than_the_poses", "two_uprights"])
def test_a_bad_registration_table_is_one_line_error(exact, tmp_path, capsys, defect, column, words):
    import shutil

    shutil.copytree(exact / "nodes", tmp_path / "nodes")
    table = defect(pd.read_csv(tmp_path / "nodes" / "registration.csv"))
    table.to_csv(tmp_path / "nodes" / "registration.csv", index=False)
    code = main(_reconcile_args(tmp_path / "nodes", exact / "landmarks.csv", tmp_path / "out"))
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "registration.csv" in err and words in err
    assert "row" in err and column in err and not (tmp_path / "out").exists()


def test_a_registration_table_that_is_a_folder_is_one_line_error(exact, tmp_path, capsys):
    import shutil

    shutil.copytree(exact / "nodes", tmp_path / "nodes")
    (tmp_path / "nodes" / "registration.csv").unlink()
    (tmp_path / "nodes" / "registration.csv").mkdir()
    code = main(_reconcile_args(tmp_path / "nodes", exact / "landmarks.csv", tmp_path / "out"))
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "registration.csv" in err
    assert not (tmp_path / "out").exists()


def test_summary_lines_show_a_rounded_zero_without_a_sign_and_a_missing_number_as_na():
    from spinal.reconciliation import summary_lines

    numbers = {"status": "converged", "message": "", "steps": 3, "relative_residual": None,
               "forces_source": "the closing LP (exact equations)",
               "groups": [{"group": "internal_oblique", "reconciled_force_N": -1e-9, "reconciled_se_N": 1.24,
                           "slack_lp_force_N": 563.8}]}
    lines = summary_lines(numbers)
    assert "residual n/a of the largest load" in lines[0]
    assert lines[1] == "reconcile: forces: the closing LP (exact equations)"
    assert lines[2].split()[2] == "0.0" and "-0.0" not in lines[2]
    assert "+- 1.2 N (slack LP 563.8 N)" in lines[2]


def _one_line_error(capsys, code, *words):
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    for word in words:
        assert word in err, (word, err)


def test_the_upright_label_as_final_is_one_line_error(exact, tmp_path, capsys):
    """--final names the readings; the node sets' registration.csv names the posture of each step."""
    args = _reconcile_args(exact / "nodes", exact / "landmarks.csv", tmp_path / "out")
    args[args.index("--final") + 1] = "small.0"
    _one_line_error(capsys, main(args), "registration.csv", "'posture'", "small.1 (step 1, the last)",
                    "small.0 (step 0)")
    assert not (tmp_path / "out").exists()


def test_node_sets_of_another_final_posture_are_one_line_error(exact, tmp_path, capsys):
    import shutil

    shutil.copytree(exact / "nodes", tmp_path / "nodes")
    registration = pd.read_csv(tmp_path / "nodes" / "registration.csv")
    registration["posture"] = registration["posture"].replace({"small.1": "other.1"})
    registration.to_csv(tmp_path / "nodes" / "registration.csv", index=False, float_format="%.17g")
    code = main(_reconcile_args(tmp_path / "nodes", exact / "landmarks.csv", tmp_path / "out"))
    _one_line_error(capsys, code, "registration.csv", "other.1 (step 1, the last)", "found 'small.1'")


def test_node_sets_without_a_final_step_are_one_line_error(exact, tmp_path, capsys):
    import shutil

    shutil.copytree(exact / "nodes", tmp_path / "nodes")
    primary = pd.read_csv(tmp_path / "nodes" / "primary.csv")
    primary[primary["step"] == 0].to_csv(tmp_path / "nodes" / "primary.csv", index=False, float_format="%.17g")
    code = main(_reconcile_args(tmp_path / "nodes", exact / "landmarks.csv", tmp_path / "out"))
    _one_line_error(capsys, code, "primary.csv", "'step'", "only step 0")


def test_a_final_posture_of_sacrum_and_pelvis_only_is_one_line_error(exact, tmp_path, capsys):
    frame = pd.read_csv(exact / "landmarks.csv")
    moving = ~frame["landmark"].str.startswith(("sacrum.", "pelvis.")) & (frame["posture"] == "small.1")
    frame[~moving].to_csv(tmp_path / "landmarks.csv", index=False, float_format="%.17g")
    code = main(_reconcile_args(exact / "nodes", tmp_path / "landmarks.csv", tmp_path / "out"))
    _one_line_error(capsys, code, "landmarks.csv", "small.1", "nothing to reconcile", "row")


def test_one_se_sample_is_one_line_error_before_the_work(exact, tmp_path, capsys):
    args = _reconcile_args(exact / "nodes", exact / "landmarks.csv", tmp_path / "out")
    args[args.index("--se-samples") + 1] = "1"
    _one_line_error(capsys, main(args), "--se-samples", "0 or a count >= 2")


def test_an_input_inside_the_earlier_output_is_refused_and_kept(exact, tmp_path, capsys):
    """Replacing the folder would delete the landmarks file the user keeps in it."""
    out = tmp_path / "out"
    assert main(_reconcile_args(exact / "nodes", exact / "landmarks.csv", out)) == 0
    kept = out / "landmarks.csv"
    kept.write_bytes((exact / "landmarks.csv").read_bytes())
    before = sorted(p.name for p in out.iterdir())
    capsys.readouterr()
    _one_line_error(capsys, main(_reconcile_args(exact / "nodes", kept, out)), "--out", "landmarks.csv")
    assert sorted(p.name for p in out.iterdir()) == before


def test_run_whose_reconciliation_does_not_converge_exits_1_with_a_line_on_stderr(tmp_path, capsys):
    (tmp_path / "run.toml").write_text(small_config_text() + "\n[reconcile]\nenabled = true\nse_samples = 0\n"
                                       "max_iterations = 1\n")
    assert main(["run", str(tmp_path / "run.toml"), "-o", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert any("reconciliation did not converge (max_iterations" in line for line in err), err
    block = json.loads((tmp_path / "out" / "summary.json").read_text())["reconcile"]
    assert block["status"] == "max_iterations"


def test_node_sets_that_are_a_file_are_one_line_error(exact, tmp_path, capsys):
    code = main(_reconcile_args(exact / "landmarks.csv", exact / "landmarks.csv", tmp_path / "out"))
    _one_line_error(capsys, code, "landmarks.csv", "not a folder", "spinal nodes")


def test_bodies_without_a_final_landmark_are_named_in_a_warning(exact, tmp_path, capsys):
    frame = pd.read_csv(exact / "landmarks.csv")
    unread = frame["landmark"].str.startswith(("T3.", "T4.")) & (frame["posture"] == "small.1")
    frame[~unread].to_csv(tmp_path / "landmarks.csv", index=False, float_format="%.17g")
    assert main(_reconcile_args(exact / "nodes", tmp_path / "landmarks.csv", tmp_path / "out")) == 0
    err = capsys.readouterr().err
    assert "warning" in err and "no landmark of 2 bodies (T3, T4)" in err and "equilibrium alone" in err


def test_node_sets_registered_at_the_upright_only_refuse_the_upright_label(exact, tmp_path, capsys):
    import shutil

    shutil.copytree(exact / "nodes", tmp_path / "nodes")
    registration = pd.read_csv(tmp_path / "nodes" / "registration.csv")
    registration[registration["step"] == 0].to_csv(tmp_path / "nodes" / "registration.csv", index=False,
                                                   float_format="%.17g")
    args = _reconcile_args(tmp_path / "nodes", exact / "landmarks.csv", tmp_path / "out")
    args[args.index("--final") + 1] = "small.0"
    _one_line_error(capsys, main(args), "registration.csv", "row 1", "'posture'", "a posture after step 0")
