"""Write a subject folder (docs/subject_schema.md) made by ``spinal subject build`` or ``import-osim``.

The folder is written into a staging folder and moved into place only when every file is written
(:func:`spinal.output.staged_folder`); an existing folder is replaced only when it is an earlier
output of these commands (it holds ``report.csv``). Numbers are written at full precision
(shortest round-trip decimal), so the subject's world geometry is the one computed.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from geometry.rotations import matrix_to_quaternion
from spinal.errors import InputError
from spinal.lp_io import POSE_VALUE_COLUMNS
from spinal.output import staged_folder
from spinal.subject import FILE_KEYS, VERTEBRAE

REPORT_FILE = "report.csv"
BODY_COLUMNS = ["body", "kind", "inferior", *POSE_VALUE_COLUMNS, "height_mm", "weight_N", "com_x_mm", "com_y_mm",
                "com_z_mm"]


@dataclass
class SubjectTables:
    """Every table of a subject folder as DataFrames, the descriptor and the reports to write."""

    name: str
    body_weight_N: float
    tables: dict                   # FILE_KEYS -> DataFrame
    comments: dict                 # FILE_KEYS -> comment text (one or more lines)
    sources: dict                  # [sources] of subject.toml, strings
    reports: dict = field(default_factory=dict)   # file name -> DataFrame (report.csv first)


def body_rows(bodies: pd.DataFrame, rotation: dict, origin: dict) -> pd.DataFrame:
    """bodies.csv with the poses (rotation (3, 3) body -> world, origin (3,) mm) of every body."""
    out = bodies[["body", "kind", "inferior"]].copy()
    names = list(out["body"])
    out[["X_mm", "Y_mm", "Z_mm"]] = np.array([origin[b] for b in names])
    out[["qw", "qx", "qy", "qz"]] = matrix_to_quaternion(np.array([rotation[b] for b in names]))
    return out


def local_coordinates(world: np.ndarray, rotation: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Body-frame co-ordinates R^T (world - origin) of (N, 3) world points, mm."""
    return (np.asarray(world, float) - origin) @ rotation


def spine_length(world: dict) -> float:
    """T1 superior endplate to S1 superior endplate along the column (bodies and discs), mm."""
    below = list(VERTEBRAE[1:]) + ["sacrum"]
    ids = ["T1.endplate_sup"] + [lid for upper, lower in zip(VERTEBRAE, below)
                                 for lid in (f"{upper}.endplate_inf", f"{lower}.endplate_sup")]
    chain = np.array([world[lid] for lid in ids])
    return float(np.sum(np.linalg.norm(np.diff(chain, axis=0), axis=1)))


def disc_lengths(discs: pd.DataFrame, world: dict) -> np.ndarray:
    """Endplate-to-endplate distance of every disc row, mm."""
    return np.array([np.linalg.norm(world[a] - world[b])
                     for a, b in zip(discs["superior_landmark"], discs["inferior_landmark"])])


def upright_posture(bodies: pd.DataFrame) -> pd.DataFrame:
    """postures/upright.csv: step 0 = the poses of bodies.csv."""
    out = bodies[["body", *POSE_VALUE_COLUMNS]].copy()
    out.insert(0, "step", 0)
    return out


def subject_toml(made: SubjectTables, spine_length_mm: float) -> str:
    """subject.toml of the new folder."""
    sources = "\n".join(f"{key} = {_toml_string(value)}" for key, value in made.sources.items())
    files = "\n".join(f'{key} = "{key}.csv"' for key in FILE_KEYS)
    made_by = " ".join(str(made.sources.get("made_by", "")).split())      # one comment line
    return (f"# Made by spinal subject ({made_by}); see report.csv.\n\n"
            f"[subject]\nname = {_toml_string(made.name)}\nbody_weight_N = {made.body_weight_N!r}\n"
            f"spine_length_mm = {spine_length_mm!r}   # T1 superior to S1 superior endplate, along the column\n\n"
            f"[files]\n{files}\n\n[sources]\n{sources}\n")


def _toml_string(text: str) -> str:
    """A TOML basic string: JSON's escapes (\\", \\\\, \\n, \\uXXXX for every control character) are TOML's."""
    return json.dumps(str(text), ensure_ascii=False).replace("\x7f", "\\u007f")     # DEL too, which TOML forbids


def _csv_text(frame: pd.DataFrame, comment: str) -> str:
    head = "".join(f"# {line}".rstrip() + "\n" for line in comment.strip().splitlines())
    return head + frame.to_csv(index=False, lineterminator="\n")


def write_subject_folder(out: str | Path, made: SubjectTables, world: dict, validate=None,
                         source: str | Path | None = None) -> Path:
    """Write every file of the subject (and postures/upright.csv, the reports) into ``out``, atomically.

    ``world`` maps landmark ids to their upright world positions (mm), for the spine length;
    ``validate(folder)`` (e.g. :func:`spinal.subject.load_subject`) runs on the finished staging
    folder, so a subject that fails it replaces nothing; its error then names ``source`` (the
    landmarks or the model the subject is made from) and the file of the subject that would hold
    the value (not written).
    """
    with staged_folder(out, "subject") as folder:
        for key in FILE_KEYS:
            (folder / f"{key}.csv").write_text(_csv_text(made.tables[key], made.comments[key]), encoding="utf-8")
        (folder / "postures").mkdir()
        (folder / "postures" / "upright.csv").write_text(
            _csv_text(upright_posture(made.tables["bodies"]), "The subject's own upright posture (step 0)."),
            encoding="utf-8")
        (folder / "subject.toml").write_text(subject_toml(made, spine_length(world)), encoding="utf-8")
        for name, frame in made.reports.items():
            (folder / name).write_text(frame.to_csv(index=False, lineterminator="\n"), encoding="utf-8")
        if validate is not None:
            try:
                validate(folder)
            except InputError as exc:
                inner = str(exc).replace(str(folder), str(out))
                raise InputError(source, "the subject made from it fails validation (nothing was written): "
                                 + inner) from exc
    return Path(out)
