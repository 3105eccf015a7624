"""``spinal nodes`` end to end on the sample subject, and a corpus of malformed inputs (one defect each)."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from spinal import cli
from spinal.nodes_io import read_consistency, read_primary, read_registration, read_secondary
from spinal.output import write_marker
from spinal.subject import load_subject

ROOT = Path(__file__).resolve().parents[2]
SUBJECT = ROOT / "sample_data" / "boy11"
TRUTH = SUBJECT / "stereo" / "truth" / "landmarks.csv"
COV = ("cov_XX_mm2", "cov_XY_mm2", "cov_XZ_mm2", "cov_YY_mm2", "cov_YZ_mm2", "cov_ZZ_mm2")
SIGMA_MM = 0.1


def good_frame(postures=("flexion.0", "flexion.1"), seed=0):
    """LANDMARKS.csv rows from the stored truth plus 0.1 mm isotropic noise."""
    truth = pd.read_csv(TRUTH, comment="#")
    frame = truth[truth.posture.isin(postures)].reset_index(drop=True)
    rng = np.random.default_rng(seed)
    frame[["X_mm", "Y_mm", "Z_mm"]] += rng.normal(scale=SIGMA_MM, size=(len(frame), 3))
    for c in COV:
        frame[c] = SIGMA_MM ** 2 if c in ("cov_XX_mm2", "cov_YY_mm2", "cov_ZZ_mm2") else 0.0
    frame["y_parallax_mm"] = 0.0
    return frame


def write(frame, path):
    frame.to_csv(path, index=False)
    return path


def run_nodes(capsys, landmarks, out, *extra):
    status = cli.main(["nodes", str(landmarks), "--subject", str(SUBJECT), "-o", str(out), *extra])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def test_good_file_writes_tables_and_summary(tmp_path, capsys):
    path = write(good_frame(), tmp_path / "LANDMARKS.csv")
    status, out, err = run_nodes(capsys, path, tmp_path / "nodes", "--steps", "1")
    assert status == 0, err
    assert "posture flexion.1 (step 1): 18 of 18 vertebrae fitted" in out and "0 flagged" in out
    primary = read_primary(tmp_path / "nodes" / "primary.csv")
    secondary = read_secondary(tmp_path / "nodes" / "secondary.csv")
    n_landmarks = len(load_subject(SUBJECT).landmarks)
    assert len(primary) == 2 * 19 and len(secondary) == 2 * n_landmarks
    assert not read_consistency(tmp_path / "nodes" / "consistency.csv").flagged.any()
    poses = pd.read_csv(SUBJECT / "postures" / "flexion.csv", comment="#")
    merged = primary.merge(poses, on=["step", "body"], suffixes=("", "_true"))
    error = merged[["X_mm", "Y_mm", "Z_mm"]].to_numpy() - merged[["X_mm_true", "Y_mm_true", "Z_mm_true"]].to_numpy()
    sd = np.sqrt(merged[["cov_tx_tx_mm2", "cov_ty_ty_mm2", "cov_tz_tz_mm2"]].to_numpy())
    moving = merged.body != "sacrum"
    assert np.max(np.abs(error[moving]) / sd[moving]) < 5.0   # within 5 predicted SD everywhere


def test_split_into_steps_and_injected_misreading(tmp_path, capsys):
    frame = good_frame(("flexion.0", "flexion.4"))
    frame.loc[frame.posture == "flexion.4", "posture"] = "flexed"   # no number: step n = --steps
    bad = frame.index[(frame.posture == "flexed") & (frame.landmark == "L2.TP_tip_L")][0]
    frame.loc[bad, "X_mm"] += 2.0
    path = write(frame, tmp_path / "LANDMARKS.csv")
    status, out, err = run_nodes(capsys, path, tmp_path / "nodes", "--steps", "4")
    assert status == 0, err
    assert "steps 1, 2, 3 interpolated" in out and "1 flagged landmark(s): L2.TP_tip_L" in out
    primary = read_primary(tmp_path / "nodes" / "primary.csv")
    assert sorted(set(primary.step)) == [0, 1, 2, 3, 4]


def test_sample_readings_reconstruct_then_nodes(tmp_path, capsys):
    """The sample subject's film readings through `spinal reconstruct` and `spinal nodes`."""
    stereo = SUBJECT / "stereo"
    landmarks = tmp_path / "LANDMARKS.csv"
    status = cli.main(["reconstruct", str(stereo / "readings.csv"), "--setup", str(stereo / "setup.toml"),
                       "--fiducials", str(stereo / "fiducials.csv"), "-o", str(landmarks)])
    assert status == 0, capsys.readouterr().err
    capsys.readouterr()
    status, out, err = run_nodes(capsys, landmarks, tmp_path / "nodes")
    assert status == 0, err
    assert out.count("18 of 18 vertebrae fitted") == 5
    primary = read_primary(tmp_path / "nodes" / "primary.csv")
    poses = pd.read_csv(SUBJECT / "postures" / "flexion.csv", comment="#")
    merged = primary.merge(poses, on=["step", "body"], suffixes=("", "_true"))
    error = np.linalg.norm(merged[["X_mm", "Y_mm", "Z_mm"]].to_numpy()
                           - merged[["X_mm_true", "Y_mm_true", "Z_mm_true"]].to_numpy(), axis=1)
    assert np.median(error) < 1.0 and error.max() < 3.0


def defect_unknown_landmark(f):
    f.loc[3, "landmark"] = "T7.no_such_point"
    return 4, "landmark"


def defect_too_few(f):
    rows = f.index[(f.posture == "flexion.1") & f.landmark.str.startswith("T7.")]
    return None, "landmark", f.drop(rows[2:])


def defect_missing_vertebra(f):
    rows = f.index[(f.posture == "flexion.1") & f.landmark.str.startswith("T9.")]
    return None, "landmark", f.drop(rows)


def defect_no_step0(f):
    f["posture"] = f["posture"].replace({"flexion.0": "flexion.2"})
    return 1, "posture"


def defect_nan(f):
    f["X_mm"] = f["X_mm"].astype(object)
    f.loc[10, "X_mm"] = "nan"
    return 11, "X_mm"


def defect_not_positive_definite(f):
    f.loc[20, "cov_XY_mm2"] = 0.5
    return 21, "cov_XY_mm2"


def defect_duplicate(f):
    return None, "posture,landmark", pd.concat([f, f.iloc[[30]]], ignore_index=True)


def defect_text_in_number(f):
    f["Y_mm"] = f["Y_mm"].astype(object)
    f.loc[5, "Y_mm"] = "abc"
    return 6, "Y_mm"


def defect_negative_variance(f):
    f.loc[7, "cov_YY_mm2"] = -0.01
    return 8, "cov_YY_mm2"


def defect_missing_column(f):
    return None, "cov_ZZ_mm2", f.drop(columns=["cov_ZZ_mm2"])


def defect_unknown_column(f):
    f["colour"] = "red"
    return None, "colour"


def defect_two_postures_one_step(f):
    f.loc[f.posture == "flexion.1", "posture"] = "step1"
    extra = f[f.posture == "step1"].copy()
    extra["posture"] = "flexion.1"
    return None, "posture", pd.concat([f, extra], ignore_index=True)


def defect_no_ground(f):
    ground = f.landmark.str.startswith("sacrum.") | f.landmark.str.startswith("pelvis.")
    rows = f.index[(f.posture == "flexion.1") & ground]
    return None, "landmark", f.drop(rows)


DEFECTS = [defect_unknown_landmark, defect_too_few, defect_missing_vertebra, defect_no_step0, defect_nan,
           defect_not_positive_definite, defect_duplicate, defect_text_in_number, defect_negative_variance,
           defect_missing_column, defect_unknown_column, defect_two_postures_one_step, defect_no_ground]


@pytest.mark.parametrize("defect", DEFECTS, ids=lambda d: d.__name__[7:])
def test_malformed_landmarks(defect, tmp_path, capsys):
    frame = good_frame()
    result = defect(frame)
    row, column = result[0], result[1]
    frame = result[2] if len(result) > 2 else frame
    path = write(frame, tmp_path / "LANDMARKS.csv")
    out = tmp_path / "nodes"
    out.mkdir()
    (out / "primary.csv").write_text("OLD")
    write_marker(out, "nodes")          # an earlier output of spinal nodes, which a failed run leaves as it was
    status, stdout, err = run_nodes(capsys, path, out)
    assert status == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert "LANDMARKS.csv" in lines[0] and f"column '{column}'" in lines[0], lines[0]
    header_defect = defect in (defect_missing_column, defect_unknown_column)
    assert ("line 1" if header_defect else "row ") in lines[0], lines[0]
    if row is not None:
        assert f"row {row} " in lines[0], lines[0]
    assert (out / "primary.csv").read_text() == "OLD"
    assert sorted(p.name for p in out.iterdir()) == [".spinal-output.json", "primary.csv"]


def test_bad_options_and_pose_file(tmp_path, capsys):
    path = write(good_frame(), tmp_path / "LANDMARKS.csv")
    status, _, err = run_nodes(capsys, path, tmp_path / "a", "--steps", "0")
    assert status == 2 and "key '--steps'" in err and len(err.strip().splitlines()) == 1
    status, _, err = run_nodes(capsys, path, tmp_path / "b", "--mode", "primary")
    assert status == 2 and "key '--poses'" in err
    poses = pd.read_csv(SUBJECT / "postures" / "flexion.csv", comment="#")
    poses.loc[4, "qw"] = 2.0
    bad = write(poses, tmp_path / "poses.csv")
    status, _, err = run_nodes(capsys, path, tmp_path / "c", "--poses", str(bad))
    assert status == 2 and "poses.csv: row 5" in err and "column 'qw'" in err
    assert not any((tmp_path / d).exists() for d in "abc")


def test_mixed_mode_fills_a_vertebra_from_the_pose_file(tmp_path, capsys):
    frame = good_frame()
    frame = frame.drop(frame.index[(frame.posture == "flexion.1") & frame.landmark.str.startswith("T9.")])
    path = write(frame, tmp_path / "LANDMARKS.csv")
    status, out, err = run_nodes(capsys, path, tmp_path / "nodes", "--poses", str(SUBJECT / "postures" / "flexion.csv"),
                                 "--steps", "1")
    assert status == 0, err
    assert "17 of 18 vertebrae fitted" in out


def test_record_holds_the_stage_entities(tmp_path, capsys):
    from spinal.review import read_recording
    path = write(good_frame(), tmp_path / "LANDMARKS.csv")
    recording = tmp_path / "nodes.rrd"
    status, _, err = run_nodes(capsys, path, tmp_path / "nodes", "--steps", "1", "--record", str(recording))
    assert status == 0, err
    contents = read_recording(recording)
    assert contents.steps["/world/vertebrae/T5"] == [0, 1] and contents.steps["/world/landmarks"] == [0, 1]
    assert "/world/landmarks/uncertainty" in contents.steps and contents.numbers["geometry.steps"] == 1
    assert not list(tmp_path.glob(".*partial*"))


def test_failed_write_leaves_the_earlier_tables(tmp_path, capsys, monkeypatch):
    import tempfile

    from spinal import output
    path = write(good_frame(), tmp_path / "LANDMARKS.csv")
    assert run_nodes(capsys, path, tmp_path / "nodes", "--steps", "1")[0] == 0
    before = {p.name: p.read_text() for p in (tmp_path / "nodes").iterdir()}
    calls = []
    real = tempfile.mkstemp

    def failing(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise OSError("disk full")
        return real(*args, **kwargs)

    monkeypatch.setattr(output.tempfile, "mkstemp", failing)
    status, _, err = run_nodes(capsys, write(good_frame(seed=5), tmp_path / "LANDMARKS.csv"), tmp_path / "nodes",
                               "--steps", "1")
    assert status == 2 and "disk full" in err
    assert {p.name: p.read_text() for p in (tmp_path / "nodes").iterdir()} == before


@pytest.mark.parametrize("table, defect, column", [
    ("primary", lambda f: f.drop(columns=["cov_rz_rz_rad2"]), "cov_rz_rz_rad2"),
    ("primary", lambda f: f.assign(X_mm=f.X_mm.astype(object).where(f.index != 2, "nan")), "X_mm"),
    ("primary", lambda f: pd.concat([f, f.iloc[[0]]], ignore_index=True), "step,body"),
    ("primary", lambda f: f.assign(step=f.step.where(f.index != 4, -1)), "step"),
    ("registration", lambda f: f.drop(columns=["cov_tx_ty_mm2"]), "cov_tx_ty_mm2"),
    ("registration", lambda f: f.assign(qw=f.qw.astype(object).where(f.index != 1, "one")), "qw"),
    ("registration", lambda f: pd.concat([f, f.iloc[[0]]], ignore_index=True), "posture"),
    ("registration", lambda f: f.assign(step=f.step.astype(object).where(f.index != 0, "1.5")), "step"),
    ("primary", lambda f: f.assign(qw=f.qw.where(f.index != 3, 2.0)), "qw"),
    ("registration", lambda f: f.assign(qw=0.0, qx=0.0, qy=0.0, qz=0.0), "qw"),
], ids=["primary_missing_covariance", "primary_nan", "primary_duplicate", "primary_negative_step",
        "registration_missing_covariance", "registration_text", "registration_duplicate",
        "registration_fractional_step", "primary_quaternion_not_unit", "registration_zero_quaternion"])
def test_malformed_node_tables(table, defect, column, tmp_path, capsys):
    """primary.csv and registration.csv as spinal nodes wrote them, each spoilt once: a one-line error
    naming the file and the column."""
    from spinal.errors import InputError
    reader = {"primary": read_primary, "registration": read_registration}[table]
    path = write(good_frame(), tmp_path / "LANDMARKS.csv")
    assert run_nodes(capsys, path, tmp_path / "nodes", "--steps", "1")[0] == 0
    frame = pd.read_csv(tmp_path / "nodes" / f"{table}.csv")
    bad = write(defect(frame), tmp_path / f"bad_{table}.csv")
    with pytest.raises(InputError, match=f"bad_{table}.csv: .*column '{column}'"):
        reader(bad)


def test_registration_table_is_written_and_read(tmp_path, capsys):
    """registration.csv: one row per measured posture, its step, a near-identity registration for a patient
    who did not move, and a positive 6x6 covariance."""
    path = write(good_frame(), tmp_path / "LANDMARKS.csv")
    assert run_nodes(capsys, path, tmp_path / "nodes", "--steps", "1")[0] == 0
    table = read_registration(tmp_path / "nodes" / "registration.csv")
    assert list(table["posture"]) == ["flexion.0", "flexion.1"] and list(table["step"]) == [0, 1]
    assert np.abs(table[["X_mm", "Y_mm", "Z_mm"]].to_numpy()).max() < 0.5
    assert (table["qw"].abs() > 0.9999).all()
    assert (table[["cov_tx_tx_mm2", "cov_ry_ry_rad2"]] > 0).all().all()
