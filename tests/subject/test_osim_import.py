"""spinal subject import-osim on the tests' own small OpenSim model (tests/subject/osim_model.py)."""

import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from solve.lp import EquilibriumModel, geometry_from_poses
from solve.lp.assemble import joint_points
from spinal.cli import main
from spinal.sto import read_sto
from spinal.subject import load_subject, upright_landmarks
from tests.subject import osim_model

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "sample_data" / "boy11"
G = 9.80665


def opensim_to_spinal_mm(point_m):
    """X left = -Z(OpenSim, right), Y up = Y, Z anterior = X(OpenSim, anterior); metres -> mm."""
    x, y, z = point_m
    return 1000.0 * np.array([-z, y, x])


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    folder = tmp_path_factory.mktemp("osim")
    model = folder / "test_spine.osim"
    model.write_text(osim_model.model_xml())
    out = folder / "subject"
    assert main(["subject", "import-osim", str(model), "--template", str(SAMPLE), "-o", str(out)]) == 0
    return out


def test_bodies_strands_and_groups(imported):
    subject = load_subject(imported)
    assert list(subject.bodies["body"]) == list(load_subject(SAMPLE).bodies["body"])
    muscles = subject.muscles.set_index("strand")
    assert sorted(muscles.index) == sorted(["MF_m1_L5_r", "LTpT_T6_l", "IL_L2_r", "QL_L3_l", "IO1_r", "SS_T2_l",
                                            "rect_abd_r", "MF_arm_r"])
    assert muscles.loc["rect_abd_r", "group"] == "rectus_abdominis"
    assert muscles.loc["MF_arm_r", "origin"] == "T3.MF_arm_r_origin"          # the arm is carried by T3
    assert muscles.loc["MF_m1_L5_r", ["group", "side"]].tolist() == ["multifidus", "R"]
    assert muscles.loc["LTpT_T6_l", ["group", "side"]].tolist() == ["longissimus", "L"]
    assert muscles.loc["IL_L2_r", "group"] == "iliocostalis_lumborum"
    assert muscles.loc["IO1_r", "group"] == "internal_oblique"
    assert muscles.loc["SS_T2_l", "insertion"] == "head.SS_T2_l_insertion"
    assert muscles.loc["QL_L3_l", "pcsa_mm2"] == pytest.approx(150.0)      # 150 N / 1 N/mm^2
    report = pd.read_csv(imported / "muscle_report.csv", keep_default_na=False).set_index("muscle")
    assert report.loc["serratus_post_r", "status"].startswith("unknown name")
    assert report.loc["LTpT_T6_l", "via_points"] == 1 and report.loc["LTpT_T6_l", "inactive_points"] == "LTpT_T6_l-P3"
    assert report.loc["LTpT_T6_l", "wraps"] == "trunk_cylinder"
    assert report.loc["IL_L2_r", "via_point_names"] == "IL_L2_r-P2"
    bodies = pd.read_csv(imported / "report.csv", keep_default_na=False).set_index("body")
    assert bodies.loc["(not mapped)", "opensim_bodies"] == "platform"       # on the ground, no mapped ancestor
    assert bodies.loc["T3", "carried_bodies"] == "humerus_r"


def test_masses_become_weights_and_fixed_bodies_carry_none(imported):
    bodies = load_subject(imported).bodies.set_index("body")
    assert bodies.loc["T5", "weight_N"] == pytest.approx(1.2 * G, rel=1e-12)
    assert bodies.loc["T3", "weight_N"] == pytest.approx((1.2 + 2.1) * G, rel=1e-12)   # with the arm
    assert bodies.loc["L2", "weight_N"] == pytest.approx(1.6 * G, rel=1e-12)
    assert bodies.loc["head", "weight_N"] == pytest.approx(4.6 * G, rel=1e-12)
    assert bodies.loc[["sacrum", "pelvis"], "weight_N"].tolist() == [0.0, 0.0]


def unit_moment(origin, insertion, centre):
    """Moment about ``centre`` of a 1 N pull on the insertion towards the origin, N mm."""
    force = (origin - insertion) / np.linalg.norm(origin - insertion)
    return np.cross(insertion - centre, force)


@pytest.mark.parametrize("muscle, joint, level", [("IL_L2_r", "T11_T10", "T10/T11"),
                                                  ("MF_m1_L5_r", "L4_L3", "L3/L4"),
                                                  ("SS_T2_l", "T1_head", "head/T1")])
def test_strand_moment_about_a_joint_equals_r_cross_f_from_the_model(imported, muscle, joint, level):
    pose, centres = osim_model.default_pose()
    points, _ = osim_model.MUSCLES[muscle]
    first, last = points[0], points[-1]
    expected = unit_moment(opensim_to_spinal_mm(osim_model.point_in_ground(pose, first[1], first[2])),
                           opensim_to_spinal_mm(osim_model.point_in_ground(pose, last[1], last[2])),
                           opensim_to_spinal_mm(centres[joint]))
    subject = load_subject(imported)
    world = upright_landmarks(subject.bodies, subject.landmarks)
    strand = subject.muscles.set_index("strand").loc[muscle]
    model = EquilibriumModel.from_subject(subject)
    bodies = subject.bodies
    geometry = geometry_from_poses(model.layout, subject.landmarks, bodies[["X_mm", "Y_mm", "Z_mm"]].to_numpy(float),
                                   bodies[["qw", "qx", "qy", "qz"]].to_numpy(float))
    centre = joint_points(model.layout, geometry)[list(model.layout.joint_names).index(level)]
    ours = unit_moment(world[strand["origin"]], world[strand["insertion"]], centre)
    assert np.linalg.norm(expected) > 1.0                  # a real lever arm, mm
    # 1e-9 N mm on lever arms of ~100 mm: double-precision round-off of the pose chain (~1e-13 mm)
    assert np.abs(ours - expected).max() < 1e-9


def test_imported_subject_solves_upright_and_writes_sto(imported, tmp_path, capsys):
    out = tmp_path / "eq"
    assert main(["equilibrium", str(imported / "postures" / "upright.csv"), "--subject", str(imported),
                 "--step", "0", "--sto", "-o", str(out)]) == 0
    header, table = read_sto(out / "strand_forces.sto")
    assert header["version"] == "1" and header["inDegrees"] == "no"
    assert header["nRows"] == "1" and header["nColumns"] == "9"
    forces = pd.read_csv(out / "muscle_forces.csv").set_index("strand")["force_N"]
    assert list(table.columns) == ["time", *forces.index]
    assert "IL_L2_r" in table.columns and table["time"].tolist() == [0.0]
    assert np.allclose(table.iloc[0, 1:].to_numpy(float), forces.to_numpy(), rtol=1e-15, atol=0)


def write(tmp_path, text, name="model.osim"):
    path = tmp_path / name
    path.write_text(text)
    return path


def sparse(tmp_path, size):
    """A file of ``size`` bytes that takes no disk space (a hole)."""
    path = tmp_path / "huge.osim"
    with open(path, "wb") as handle:
        handle.truncate(size)
    return path


LINEAR = '<LinearFunction name="function"><coefficients> 1 0</coefficients></LinearFunction>'
POLYNOMIAL = LINEAR.replace("LinearFunction", "PolynomialFunction")


def nested(function: str, depth: int) -> str:
    """``function`` inside ``depth`` MultiplierFunctions of scale 1."""
    return ('<MultiplierFunction name="m"><scale>1</scale><function>' * depth + function
            + "</function></MultiplierFunction>" * depth)


@pytest.mark.parametrize("make, message", [
    (lambda tmp: write(tmp, osim_model.model_xml(lumped=True)), "no body per vertebra"),
    (lambda tmp: tmp / "missing.osim", "file not found"),
    (lambda tmp: write(tmp, osim_model.model_xml()[:-40]), "not well-formed XML"),
    (lambda tmp: write(tmp, osim_model.model_xml().replace('Version="40000"', 'Version="20302"')),
     "older than 3.0"),
    (lambda tmp: write(tmp, "<Skeleton/>"), "not an OpenSim model"),
    (lambda tmp: write(tmp, osim_model.model_xml().replace(      # the coupled spline's value leaves its knots
        '<Coordinate name="sacrum_L5_q0"><default_value>0.02', '<Coordinate name="sacrum_L5_q0"><default_value>5.0')),
     "cannot evaluate this function"),
    (lambda tmp: write(tmp, osim_model.model_xml().replace("BallJoint", "EllipsoidJoint")),
     "non-zero default coordinate"),
    (lambda tmp: write(tmp, osim_model.model_xml().replace("<socket_parent>/bodyset/L2</socket_parent>",
                                                           "<socket_parent>/bodyset/L9</socket_parent>", 1)),
     "socket names no component"),                               # a joint whose parent body is missing
    (lambda tmp: write(tmp, osim_model.model_xml().replace("<socket_parent>/ground</socket_parent>",
                                                           "<socket_parent>/bodyset/T1</socket_parent>", 1)),
     "joints do not connect these bodies to ground"),            # a cycle pelvis -> ... -> T1 -> pelvis
    (lambda tmp: write(tmp, osim_model.model_xml().replace("<location>-0.04 0.01 0.015</location>",
                                                           "<location>nan 0.01 0.015</location>", 1)),
     "wrong numbers"),
    (lambda tmp: write(tmp, osim_model.model_xml().replace(
        '<PathPoint name="QL_L3_l-P2"><socket_parent_frame>/bodyset/L3</socket_parent_frame>'
        '<location>-0.01 0.0 -0.04</location></PathPoint>', '')), "fewer than 2 path points"),
    (lambda tmp: write(tmp, '<?xml version="1.0"?><!DOCTYPE m [<!ENTITY a "aaaaaaaaaa">' + "".join(
        f'<!ENTITY {b} "{("&" + a + ";") * 10}">' for a, b in zip("abcdefg", "bcdefgh"))
        + ']><OpenSimDocument Version="40000"><Model name="&h;"/></OpenSimDocument>'), "DOCTYPE"),
    (lambda tmp: sparse(tmp, 300 * 2**20), "file too large"),
    (lambda tmp: write(tmp, osim_model.model_xml().replace("<mass>1.2</mass>", "<mass>heavy</mass>", 1)),
     "not numbers"),
    (lambda tmp: write(tmp, osim_model.model_xml().replace("/bodyset/T6</socket_parent_frame>",
                                                           "/bodyset/T66</socket_parent_frame>", 1)),
     "socket names no component"),
    (lambda tmp: write(tmp, osim_model.model_xml().replace(LINEAR, nested(LINEAR, 101), 1)),
     "functions nested too deep"),                                # recursed without end before
    (lambda tmp: write(tmp, '<?xml version="1.0"\n encoding="UTF-8"?>\n<OpenSimDocument Version="40000">\n'
                            '<Model name="m">\n</Mdl></OpenSimDocument>\n'),
     "line 5, column 2"),                                         # the declaration's own line breaks count
    (lambda tmp: write(tmp, osim_model.model_xml().replace(LINEAR, POLYNOMIAL.replace(" 1 0", " 1 x"), 1)),
     "not numbers"),
    (lambda tmp: write(tmp, osim_model.model_xml().replace(LINEAR, LINEAR.replace(" 1 0", " 1 1e300"), 1)),
     "/LinearFunction': coordinate value beyond the physical bound"),
    (lambda tmp: write(tmp, osim_model.model_xml().replace(LINEAR, POLYNOMIAL.replace(" 1 0", " 1e306 0 0"), 1)
                       .replace("<default_value>0.0</default_value>", "<default_value>900.0</default_value>")),
     "/PolynomialFunction': coordinate value beyond the physical bound"),     # an overflow: no warning line
    (lambda tmp: write(tmp, osim_model.model_xml().replace("<default_value>0.0</default_value>",
                                                           "<default_value>1e300</default_value>", 1)),
     "/default_value': coordinate value beyond the physical bound"),
    (lambda tmp: write(tmp, osim_model.model_xml().replace("<orientation>0.0 0.0 0.0</orientation>",
                                                           "<orientation>0.0 1e300 0.0</orientation>", 1)),
     "/orientation': coordinate value beyond the physical bound"),
    (lambda tmp: write(tmp, osim_model.model_xml().replace('Version="40000"', 'Version="\u00b2"')),
     "key 'OpenSimDocument.Version'"),
    (lambda tmp: write(tmp, osim_model.model_xml().replace('Version="40000"', 'Version="' + "9" * 5000 + '"')),
     "not a known OpenSim model format"),
])
def test_bad_models_fail_with_one_line_exit_2(tmp_path, capsys, make, message):
    path = make(tmp_path)
    out = tmp_path / "subject"
    status = main(["subject", "import-osim", str(path), "--template", str(SAMPLE), "-o", str(out)])
    err = capsys.readouterr().err.strip()
    assert status == 2 and message in err and len(err.splitlines()) == 1, err
    assert not out.exists()


@pytest.mark.parametrize("rules, message", [
    ('[groups]\nmultifidus = ["mf_(("]\n', "bad regular expression"),
    ('[bodies]\nthoracic = "T{n}"\n', "key 'bodies.thoracic': not a list of patterns"),   # not one per letter
    ('[sides]\nleft = [1]\n', "key 'sides.left': not a list of patterns"),
    ('[groups]\nerector = ["es_.*"]\n', "unknown key"),
    ('[muscles]\nspecific_tension_N_per_mm2 = -1\n', "not a positive number"),
    ('[groups\n', "not valid TOML"),
])
def test_bad_rules_fail_with_one_line(tmp_path, capsys, rules, message):
    model = write(tmp_path, osim_model.model_xml())
    rules_file = write(tmp_path, rules, "rules.toml")
    status = main(["subject", "import-osim", str(model), "--template", str(SAMPLE), "--rules", str(rules_file),
                   "-o", str(tmp_path / "subject")])
    err = capsys.readouterr().err.strip()
    assert status == 2 and message in err and len(err.splitlines()) == 1, err


def test_a_rules_file_can_import_an_unknown_name(tmp_path, capsys):
    model = write(tmp_path, osim_model.model_xml())
    default = (ROOT / "spinal" / "data" / "osim_rules.toml").read_text()
    rules = write(tmp_path, default.replace('internal_oblique = ["io\\\\d*(_.*)?"',
                                            'internal_oblique = ["serratus_.*", "io\\\\d*(_.*)?"'), "rules.toml")
    assert main(["subject", "import-osim", str(model), "--template", str(SAMPLE), "--rules", str(rules),
                 "-o", str(tmp_path / "subject")]) == 0
    assert "serratus_post_r" in set(load_subject(tmp_path / "subject").muscles["strand"])


def test_a_model_name_cannot_write_keys_into_subject_toml(tmp_path):
    """The name is a TOML string, escaped: a line break and quotes in it stay in the name."""
    name = 'x\n[files]\nbodies = "/etc/passwd'
    escaped = "x&#10;[files]&#10;bodies = &quot;/etc/passwd"                      # the name, as XML writes it
    model = write(tmp_path, osim_model.model_xml().replace('<Model name="test_spine">', f'<Model name="{escaped}">'))
    assert main(["subject", "import-osim", str(model), "--template", str(SAMPLE), "-o", str(tmp_path / "s")]) == 0
    toml = tomllib.loads((tmp_path / "s" / "subject.toml").read_text())
    assert toml["subject"]["name"] == name and toml["files"]["bodies"] == "bodies.csv"


def test_a_subject_that_fails_validation_names_the_model(tmp_path, capsys):
    text = osim_model.model_xml()
    first = text.index("<max_isometric_force>") + len("<max_isometric_force>")     # one muscle's force, absurd
    model = write(tmp_path, text[:first] + "1e300" + text[text.index("</max_isometric_force>", first):])
    status = main(["subject", "import-osim", str(model), "--template", str(SAMPLE), "-o", str(tmp_path / "s")])
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1 and err.startswith(f"spinal subject: error: {model}: "), err
    assert "fails validation (nothing was written)" in err and "pcsa_mm2" in err and not (tmp_path / "s").exists()


def test_a_deeply_nested_element_is_read_without_recursion(tmp_path, capsys):
    nested = "<Unknown>" * 20000 + "</Unknown>" * 20000          # far past Python's recursion limit
    deep_xml = osim_model.model_xml().replace('<Ground name="ground"/>', '<Ground name="ground"/>' + nested)
    model = write(tmp_path, deep_xml)
    assert main(["subject", "import-osim", str(model), "--template", str(SAMPLE), "-o", str(tmp_path / "s")]) == 0


@pytest.fixture(scope="module")
def thorax_subject(tmp_path_factory):
    folder = tmp_path_factory.mktemp("thorax")
    model = folder / "thorax.osim"
    model.write_text(osim_model.model_xml(thorax=True))
    out = folder / "subject"
    assert main(["subject", "import-osim", str(model), "--template", str(SAMPLE), "-o", str(out)]) == 0
    return out


def subject_joint_centres(subject):
    model = EquilibriumModel.from_subject(subject)
    bodies = subject.bodies
    geometry = geometry_from_poses(model.layout, subject.landmarks, bodies[["X_mm", "Y_mm", "Z_mm"]].to_numpy(float),
                                   bodies[["qw", "qx", "qy", "qz"]].to_numpy(float))
    return dict(zip(model.layout.joint_names, joint_points(model.layout, geometry)))


def test_a_lumped_thorax_is_split_over_t1_to_t12_keeping_its_weight_and_moment(thorax_subject):
    from geometry.rotations import quaternion_to_matrix

    subject = load_subject(thorax_subject)
    bodies = subject.bodies.set_index("body")
    thoracic = [f"T{i}" for i in range(1, 13)]
    rows = bodies.loc[thoracic]
    assert rows["weight_N"].sum() == pytest.approx((18.0 + 2.1) * G, rel=1e-12)        # torso and its arm
    rotation = quaternion_to_matrix(rows[["qw", "qx", "qy", "qz"]].to_numpy(float))
    com = rows[["X_mm", "Y_mm", "Z_mm"]].to_numpy(float) + np.einsum(
        "nij,nj->ni", rotation, rows[["com_x_mm", "com_y_mm", "com_z_mm"]].to_numpy(float))
    pose, centres = osim_model.default_pose(thorax=True)
    model_com = (18.0 * osim_model.point_in_ground(pose, "torso", (0.01, 0.005, 0.0))
                 + 2.1 * osim_model.point_in_ground(pose, "humerus_r", (0.01, 0.005, 0.0))) / 20.1
    weights = rows["weight_N"].to_numpy(float)
    # 1e-9 mm: round-off of sums of ~1e3 mm co-ordinates
    assert np.abs(weights @ com / weights.sum() - opensim_to_spinal_mm(model_com)).max() < 1e-9
    ours = subject_joint_centres(subject)
    assert np.abs(ours["head/T1"] - opensim_to_spinal_mm(centres["torso_head"])).max() < 1e-9
    assert np.abs(ours["T12/L1"] - opensim_to_spinal_mm(centres["L1_torso"])).max() < 1e-9
    assert np.abs(ours["L3/L4"] - opensim_to_spinal_mm(centres["L4_L3"])).max() < 1e-9


def test_a_strand_end_on_the_thorax_goes_to_the_vertebra_at_its_height(thorax_subject):
    subject = load_subject(thorax_subject)
    world = upright_landmarks(subject.bodies, subject.landmarks)
    centres = subject_joint_centres(subject)
    levels = ["head", *[f"T{i}" for i in range(1, 13)]]
    mid = {t: 0.5 * (centres[f"{a}/{t}"][1] + centres[f"{t}/{b}"][1])
           for a, t, b in zip(levels, levels[1:], [*levels[2:], "L1"])}
    strands = subject.muscles.set_index("strand")
    for name in ("LTpT_T6_l", "IO1_r", "SS_T2_l"):
        end = next(e for e in strands.loc[name, ["origin", "insertion"]] if e.split(".")[0].startswith("T"))
        nearest = min(mid, key=lambda t: abs(mid[t] - world[end][1]))
        assert end.split(".")[0] == nearest, name
    assert len({strands.loc[n, "insertion"].split(".")[0] for n in ("LTpT_T6_l", "IO1_r")}) == 2


def test_an_imported_lumped_thorax_solves_upright(thorax_subject, tmp_path):
    out = tmp_path / "eq"
    assert main(["equilibrium", str(thorax_subject / "postures" / "upright.csv"), "--subject", str(thorax_subject),
                 "--step", "0", "-o", str(out)]) == 0
    assert '"status": "optimal"' in (out / "summary.json").read_text()


def test_an_opensim_3_model_imports_as_its_4_layout_does(imported, tmp_path):
    model = write(tmp_path, osim_model.model_xml_v3(), "v3.osim")
    assert main(["subject", "import-osim", str(model), "--template", str(SAMPLE), "-o", str(tmp_path / "s")]) == 0
    for table in ("bodies.csv", "landmarks.csv", "muscles.csv"):
        ours = pd.read_csv(tmp_path / "s" / table, comment="#")
        theirs = pd.read_csv(imported / table, comment="#")
        assert list(ours.columns) == list(theirs.columns) and ours.shape == theirs.shape
        numeric = ours.select_dtypes("number").columns
        assert ours.drop(columns=numeric).equals(theirs.drop(columns=numeric))
        # same arithmetic on the same numbers in the same order: round-off only
        assert np.allclose(ours[numeric].to_numpy(float), theirs[numeric].to_numpy(float), rtol=0, atol=1e-9,
                           equal_nan=True)
