"""Readers for the equilibrium stage: node sets, appliances, known reactions, study files.

Every reader goes through :func:`spinal.tables.read_table` and fails with one
:class:`~spinal.errors.InputError` line (file, row, column, expected vs found).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from solve.lp.criteria import CRITERIA
from spinal import bounds
from spinal.errors import InputError
from spinal.output import plain_name
from spinal.tables import Column, read_table, read_toml, row_error, unit_quaternions

#: a body's pose in the world: primary node (mm) and unit quaternion body -> world, scalar first
POSE_VALUE_COLUMNS = ("X_mm", "Y_mm", "Z_mm", "qw", "qx", "qy", "qz")
#: a posture file (docs/subject_schema.md, postures/<name>.csv)
POSE_COLUMNS = [Column("step", "int", minimum=0), Column("body", "str")] + [
    Column(c, magnitude=bounds.WORLD_MM) for c in ("X_mm", "Y_mm", "Z_mm")] + [
    Column(c) for c in ("qw", "qx", "qy", "qz")] + [
    Column(c, optional=True, empty_ok=True) for c in ("alpha_rad", "beta_rad", "gamma_rad")]
SECONDARY_COLUMNS = [Column("step", "int", minimum=0), Column("landmark", "str"), Column("body", "str")] + [
    Column(c, magnitude=bounds.WORLD_MM) for c in ("X_mm", "Y_mm", "Z_mm")]
APPLIANCE_COLUMNS = [Column("appliance", "str"), Column("kind", "str", choices=("force", "strut")),
                     Column("point", "str"), Column("other", "str", empty_ok=True, optional=True)] + [
    Column(c, empty_ok=True, optional=True, magnitude=bounds.FORCE_N) for c in ("Fx_N", "Fy_N", "Fz_N")] + [
    Column("force_N", empty_ok=True, optional=True, minimum=0.0, maximum=bounds.FORCE_N)]
REACTION_COLUMNS = [Column("joint", "str"), Column("superior_body", "str"), Column("inferior_body", "str")] + [
    Column(c, magnitude=bounds.WORLD_MM) for c in ("X_mm", "Y_mm", "Z_mm")] + [
    Column(c, magnitude=bounds.FORCE_N) for c in ("Fx_N", "Fy_N", "Fz_N")] + [
    Column(c, magnitude=bounds.FORCE_N * bounds.WORLD_MM) for c in ("Mx_Nmm", "My_Nmm", "Mz_Nmm")]
PRIMARY_FILES = ("primary.csv", "primary_nodes.csv")  # the geometry stage writes primary.csv (spinal nodes)
SECONDARY_FILES = ("secondary.csv", "secondary_nodes.csv")


def read_poses(path: str | Path) -> pd.DataFrame:
    """A posture file or the geometry stage's primary nodes: ``step, body, X_mm .. qz``."""
    return unit_quaternions(read_table(path, POSE_COLUMNS, key=("step", "body"), allow_extra=True))


def read_secondary(path: str | Path) -> pd.DataFrame:
    """Secondary nodes of the geometry stage: ``step, landmark, body, X_mm, Y_mm, Z_mm``."""
    return read_table(path, SECONDARY_COLUMNS, key=("step", "landmark"), allow_extra=True)


def step_poses(poses: pd.DataFrame, step: int, bodies: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Positions (B, 3) and quaternions (B, 4) of every body at ``step``, bodies.csv order.

    Sacrum and pelvis may be absent (they are fixed): their bodies.csv pose is used.
    """
    here = poses[poses["step"] == step]
    path = poses.attrs.get("path")
    if here.empty:
        steps = sorted(set(int(s) for s in poses["step"]))
        raise InputError(path, "no such step", column="step", expected=f"one of {steps}", found=step)
    by_body = here.set_index("body")
    cols = ["X_mm", "Y_mm", "Z_mm", "qw", "qx", "qy", "qz"]
    out = np.empty((len(bodies), 7))
    for i, (body, kind) in enumerate(zip(bodies["body"], bodies["kind"])):
        if body in by_body.index:
            out[i] = by_body.loc[body, cols].to_numpy(float)
        elif kind in ("sacrum", "pelvis"):
            out[i] = bodies.iloc[i][cols].to_numpy(float)
        else:
            raise InputError(path, f"body {body!r} missing at step {step}", column="body",
                             expected="a row for every movable body of the subject", found=None)
    unknown = sorted(set(by_body.index) - set(bodies["body"]))
    if unknown:
        raise InputError(path, "unknown body", column="body", expected="a body of bodies.csv", found=unknown[0])
    return out[:, :3], out[:, 3:]


def step_landmarks(secondary: pd.DataFrame | None, step: int, landmark_names, computed: np.ndarray) -> np.ndarray:
    """Measured secondary nodes at ``step`` (L, 3); landmarks not measured keep ``computed``."""
    if secondary is None:
        return computed
    here = secondary[secondary["step"] == step]
    index = {n: i for i, n in enumerate(landmark_names)}
    out = computed.copy()
    for k, name in enumerate(here["landmark"]):
        if name not in index:
            raise row_error(secondary, int(here.index[k]), "landmark", "unknown landmark",
                            expected="a landmark id of landmarks.csv", found=name)
    rows = np.array([index[n] for n in here["landmark"]], dtype=int)
    if rows.size:
        out[rows] = here[["X_mm", "Y_mm", "Z_mm"]].to_numpy(float)
    return out


def read_node_source(path: str | Path) -> tuple[pd.DataFrame, pd.DataFrame | None]:
    """A node set: a folder with primary.csv (+ secondary.csv), as ``spinal nodes`` writes it, or a
    posture CSV file.  The names primary_nodes.csv / secondary_nodes.csv are accepted too."""
    path = Path(path)
    if path.is_dir():
        primary = next((path / f for f in PRIMARY_FILES if (path / f).is_file()), None)
        if primary is None:
            raise InputError(path, "no primary nodes", expected=f"a file {PRIMARY_FILES[0]} in the folder")
        secondary = next((path / f for f in SECONDARY_FILES if (path / f).is_file()), None)
        return read_poses(primary), (read_secondary(secondary) if secondary is not None else None)
    return read_poses(path), None


def read_appliances(path: str | Path) -> pd.DataFrame:
    """Appliance forces (thesis 7.2.3): ``appliance, kind, point, other, Fx_N, Fy_N, Fz_N, force_N``.

    kind ``force``: Fx_N, Fy_N, Fz_N (world frame, N) at ``point`` (a landmark or body id);
    kind ``strut``: ``force_N`` pushing ``point`` and ``other`` apart (distraction rod).
    """
    table = read_table(path, APPLIANCE_COLUMNS, min_rows=1)
    for c in ("other", "Fx_N", "Fy_N", "Fz_N", "force_N"):
        if c not in table.columns:
            table[c] = "" if c == "other" else np.nan
    for i in range(len(table)):
        row = table.iloc[i]
        if row["kind"] == "force":
            for c in ("Fx_N", "Fy_N", "Fz_N"):
                if not np.isfinite(float(row[c])):
                    raise row_error(table, i, c, "force component missing", expected="a number (N)", found="")
        else:
            if not row["other"]:
                raise row_error(table, i, "other", "strut needs a second point", expected="a landmark id", found="")
            if not np.isfinite(float(row["force_N"])):
                raise row_error(table, i, "force_N", "strut force missing", expected="a number >= 0 (N)", found="")
    return table


def read_known_reactions(path: str | Path, joint_names) -> pd.DataFrame:
    """Known joint reactions (MJJ4 mode), reactions.csv schema, one row per joint of the model."""
    table = read_table(path, REACTION_COLUMNS, key=("joint",), allow_extra=True)
    names = list(joint_names)
    for i, joint in enumerate(table["joint"]):
        if joint not in names:
            raise row_error(table, i, "joint", "unknown joint", expected="one of " + ", ".join(names), found=joint)
    missing = [j for j in names if j not in set(table["joint"])]
    if missing:
        raise InputError(path, "joint missing", column="joint", expected="a row for every joint", found=missing[0])
    return table.set_index("joint").loc[names].reset_index()


@dataclass(frozen=True)
class Case:
    """One case of a study: options of the equilibrium solve and the steps to run."""

    name: str
    posture: Path
    steps: tuple[int, ...]
    criterion: str = "linear"
    reaction_weight: float = 1.0
    moment_weight: float | None = None
    full_flexion_step: int | None = None
    dead_load_N: float = 0.0
    appliances: Path | None = None
    description: str = ""
    extra: dict = field(default_factory=dict)


CASE_KEYS = {"posture": str, "steps": list, "criterion": str, "reaction_weight": (int, float),
             "moment_weight": (int, float), "full_flexion_step": int, "dead_load_N": (int, float),
             "appliances": str, "description": str}


def read_study(path: str | Path) -> list[Case]:
    """A study file (TOML): ``[case.<name>]`` tables with the keys of :class:`Case`.

    Paths are relative to the study file.  ``full_flexion_step`` sets the moment-weight schedule
    of thesis 7.1.3 (step / full_flexion_step); ``moment_weight`` overrides it. A case name becomes
    a folder of the output, so it must be a plain file name (no separators, not '.' or '..').
    """
    path = Path(path)
    data = read_toml(path, "an equilibrium study file")
    for key in data:
        if key != "case":
            raise InputError(path, "unknown key", key=key, expected="only [case.<name>] tables", found=key)
    cases = data.get("case")
    if not isinstance(cases, dict) or not cases:
        raise InputError(path, "no cases", key="case", expected="at least one [case.<name>] table")
    return [study_case(path, name, spec) for name, spec in cases.items()]


def study_case(path: Path, name: str, spec) -> Case:
    """One ``[case.<name>]`` table checked key by key (types, ranges, the name as a folder name)."""
    where = f"case.{name}"
    if not plain_name(name):
        raise InputError(path, "case name is not a plain folder name", key=where,
                         expected="letters, digits, '.', '-', '_' (no path separators, not '.' or '..')", found=name)
    if not isinstance(spec, dict):
        raise InputError(path, "not a table", key=where, expected=f"a [{where}] table", found=spec)
    for key, value in spec.items():
        if key not in CASE_KEYS:
            raise InputError(path, "unknown key", key=f"{where}.{key}", expected=", ".join(CASE_KEYS), found=key)
        if not isinstance(value, CASE_KEYS[key]) or isinstance(value, bool):
            raise InputError(path, "wrong type", key=f"{where}.{key}", expected=CASE_TYPES[key], found=value)
        if key in CASE_RANGES and not CASE_RANGES[key][0](value):
            raise InputError(path, "out of range", key=f"{where}.{key}", expected=CASE_RANGES[key][1], found=value)
    if "posture" not in spec or "steps" not in spec:
        raise InputError(path, "missing key", key=where, expected="posture and steps")
    steps = spec["steps"]
    if not steps or len(steps) > bounds.MAX_STEPS or not all(
            isinstance(s, int) and not isinstance(s, bool) and 0 <= s <= bounds.MAX_STEPS for s in steps):
        raise InputError(path, "bad steps", key=f"{where}.steps",
                         expected=f"1 to {bounds.MAX_STEPS} integers 0..{bounds.MAX_STEPS}", found=steps)
    if spec.get("criterion", "linear") not in CRITERIA:
        raise InputError(path, "unknown value", key=f"{where}.criterion", expected=", ".join(CRITERIA),
                         found=spec["criterion"])
    appliances = spec.get("appliances")
    return Case(name, path.parent / spec["posture"], tuple(steps), spec.get("criterion", "linear"),
                float(spec.get("reaction_weight", 1.0)),
                None if "moment_weight" not in spec else float(spec["moment_weight"]),
                spec.get("full_flexion_step"), float(spec.get("dead_load_N", 0.0)),
                None if appliances is None else path.parent / appliances, spec.get("description", ""))


def _finite_between(low: float, high: float, open_low: bool = False):
    return lambda v: math.isfinite(v) and (v > low if open_low else v >= low) and v <= high


CASE_TYPES = {"posture": "a path (string)", "steps": "a list of step numbers", "criterion": "a string",
              "reaction_weight": "a number", "moment_weight": "a number", "full_flexion_step": "an integer",
              "dead_load_N": "a number", "appliances": "a path (string)", "description": "a string"}
CASE_RANGES = {
    "reaction_weight": (_finite_between(0.0, bounds.OBJECTIVE_WEIGHT, True), f"> 0 and <= {bounds.OBJECTIVE_WEIGHT:g}"),
    "moment_weight": (_finite_between(0.0, bounds.OBJECTIVE_WEIGHT, True), f"> 0 and <= {bounds.OBJECTIVE_WEIGHT:g}"),
    "full_flexion_step": (lambda v: 1 <= v <= bounds.MAX_STEPS, f"an integer 1..{bounds.MAX_STEPS}"),
    "dead_load_N": (_finite_between(0.0, bounds.FORCE_N), f">= 0 and <= {bounds.FORCE_N:g} N"),
    "posture": (lambda v: 0 < len(v) <= 4096 and "\0" not in v, "a path without NUL bytes"),
    "appliances": (lambda v: 0 < len(v) <= 4096 and "\0" not in v, "a path without NUL bytes"),
}
