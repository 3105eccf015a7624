"""Malformed model and option inputs: exit status 2, one line on stderr, no output written."""

import shutil
from pathlib import Path

import pytest

from spinal.cli import main

ROOT = Path(__file__).resolve().parents[2]
SUBJECT = ROOT / "sample_data" / "boy11"
POSTURE = SUBJECT / "postures" / "flexion.csv"
GOOD_APPLIANCES = "appliance,kind,point,other,Fx_N,Fy_N,Fz_N,force_N\npad,force,T9.rib_angle_R,,45,0,0,\n"


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new, 1))


def _subject_with(tmp_path, file, old, new):
    folder = tmp_path / "subject"
    shutil.copytree(SUBJECT, folder, ignore=shutil.ignore_patterns("studies", "postures"))
    _edit(folder / file, old, new)
    return folder


CASES = {
    "strand_to_unknown_landmark": ("muscles.csv", "multifidus.T1.L,multifidus,L,T1.TP_tip_L,head.C5_SP_tip",
                                   "multifidus.T1.L,multifidus,L,T1.TP_tip_L,head.C9_SP_tip"),
    "both_ends_on_one_body": ("muscles.csv", "multifidus.T1.L,multifidus,L,T1.TP_tip_L,head.C5_SP_tip",
                              "multifidus.T1.L,multifidus,L,T1.TP_tip_L,T1.SP_tip"),
    "negative_weight": ("muscles.csv", "multifidus.T1.L,multifidus,L,T1.TP_tip_L,head.C5_SP_tip,,12,",
                        "multifidus.T1.L,multifidus,L,T1.TP_tip_L,head.C5_SP_tip,,-12,"),
    "coupling_names_missing_strand": ("couplings.csv", "longissimus.T12_band.L,band,longissimus.T12.L",
                                      "longissimus.T12_band.L,band,nosuchgroup.T12.L"),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_subject(tmp_path, capsys, name):
    folder = _subject_with(tmp_path, *CASES[name])
    out = tmp_path / "out"
    code = main(["equilibrium", str(POSTURE), "--subject", str(folder), "--step", "1", "-o", str(out)])
    _assert_rejected(code, capsys, out)


def _appliances(tmp_path, text):
    path = tmp_path / "appliances.csv"
    path.write_text(text)
    return str(path)


OPTION_CASES = {
    "unknown_criterion": ["--criterion", "simplest"],
    "nan_load": ["--appliances", "nan"],
    "appliance_on_unknown_body": ["--appliances", "unknown"],
    "strut_without_other": ["--appliances", "strut"],
    "negative_dead_load": ["--dead-load-N", "-5"],
    "step_not_in_posture": ["--step", "9"],
    "reaction_weight_without_schedule": ["--reaction-weight", "3"],
    "mps_wrong_extension": ["--mps", "model.txt"],
    "mps_inside_the_output_folder": ["--mps", "out/model.mps"],   # it would go with the replaced folder
    "known_reactions_unknown_joint": ["--known-reactions", "unknown_joint"],
    "known_reactions_missing_column": ["--known-reactions", "missing_column"],
}


@pytest.mark.parametrize("name", sorted(OPTION_CASES))
def test_bad_option(tmp_path, capsys, name):
    extra = list(OPTION_CASES[name])
    if extra[0] == "--appliances":
        text = {"nan": GOOD_APPLIANCES.replace(",45,", ",nan,"),
                "unknown": GOOD_APPLIANCES.replace("T9.rib_angle_R", "T13.rib_angle_R"),
                "strut": "appliance,kind,point,other,Fx_N,Fy_N,Fz_N,force_N\nrod,strut,T4.lamina_L,,,,,200\n"}[extra[1]]
        extra[1] = _appliances(tmp_path, text)
    if extra[0] == "--known-reactions":
        header = "joint,superior_body,inferior_body,X_mm,Y_mm,Z_mm,Fx_N,Fy_N,Fz_N,Mx_Nmm,My_Nmm,Mz_Nmm\n"
        rows = {"unknown_joint": header + "T13/L1,T13,L1,0,0,0,0,0,0,0,0,0\n",
                "missing_column": header.replace(",Mz_Nmm", "") + "T12/L1,T12,L1,0,0,0,0,0,0,0,0\n"}
        extra[1] = _appliances(tmp_path, rows[extra[1]])
    if extra[0] == "--mps":
        extra[1] = str(tmp_path / extra[1])
    out = tmp_path / "out"
    if "out/" in extra[-1]:
        out.mkdir()
    args = ["equilibrium", str(POSTURE), "--subject", str(SUBJECT), "-o", str(out)]
    if "--step" not in extra:
        args += ["--step", "1"]
    code = main(args + extra)
    _assert_rejected(code, capsys, out)
    assert not (tmp_path / "model.txt").exists()


def _assert_rejected(code, capsys, out):
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err and "\n" not in err and "Traceback" not in err
    assert not out.exists() or not any(out.iterdir())
