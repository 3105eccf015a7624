"""Hostile and malformed inputs to the newer commands: subject build / import-osim, calibrate --mode
projective|biplanar, setup export-dlt / import-dlt, the --sto outputs and the biplanar run config.

One workspace W is made per module (a copy of the sample subject as the template, upright landmarks,
the biplanar set-ups and their DLT coefficients, a run folder, a file spinal did not write); each
case writes its own files into a folder of its own beside W and runs the CLI in-process. Every case
expects exit status 2, one error line holding every ``expect`` fragment (the file or option, and the
row, line, column or key), no traceback, and no file of W or of the case's folder changed, added or
removed (content hashes; so no temporaries are left behind). One runs as a subprocess, to see the
console script print no traceback.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
import pytest

from spinal.dlt_files import export_dlt
from spinal.output import write_marker
from spinal.subject import load_subject, upright_landmarks
from stereo.dlt_exchange import export_coefficients
from stereo.setup import StereoSetup
from tests.reliability.helpers import SAMPLE, copy_subject, refused
from tests.subject import osim_model

MODEL = osim_model.model_xml()
BIPLANAR = SAMPLE / "biplanar"
SETUP = (BIPLANAR / "setup.toml").read_text(encoding="utf-8")
START = (BIPLANAR / "setup_start.toml").read_text(encoding="utf-8")
CAGE = (BIPLANAR / "cage.csv").read_text(encoding="utf-8")
CAGE_READINGS = (BIPLANAR / "cage_readings.csv").read_text(encoding="utf-8")
SCAN = "[scan]\nmm_per_pixel = 0.8\norientation = \"+x+y\"\nfilm_size_mm = [350.0, 900.0]\n"
RUN = (SAMPLE / "run_biplanar.toml").read_text(encoding="utf-8")
EXPORTED = export_coefficients(StereoSetup.from_toml(BIPLANAR / "setup.toml").projection_matrices, None)  # (11, 2)


def template_landmarks_csv() -> str:
    """LANDMARKS.csv of the template's own upright landmarks (posture 'upright'), full precision."""
    template = load_subject(SAMPLE)
    rows = [("upright", lid, *p) for lid, p in upright_landmarks(template.bodies, template.landmarks).items()]
    return pd.DataFrame(rows, columns=["posture", "landmark", "X_mm", "Y_mm", "Z_mm"]).to_csv(
        index=False, lineterminator="\n")


LANDMARKS = template_landmarks_csv()
LM_LINES = LANDMARKS.splitlines()
FIRST_ID = LM_LINES[1].split(",")[1]          # the landmark id of row 1


def sub(text: str, old: str, new: str, count: int = 1) -> str:
    """``text`` with ``old`` replaced by ``new``; the old text must be there."""
    if old not in text:
        raise LookupError(f"{old!r} not in the text")
    return text.replace(old, new, count)


def lm_cell(row: int, column: int, value: str) -> str:
    """LANDMARKS with the cell of data row ``row`` (1-based) and ``column`` (0-based) replaced."""
    lines = list(LM_LINES)
    cells = lines[row].split(",")
    cells[column] = value
    lines[row] = ",".join(cells)
    return "\n".join(lines) + "\n"


def coefficient_text(rows: int = 11, columns: int = 2, cell: tuple | None = None) -> str:
    """The biplanar set-up's DLT coefficients (film mm), ``rows`` x ``columns`` of them, one cell replaced."""
    table = [[repr(float(EXPORTED[r % 11, c % 2])) for c in range(columns)] for r in range(rows)]
    if cell is not None:
        table[cell[0]][cell[1]] = cell[2]
    return "".join(",".join(row) + "\n" for row in table)


def build(lm="{c}/lm.csv", posture="upright", weight="499", template="{w}/template", out="{c}/new"):
    return ["subject", "build", lm, "--posture", posture, "--body-weight-N", weight, "--template", template,
            "-o", out]


def osim(model="{c}/m.osim", template="{w}/template", out="{c}/new", rules=None):
    return ["subject", "import-osim", model, "--template", template, "-o", out] + (
        ["--rules", rules] if rules else [])


def calibrate(readings="{w}/biplanar/cage_readings.csv", phantom="{w}/biplanar/cage.csv",
              start="{w}/biplanar/setup_start.toml", mode="biplanar", out="{c}/fit.toml", extra=()):
    return ["calibrate", readings, "--phantom", phantom, "--setup", start, "--mode", mode, "-o", out, *extra]


def export(setup="{c}/s.toml", out="{c}/c.csv"):
    return ["setup", "export-dlt", setup, "-o", out]


def imp(coeffs="{c}/c.csv", out="{c}/s.toml", extra=()):
    return ["setup", "import-dlt", coeffs, "-o", out, *extra]


def run(config="{c}/run.toml", out="{c}/out", extra=()):
    return ["run", config, "--out", out, "--no-record", "--sto", *extra]


def equilibrium(subject="{w}/template", out="{c}/eq", extra=()):
    return ["equilibrium", f"{SAMPLE}/postures/flexion.csv", "--subject", subject, "--step", "0", "--sto",
            "-o", out, *extra]


def view(recording="{c}/r.rrd", extra=()):
    return ["view", recording, *extra]


@dataclass
class Case:
    id: str
    cls: str
    argv: list
    expect: tuple
    files: dict = field(default_factory=dict)     # name in the case folder -> str | bytes | ("link", target)


BILLION_LAUGHS = ('<?xml version="1.0"?>\n<!DOCTYPE lolz [<!ENTITY lol "lol">'
                  + "".join(f'<!ENTITY lol{i} "{("&lol" + str(i - 1) + ";") * 10 if i > 1 else "&lol;" * 10}">'
                            for i in range(1, 10))
                  + ']>\n<OpenSimDocument Version="40000"><Model name="m">&lol9;</Model></OpenSimDocument>\n')
EXTERNAL_ENTITY = ('<?xml version="1.0"?>\n<!DOCTYPE m [<!ENTITY secret SYSTEM "file:///etc/hostname">]>\n'
                   '<OpenSimDocument Version="40000"><Model name="&secret;"/></OpenSimDocument>\n')
INTERNAL_ENTITY = sub(MODEL, '<?xml version="1.0" encoding="UTF-8" ?>\n',
                      '<?xml version="1.0" encoding="UTF-8" ?>\n<!DOCTYPE m [<!ENTITY heavy "1.2">]>\n').replace(
    "<mass>1.2</mass>", "<mass>&heavy;</mass>", 1)
LM = {"lm.csv": LANDMARKS}
TEMPLATE_BAD_BODIES = "template_broken"      # a copy of the template with a broken bodies.csv (made per case)

CASES = [
    # ------------------------------------------------------------------ subject build: the landmark file
    Case("build_landmarks_missing", "missing file", build(lm="{c}/none.csv"), ("none.csv",)),
    Case("build_landmarks_folder", "folder for a file", build(lm="{w}/template"), ("template",)),
    Case("build_landmarks_empty", "empty file", build(), ("lm.csv",), {"lm.csv": ""}),
    Case("build_landmarks_header_only", "empty file", build(), ("lm.csv", "rows"), {"lm.csv": LM_LINES[0] + "\n"}),
    Case("build_landmarks_semicolons", "wrong delimiter", build(), ("lm.csv", "column"),
         {"lm.csv": LANDMARKS.replace(",", ";")}),
    Case("build_landmarks_tabs", "wrong delimiter", build(), ("lm.csv", "column"),
         {"lm.csv": LANDMARKS.replace(",", "\t")}),
    Case("build_landmarks_bom_missing_column", "BOM", build(), ("lm.csv", "'Z_mm'"),
         {"lm.csv": "\ufeff" + LANDMARKS.replace(",Z_mm", ",W_mm", 1)}),
    Case("build_landmarks_not_utf8", "encoding", build(), ("lm.csv",),
         {"lm.csv": LANDMARKS.encode() + b"\xff\xfe,x\n"}),
    Case("build_landmarks_text", "non-numeric", build(), ("lm.csv", "row 3", "'Y_mm'"),
         {"lm.csv": lm_cell(3, 3, "abc")}),
    Case("build_landmarks_nan", "non-finite", build(), ("lm.csv", "row 2", "'X_mm'"), {"lm.csv": lm_cell(2, 2, "nan")}),
    Case("build_landmarks_inf", "non-finite", build(), ("lm.csv", "row 5", "'Z_mm'"), {"lm.csv": lm_cell(5, 4, "inf")}),
    Case("build_landmarks_1e308", "physical bounds", build(), ("lm.csv", "row 4", "'X_mm'"),
         {"lm.csv": lm_cell(4, 2, "1e308")}),
    Case("build_landmarks_empty_cell", "missing value", build(), ("lm.csv", "row 6", "'Y_mm'"),
         {"lm.csv": lm_cell(6, 3, "")}),
    Case("build_landmarks_duplicate_id", "duplicate id", build(), ("lm.csv", "row 2", "landmark"),
         {"lm.csv": lm_cell(2, 1, FIRST_ID)}),
    Case("build_landmarks_unknown_body", "unknown id", build(), ("lm.csv", "row 7", "'landmark'", "Q9.tip"),
         {"lm.csv": lm_cell(7, 1, "Q9.tip")}),
    Case("build_landmarks_id_without_point", "unknown id", build(), ("lm.csv", "row 7", "'landmark'"),
         {"lm.csv": lm_cell(7, 1, "T3")}),
    Case("build_landmarks_missing_column", "missing column", build(), ("lm.csv", "'Z_mm'"),
         {"lm.csv": "\n".join(",".join(line.split(",")[:4]) for line in LM_LINES) + "\n"}),
    Case("build_landmarks_ragged_row", "ragged row", build(), ("lm.csv", "line 4"),
         {"lm.csv": sub(LANDMARKS, LM_LINES[3], LM_LINES[3] + ",1,2")}),
    Case("build_landmarks_few_vertebrae", "too few landmarks", build(), ("lm.csv", "posture"),
         {"lm.csv": "\n".join(line for line in LM_LINES if not line.split(",")[1].startswith(
             ("T2.", "T3.", "T4.", "T5.", "T6.", "T7.", "T8.", "T9.", "T1", "L"))) + "\n"}),
    Case("build_landmarks_one_line", "degenerate geometry", build(), ("lm.csv", "'landmark'", "posture upright"),
         {"lm.csv": "\n".join([LM_LINES[0]] + [",".join(line.split(",")[:2] + ["0", line.split(",")[3], "0"])
                                               for line in LM_LINES[1:]]) + "\n"}),
    Case("build_landmarks_symlink_loop", "symlink", build(lm="{c}/loop.csv"), ("loop.csv",),
         {"loop.csv": ("link", "loop.csv")}),
    Case("build_landmarks_dangling_link", "symlink", build(lm="{c}/dangling.csv"), ("dangling.csv",),
         {"dangling.csv": ("link", "nowhere.csv")}),
    Case("build_landmarks_path_5000", "long path", build(lm="{c}/" + "x" * 5000), ("LANDMARKS.csv",)),
    Case("build_landmarks_path_nul", "NUL in path", build(lm="{c}/lm\0.csv"), ("LANDMARKS.csv",)),
    Case("build_posture_unknown", "unknown label", build(posture="standing"), ("lm.csv", "'posture'", "standing"), LM),
    Case("build_posture_empty", "unknown label", build(posture=""), ("lm.csv", "'posture'"), LM),
    # ------------------------------------------------------------------ subject build: options and outputs
    Case("build_weight_zero", "option range", build(weight="0"), ("--body-weight-N",), LM),
    Case("build_weight_negative", "option range", build(weight="-1"), ("--body-weight-N",), LM),
    Case("build_weight_1e300", "option range", build(weight="1e300"), ("--body-weight-N",), LM),
    Case("build_weight_nan", "option range", build(weight="nan"), ("--body-weight-N",), LM),
    Case("build_weight_text", "option range", build(weight="heavy"), ("--body-weight-N",), LM),
    Case("build_template_missing", "missing file", build(template="{c}/nothing"), ("nothing",), LM),
    Case("build_template_is_file", "file for a folder", build(template="{c}/lm.csv"), ("lm.csv",), LM),
    Case("build_template_broken", "subject values", build(template="{c}/" + TEMPLATE_BAD_BODIES),
         ("bodies.csv", "row 2", "'weight_N'"), LM),
    Case("build_out_plain_file", "foreign output", build(out="{w}/notes.txt"), ("notes.txt", "--out"), LM),
    Case("build_out_template_itself", "foreign output", build(out="{w}/template"), ("template", "--out"), LM),
    Case("build_out_inside_template", "output inside input", build(out="{w}/template/patient"),
         ("patient", "--out", "template"), LM),
    Case("build_out_run_folder", "foreign output", build(out="{w}/run_out"), ("run_out", "--out", "spinal run"), LM),
    Case("build_out_data_folder", "foreign output", build(out="{w}/biplanar"), ("biplanar", "--out"), LM),
    Case("build_out_nul", "NUL in path", build(out="{c}/new\0x"), ("--out",), LM),
    Case("build_out_5000", "long path", build(out="{c}/" + "y" * 5000), ("--out",), LM),
    Case("build_out_unwritable", "permission denied", build(out="/proc/spinal_subject"), ("spinal_subject", "--out"),
         LM),
    # ------------------------------------------------------------------ subject import-osim
    Case("osim_missing", "missing file", osim(model="{c}/none.osim"), ("none.osim",)),
    Case("osim_folder", "folder for a file", osim(model="{w}/template"), ("template",)),
    Case("osim_empty", "empty file", osim(), ("m.osim", "line 1"), {"m.osim": ""}),
    Case("osim_truncated", "truncated", osim(), ("m.osim", "line"), {"m.osim": MODEL[: len(MODEL) // 2]}),
    Case("osim_billion_laughs", "XML entities", osim(), ("m.osim", "DOCTYPE"), {"m.osim": BILLION_LAUGHS}),
    Case("osim_external_entity", "XML entities", osim(), ("m.osim", "DOCTYPE"), {"m.osim": EXTERNAL_ENTITY}),
    Case("osim_internal_entity", "XML entities", osim(), ("m.osim", "DOCTYPE"), {"m.osim": INTERNAL_ENTITY}),
    # a byte that is not UTF-8 before the DTD, or a declaration naming another encoding, once let the
    # DOCTYPE scan stop at an error while the parser, reading the decoded text, expanded the entities
    Case("osim_entity_after_a_bad_byte", "XML entities", osim(), ("m.osim", "DOCTYPE"),
         {"m.osim": BILLION_LAUGHS.replace("?>\n", "?>\n<!-- \xff -->\n", 1).encode("latin-1")}),
    Case("osim_entity_under_a_false_encoding", "XML entities", osim(), ("m.osim", "DOCTYPE"),
         {"m.osim": BILLION_LAUGHS.replace('version="1.0"?>', 'version="1.0" encoding="UTF-16"?>', 1)}),
    Case("osim_csv_content", "not XML", osim(), ("m.osim", "line 1"), {"m.osim": LANDMARKS}),
    Case("osim_not_utf8", "encoding", osim(), ("m.osim",), {"m.osim": b"\xff\xfe<OpenSimDocument/>\xff"}),
    Case("osim_wrong_root", "not a model", osim(), ("m.osim", "<Skeleton>"), {"m.osim": "<Skeleton/>"}),
    Case("osim_version_2", "old format", osim(), ("m.osim", "'OpenSimDocument.Version'"),
         {"m.osim": sub(MODEL, 'Version="40000"', 'Version="20000"')}),
    Case("osim_version_text", "old format", osim(), ("m.osim", "'OpenSimDocument.Version'"),
         {"m.osim": sub(MODEL, 'Version="40000"', 'Version="four"')}),
    Case("osim_mass_nan", "non-finite", osim(), ("m.osim", "mass", "T1"),
         {"m.osim": sub(MODEL, '<Body name="T1"><mass>1.2', '<Body name="T1"><mass>nan')}),
    Case("osim_mass_negative", "physical bounds", osim(), ("m.osim", "mass", "T1"),
         {"m.osim": sub(MODEL, '<Body name="T1"><mass>1.2', '<Body name="T1"><mass>-1.2')}),
    Case("osim_mass_1e308", "physical bounds", osim(), ("m.osim", "mass", "T2"),
         {"m.osim": sub(MODEL, '<Body name="T2"><mass>1.2', '<Body name="T2"><mass>1e308')}),
    Case("osim_mass_centre_two_numbers", "wrong count", osim(), ("m.osim", "mass_center", "T3"),
         {"m.osim": sub(MODEL, '<Body name="T3"><mass>1.2</mass><mass_center>0.01 0.005 0',
                        '<Body name="T3"><mass>1.2</mass><mass_center>0.01 0.005')}),
    Case("osim_unknown_socket", "unknown id", osim(), ("m.osim", "socket"),
         {"m.osim": sub(MODEL, "/bodyset/T6</socket_parent_frame>", "/bodyset/T66</socket_parent_frame>")}),
    Case("osim_duplicate_body", "duplicate id", osim(), ("m.osim", "T4"),
         {"m.osim": sub(MODEL, '<Body name="T5">', '<Body name="T4">')}),
    Case("osim_default_value_nan", "non-finite", osim(), ("m.osim", "default_value"),
         {"m.osim": sub(MODEL, "<default_value>0.0", "<default_value>nan")}),
    Case("osim_symlink_loop", "symlink", osim(model="{c}/loop.osim"), ("loop.osim",),
         {"loop.osim": ("link", "loop.osim")}),
    Case("osim_rules_missing", "missing file", osim(rules="{c}/none.toml"), ("none.toml",), {"m.osim": MODEL}),
    Case("osim_rules_folder", "folder for a file", osim(rules="{w}/template"), ("template",), {"m.osim": MODEL}),
    Case("osim_rules_not_toml", "not TOML", osim(rules="{c}/r.toml"), ("r.toml",),
         {"m.osim": MODEL, "r.toml": "[groups\n"}),
    Case("osim_template_missing", "missing file", osim(template="{c}/nothing"), ("nothing",), {"m.osim": MODEL}),
    Case("osim_out_plain_file", "foreign output", osim(out="{w}/notes.txt"), ("notes.txt", "--out"), {"m.osim": MODEL}),
    Case("osim_out_template_itself", "foreign output", osim(out="{w}/template"), ("template", "--out"),
         {"m.osim": MODEL}),
    Case("osim_out_inside_template", "output inside input", osim(out="{w}/template/imported"),
         ("imported", "--out", "template"), {"m.osim": MODEL}),
    Case("osim_out_run_folder", "foreign output", osim(out="{w}/run_out"), ("run_out", "--out"), {"m.osim": MODEL}),
    # ------------------------------------------------------------------ calibrate --mode projective | biplanar
    Case("calibrate_five_points", "too few points", calibrate(readings="{c}/r.csv"), ("cage.csv", "column"),
         {"r.csv": "\n".join(CAGE_READINGS.splitlines()[:7]) + "\n"}),
    Case("calibrate_phantom_coplanar", "degenerate geometry", calibrate(phantom="{c}/cage.csv", mode="projective"),
         ("cage.csv", "column"), {"cage.csv": "point,X_mm,Y_mm,Z_mm\n" + "".join(
             f"{line.split(',')[0]},{line.split(',')[1]},{line.split(',')[2]},0\n" for line in CAGE.splitlines()[2:])}),
    Case("calibrate_phantom_duplicate", "duplicate id", calibrate(phantom="{c}/cage.csv"), ("cage.csv", "'point'"),
         {"cage.csv": sub(CAGE, "P1.2,", "P1.1,")}),
    Case("calibrate_phantom_nan", "non-finite", calibrate(phantom="{c}/cage.csv"), ("cage.csv", "row 3", "'Y_mm'"),
         {"cage.csv": sub(CAGE, "P1.3,-160.0000,68.0000", "P1.3,-160.0000,nan")}),
    Case("calibrate_readings_1e308", "physical bounds", calibrate(readings="{c}/r.csv"), ("r.csv", "row 1", "'x1_mm'"),
         {"r.csv": sub(CAGE_READINGS, "P1.1,-230.5901", "P1.1,1e308")}),
    Case("calibrate_readings_unknown_point", "unknown id", calibrate(readings="{c}/r.csv"), ("r.csv", "row 2", "point"),
         {"r.csv": sub(CAGE_READINGS, "P1.2,", "Q7.7,")}),
    Case("calibrate_readings_semicolons", "wrong delimiter", calibrate(readings="{c}/r.csv"), ("r.csv", "column"),
         {"r.csv": CAGE_READINGS.replace(",", ";")}),
    Case("calibrate_readings_one_film", "missing column", calibrate(readings="{c}/r.csv"), ("r.csv", "x2_mm"),
         {"r.csv": "\n".join(",".join(line.split(",")[:3]) for line in CAGE_READINGS.splitlines()[1:]) + "\n"}),
    Case("calibrate_start_axes_parallel", "scan/section inconsistent", calibrate(start="{c}/start.toml"),
         ("start.toml", "biplanar.frontal"),
         {"start.toml": sub(START, "frontal_detector_y = [0.0, 1.0, 0.0]", "frontal_detector_y = [1.0, 0.0, 0.0]")}),
    Case("calibrate_start_source_nan", "non-finite", calibrate(start="{c}/start.toml"),
         ("start.toml", "biplanar.lateral_source_mm"),
         {"start.toml": sub(START, "lateral_source_mm = [-1200.0,", "lateral_source_mm = [nan,")}),
    Case("calibrate_start_axis_text", "non-numeric", calibrate(start="{c}/start.toml"),
         ("start.toml", "biplanar.lateral_detector_x"),
         {"start.toml": sub(START, "lateral_detector_x = [0.0, 0.0, 1.0]", 'lateral_detector_x = ["z", 0.0, 1.0]')}),
    Case("calibrate_out_plain_file", "foreign output", calibrate(out="{w}/notes.txt"), ("notes.txt", "--out")),
    Case("calibrate_out_folder", "folder for a file", calibrate(out="{w}/template"), ("template",)),
    Case("calibrate_residuals_missing_folder", "missing folder",
         calibrate(extra=("--residuals", "{c}/no/such/res.csv")), ("res.csv", "--residuals")),
    # ------------------------------------------------------------------ setup export-dlt
    Case("export_setup_missing", "missing file", export(setup="{c}/none.toml"), ("none.toml",)),
    Case("export_setup_folder", "folder for a file", export(setup="{w}/template"), ("template",)),
    Case("export_biplanar_axis_zero", "scan/section inconsistent", export(), ("s.toml", "biplanar.frontal"),
         {"s.toml": sub(SETUP, "frontal_detector_x = [1.0, 0.0, 0.0]", "frontal_detector_x = [0.0, 0.0, 0.0]")}),
    Case("export_setup_not_toml", "not TOML", export(), ("s.toml",), {"s.toml": "[stereo\n"}),
    Case("export_matrix_short", "wrong count", export(), ("s.toml", "film1_matrix"),
         {"s.toml": SETUP.replace(SETUP.split("film1_matrix = ")[1].split("\n")[0], "[[1.0, 2.0, 3.0, 4.0]]")}),
    Case("export_matrix_text", "non-numeric", export(), ("s.toml", "film2_matrix"),
         {"s.toml": sub(SETUP, "film2_matrix = [[-0.014363774706368699", 'film2_matrix = [["a"')}),
    Case("export_matrix_1e308", "physical bounds", export(), ("s.toml", "film1_matrix"),
         {"s.toml": sub(SETUP, "film1_matrix = [[1500.2988434238648", "film1_matrix = [[1e308")}),
    Case("export_matrix_zero", "degenerate geometry", export(), ("s.toml", "film1_matrix"),
         {"s.toml": SETUP.replace(SETUP.split("film1_matrix = ")[1].split("\n")[0],
                                  "[[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]]")}),
    Case("export_scan_zero_pixel", "scan inconsistent", export(), ("s.toml", "mm_per_pixel"),
         {"s.toml": SETUP + "\n" + SCAN.replace("0.8", "0.0")}),
    Case("export_scan_orientation", "scan inconsistent", export(), ("s.toml", "orientation"),
         {"s.toml": SETUP + "\n" + SCAN.replace("+x+y", "+z+y")}),
    Case("export_scan_dpi_and_pixel", "scan inconsistent", export(), ("s.toml", "scan"),
         {"s.toml": SETUP + "\n" + SCAN + "dpi = 300\n"}),
    Case("export_out_plain_file", "foreign output", export(out="{w}/notes.txt"), ("notes.txt", "--out"),
         {"s.toml": SETUP}),
    Case("export_out_folder", "folder for a file", export(out="{w}/template"), ("template",), {"s.toml": SETUP}),
    Case("export_out_missing_folder", "missing folder", export(out="{c}/no/c.csv"), ("c.csv", "-o"), {"s.toml": SETUP}),
    Case("export_out_unwritable", "permission denied", export(out="/proc/spinal.csv"), ("spinal.csv", "cannot write"),
         {"s.toml": SETUP}),
    # ------------------------------------------------------------------ setup import-dlt
    Case("import_ten_rows", "wrong row count", imp(), ("c.csv", "row 11"), {"c.csv": coefficient_text(rows=10)}),
    Case("import_twelve_rows", "wrong row count", imp(), ("c.csv", "row 12"), {"c.csv": coefficient_text(rows=12)}),
    Case("import_text_cell", "non-numeric", imp(), ("c.csv", "row 4", "column '2'"),
         {"c.csv": coefficient_text(cell=(3, 1, "abc"))}),
    Case("import_nan_cell", "non-finite", imp(), ("c.csv", "row 2", "column '1'"),
         {"c.csv": coefficient_text(cell=(1, 0, "nan"))}),
    Case("import_1e308_cell", "physical bounds", imp(), ("c.csv", "row 9", "column '1'", "bound"),
         {"c.csv": coefficient_text(cell=(8, 0, "1e308"))}),
    Case("import_one_column", "missing column", imp(), ("c.csv", "column '2'"), {"c.csv": coefficient_text(columns=1)}),
    Case("import_ragged", "ragged row", imp(), ("c.csv", "row 5"),
         {"c.csv": coefficient_text(cell=(4, 1, "2.0,3.0"))}),
    Case("import_empty", "empty file", imp(), ("c.csv", "row"), {"c.csv": ""}),
    Case("import_semicolons", "wrong delimiter", imp(), ("c.csv", "row 1", "column '1'"),
         {"c.csv": coefficient_text().replace(",", ";")}),
    Case("import_not_utf8", "encoding", imp(), ("c.csv",), {"c.csv": b"\xff\xfe1.0,2.0\n" * 11}),
    Case("import_all_zero", "degenerate geometry", imp(), ("c.csv", "column '1'", "camera 1"),
         {"c.csv": "".join("0,0\n" for _ in range(11))}),
    Case("import_missing", "missing file", imp(coeffs="{c}/none.csv"), ("none.csv",)),
    Case("import_folder", "folder for a file", imp(coeffs="{w}/template"), ("template",)),
    Case("import_symlink_loop", "symlink", imp(coeffs="{c}/loop.csv"), ("loop.csv",),
         {"loop.csv": ("link", "loop.csv")}),
    Case("import_camera_absent", "unknown id", imp(extra=("--cameras", "1", "5")), ("c.csv", "column '5'"),
         {"c.csv": coefficient_text()}),
    Case("import_camera_zero", "unknown id", imp(extra=("--cameras", "0", "1")), ("c.csv", "column '0'"),
         {"c.csv": coefficient_text()}),
    Case("import_camera_twice", "duplicate id", imp(extra=("--cameras", "2", "2")), ("--cameras",),
         {"c.csv": coefficient_text()}),
    Case("import_scan_missing", "missing file", imp(extra=("--scan", "{c}/none.toml")), ("none.toml",),
         {"c.csv": coefficient_text()}),
    Case("import_scan_without_section", "missing section", imp(extra=("--scan", "{c}/scan.toml")),
         ("scan.toml", "scan"), {"c.csv": coefficient_text(), "scan.toml": "[stereo]\nview = \"AP\"\n"}),
    Case("import_scan_negative_pixel", "scan inconsistent", imp(extra=("--scan", "{c}/scan.toml")),
         ("scan.toml", "mm_per_pixel"), {"c.csv": coefficient_text(), "scan.toml": SCAN.replace("0.8", "-0.8")}),
    Case("import_scan_film_size_text", "scan inconsistent", imp(extra=("--scan", "{c}/scan.toml")),
         ("scan.toml", "film_size_mm"),
         {"c.csv": coefficient_text(), "scan.toml": SCAN.replace("[350.0, 900.0]", '["wide", 900.0]')}),
    Case("import_start_missing", "missing file", imp(extra=("--setup", "{c}/none.toml")), ("none.toml",),
         {"c.csv": coefficient_text()}),
    Case("import_biplanar_start_inconsistent", "scan/section inconsistent",
         imp(extra=("--setup", "{c}/start.toml", "--mode", "biplanar")), ("start.toml", "biplanar"),
         {"c.csv": coefficient_text(), "start.toml": sub(START, "lateral_detector_x = [0.0, 0.0, 1.0]",
                                                         "lateral_detector_x = [0.0, 1.0, 0.0]")}),
    Case("import_out_plain_file", "foreign output", imp(out="{w}/notes.txt"), ("notes.txt", "--out"),
         {"c.csv": coefficient_text()}),
    Case("import_out_is_input", "output is the input", imp(out="{c}/c.csv"), ("c.csv", "--out"),
         {"c.csv": coefficient_text()}),
    Case("import_out_folder", "folder for a file", imp(out="{w}/template"), ("template",),
         {"c.csv": coefficient_text()}),
    # ------------------------------------------------------------------ spinal view (refused before a server starts)
    Case("view_missing", "missing file", view("{c}/none.rrd"), ("none.rrd",)),
    Case("view_folder", "folder for a file", view("{w}/template"), ("template", "folder")),
    Case("view_empty", "empty file", view(), ("r.rrd", "recording"), {"r.rrd": b""}),
    Case("view_csv_content", "not a recording", view(), ("r.rrd", "recording"), {"r.rrd": LANDMARKS}),
    Case("view_symlink_loop", "symlink", view("{c}/loop.rrd"), ("loop.rrd",), {"loop.rrd": ("link", "loop.rrd")}),
    Case("view_path_nul", "NUL in path", view("{c}/r\0.rrd"), ("RECORDING.rrd",)),
    Case("view_port_privileged", "option range", view(extra=("--port", "80")), ("--port", "80"),
         {"r.rrd": b"RRF2" + bytes(60)}),
    Case("view_port_too_high", "option range", view(extra=("--port", "70000")), ("--port",),
         {"r.rrd": b"RRF2" + bytes(60)}),
    Case("view_proxy_port_negative", "option range", view(extra=("--proxy-port", "-1")), ("--proxy-port",),
         {"r.rrd": b"RRF2" + bytes(60)}),
    Case("view_port_text", "option range", view(extra=("--port", "http")), ("--port",), {"r.rrd": b"RRF2"}),
    # ------------------------------------------------------------------ --sto outputs and the biplanar run config
    Case("equilibrium_sto_out_subject", "foreign output", equilibrium(out="{w}/template"), ("template", "--out")),
    Case("equilibrium_sto_out_plain_file", "foreign output", equilibrium(out="{w}/notes.txt"), ("notes.txt",)),
    Case("equilibrium_sto_tab_in_strand", "bad id", equilibrium(subject="{c}/" + TEMPLATE_BAD_BODIES),
         ("muscles.csv", "'strand'")),
    Case("run_biplanar_readings_missing_columns", "missing column", run(), ("readings.csv", "'u_mm'")),
    Case("run_biplanar_setup_without_section", "missing section", run(), ("setup.toml", "biplanar")),
    Case("run_biplanar_posture_unknown", "unknown label", run(), ("run.toml", "geometry.final_posture", "flexion.9")),
    Case("run_biplanar_out_subject", "foreign output", run(out="{w}/template"), ("template", "--out")),
    Case("run_biplanar_out_data_folder", "foreign output", run(out="{w}/biplanar"), ("biplanar", "--out")),
]

# Extra preparation of a case folder beyond its files (c = the case folder, w = the workspace).
PREPARE = {
    "build_template_broken": lambda c, w: broken_template(c, "bodies.csv", ",5.489,", ",-5.489,"),
    "equilibrium_sto_tab_in_strand": lambda c, w: broken_template(c, "muscles.csv", "\nmultifidus.T1.L,",
                                                                  '\n"multifidus\tT1.L",'),
    "run_biplanar_readings_missing_columns": lambda c, w: biplanar_run(c, "readings.csv", ",x2_mm,y2_mm", ",u_mm,v_mm"),
    "run_biplanar_setup_without_section": lambda c, w: biplanar_run(c, "setup.toml", "[biplanar]", "[unused]"),
    "run_biplanar_posture_unknown": lambda c, w: biplanar_run(c, None, None, None, config=(
        'final_posture = "flexion.1"', 'final_posture = "flexion.9"')),
    "run_biplanar_out_subject": lambda c, w: biplanar_run(c, None, None, None),
    "run_biplanar_out_data_folder": lambda c, w: biplanar_run(c, None, None, None),
}


def broken_template(case: Path, name: str, old: str, new: str) -> None:
    folder = copy_subject(case / TEMPLATE_BAD_BODIES)
    path = folder / name
    text = path.read_text(encoding="utf-8")
    if old not in text:
        raise LookupError(f"{old!r} not in {name}")
    path.write_text(text.replace(old, new, 1), encoding="utf-8")


def biplanar_run(case: Path, name: str | None, old, new, config=None) -> None:
    """A biplanar run in the case folder: the subject files, the biplanar folder (one file edited), run.toml."""
    copy_subject(case)
    shutil.copytree(BIPLANAR, case / "biplanar")
    (case / "postures").mkdir()
    shutil.copy(SAMPLE / "postures" / "flexion.csv", case / "postures" / "flexion.csv")
    if name is not None:
        path = case / "biplanar" / name
        path.write_text(sub(path.read_text(encoding="utf-8"), old, new), encoding="utf-8")
    text = RUN if config is None else sub(RUN, *config)
    (case / "run.toml").write_text(text, encoding="utf-8")


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    """W: template (the sample subject), the biplanar set-ups, their coefficients, a run's output folder
    (marked), a file spinal did not write."""
    w = tmp_path_factory.mktemp("hostile")
    copy_subject(w / "template")
    shutil.copytree(BIPLANAR, w / "biplanar")
    export_dlt(w / "biplanar" / "setup.toml", w / "coeffs.csv")
    (w / "run_out").mkdir()
    (w / "run_out" / "summary.json").write_text("{}\n", encoding="utf-8")
    write_marker(w / "run_out", "run")
    (w / "notes.txt").write_text("a file spinal did not write\n", encoding="utf-8")
    return w


def case_folder(case: Case, w: Path) -> Path:
    """Where a case's own files go (outside W, so that each case hashes W and its own folder only)."""
    return w.parent / f"{w.name}-cases" / case.id


def prepare(case: Case, w: Path) -> list[str]:
    """Write the case's files into its own folder beside W; its argv with {w} and {c} filled in."""
    folder = case_folder(case, w)
    folder.mkdir(parents=True)
    for name, content in case.files.items():
        path = folder / name
        if isinstance(content, tuple):
            os.symlink(content[1], path)
        elif isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content, encoding="utf-8")
    if case.id in PREPARE:
        PREPARE[case.id](folder, w)
    return [a.replace("{w}", str(w)).replace("{c}", str(folder)) for a in case.argv]


def test_the_corpus_is_large_and_its_ids_unique():
    ids = [c.id for c in CASES]
    assert len(ids) == len(set(ids)) and len(ids) >= 80, len(ids)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_hostile_input_is_refused_in_one_line(case, workspace, capsys):
    argv = prepare(case, workspace)
    refused(argv, capsys, *case.expect, untouched=[workspace, case_folder(case, workspace)])


def test_the_console_script_prints_no_traceback(workspace):
    """The hostile XML through the installed entry point (a new interpreter): one line, exit 2."""
    case = next(c for c in CASES if c.id == "osim_billion_laughs")
    renamed = Case(f"{case.id}.subprocess", case.cls, case.argv, case.expect, case.files)
    argv = prepare(renamed, workspace)
    done = subprocess.run([sys.executable, "-m", "spinal.cli", *argv], capture_output=True, text=True, timeout=120)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert all(fragment in lines[0] for fragment in case.expect), lines
