"""Tables of the geometry stage: writers (atomic) and validated readers for the solvers.

Schemas (docs/geometry.md):

* primary.csv: step, body, X_mm, Y_mm, Z_mm, qw, qx, qy, qz, alpha_rad, beta_rad, gamma_rad and
  the 21 unique terms of the 6x6 pose covariance ``cov_<a>_<b>_<unit>`` for a <= b in
  (tx, ty, tz, rx, ry, rz); unit mm2, mm_rad or rad2. Angles are empty where the thesis
  convention cannot represent the orientation.
* secondary.csv: step, landmark, body, X_mm, Y_mm, Z_mm.
* consistency.csv: posture, body, landmark, distance_change_mm, flagged (a row whose landmark is
  the body name summarises the body).
* registration.csv: posture, step, X_mm, Y_mm, Z_mm, qw, qx, qy, qz and the 21 covariance terms:
  each measured posture's registration onto the sacrum and pelvis (``measured = G @ upright + g``)
  and its 6x6 covariance, the error common to all of the posture's poses.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from geometry.nodes import (
    CONSISTENCY_COLUMNS,
    COVARIANCE_COLUMNS,
    PRIMARY_COLUMNS,
    REGISTRATION_COLUMNS,
    SECONDARY_COLUMNS,
)
from spinal import bounds
from spinal.output import write_texts_atomic
from spinal.tables import Column, read_table, unit_quaternions

PRIMARY_FILE, SECONDARY_FILE, CONSISTENCY_FILE = "primary.csv", "secondary.csv", "consistency.csv"
REGISTRATION_FILE = "registration.csv"

PRIMARY_SCHEMA = (
    (Column("step", "int", minimum=0), Column("body", "str"))
    + tuple(Column(c, magnitude=bounds.WORLD_MM) for c in ("X_mm", "Y_mm", "Z_mm"))
    + tuple(Column(c) for c in ("qw", "qx", "qy", "qz"))
    + tuple(Column(c, empty_ok=True) for c in ("alpha_rad", "beta_rad", "gamma_rad"))
    + tuple(Column(c) for c in COVARIANCE_COLUMNS)
)
SECONDARY_SCHEMA = (Column("step", "int", minimum=0), Column("landmark", "str"), Column("body", "str"),
                    *(Column(c, magnitude=bounds.WORLD_MM) for c in ("X_mm", "Y_mm", "Z_mm")))
REGISTRATION_SCHEMA = (
    (Column("posture", "str"), Column("step", "int", minimum=0))
    + tuple(Column(c, magnitude=bounds.WORLD_MM) for c in ("X_mm", "Y_mm", "Z_mm"))
    + tuple(Column(c) for c in ("qw", "qx", "qy", "qz"))
    + tuple(Column(c) for c in COVARIANCE_COLUMNS)
)
CONSISTENCY_SCHEMA = (Column("posture", "str"), Column("body", "str"), Column("landmark", "str"),
                      Column("distance_change_mm", minimum=0), Column("flagged", "bool"))


def table_text(frame: pd.DataFrame, columns) -> str:
    """CSV text of a table with exactly ``columns`` in order (floats at full precision)."""
    return frame[list(columns)].to_csv(index=False, lineterminator="\n")


def write_node_tables(folder: str | Path, primary: pd.DataFrame, secondary: pd.DataFrame,
                      consistency: pd.DataFrame, registration: pd.DataFrame | None = None) -> list[Path]:
    """Write primary.csv, secondary.csv, consistency.csv (and registration.csv) into ``folder``.

    All are written to temporary files in the folder first; only when all are complete are they
    renamed over the old ones, so a failure leaves the earlier set untouched.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise OSError(f"{folder}: expected a folder for the node tables, found a file")
    texts = {PRIMARY_FILE: table_text(primary, PRIMARY_COLUMNS),
             SECONDARY_FILE: table_text(secondary, SECONDARY_COLUMNS),
             CONSISTENCY_FILE: table_text(consistency, CONSISTENCY_COLUMNS)}
    if registration is not None:
        texts[REGISTRATION_FILE] = table_text(registration, REGISTRATION_COLUMNS)
    return write_texts_atomic(folder, texts)


def read_primary(path: str | Path) -> pd.DataFrame:
    """Read and validate primary.csv (key: step, body)."""
    return unit_quaternions(read_table(path, PRIMARY_SCHEMA, key=("step", "body")))


def read_secondary(path: str | Path) -> pd.DataFrame:
    """Read and validate secondary.csv (key: step, landmark)."""
    return read_table(path, SECONDARY_SCHEMA, key=("step", "landmark"))


def read_consistency(path: str | Path) -> pd.DataFrame:
    """Read and validate consistency.csv (key: posture, landmark)."""
    return read_table(path, CONSISTENCY_SCHEMA, key=("posture", "landmark"), min_rows=0)


def read_registration(path: str | Path) -> pd.DataFrame:
    """Read and validate registration.csv (key: posture; no rows where nothing was measured)."""
    return unit_quaternions(read_table(path, REGISTRATION_SCHEMA, key=("posture",), min_rows=0))
