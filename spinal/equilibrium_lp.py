"""Stage 3 orchestration: the equilibrium LP of one posture (thesis ch. 6-7, MJJ2/MJJ4, 10.5).

Reads node sets or postures, builds the LP geometry of a step, moves known reactions to the
model's joint centres, solves and writes muscle_forces.csv, muscle_paths.csv, reactions.csv, loads.csv,
residuals.csv and summary.json; a study file (``.toml``) solves every case and step of it.
For ``spinal equilibrium`` (and the tests of the sample's thesis cases).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from geometry.rotations import cross
from solve.lp import CRITERIA, EquilibriumModel, Options, geometry_from_poses
from solve.lp.assemble import joint_points
from spinal.errors import InputError
from spinal.lp_io import (
    Case,
    read_appliances,
    read_known_reactions,
    read_node_source,
    read_study,
    step_landmarks,
    step_poses,
)
from spinal.output import check_inputs_outside, check_output_folder, inside, staged_folder, write_atomic

DEFAULT_SLACK_WEIGHT = 1000.0
OUTPUT_FILES = ("muscle_forces.csv", "muscle_paths.csv", "reactions.csv", "loads.csv", "residuals.csv",
                "summary.json")


def lp_options(criterion: str, reaction_weight: float, moment_weight: float | None, fraction: float,
             slack_weight: float | None, max_stress: float | None, head_by_muscles: bool = False) -> Options:
    if criterion not in CRITERIA:
        raise InputError(None, "unknown criterion", key="--criterion", expected=" or ".join(CRITERIA), found=criterion)
    try:
        options = Options(criterion=criterion, reaction_weight=reaction_weight, moment_weight_value=moment_weight,
                          flexion_fraction=fraction, slack_weight=slack_weight, max_stress_N_per_mm2=max_stress,
                          head_moments_by_muscles=head_by_muscles)
        options.moment_weight()
    except ValueError as exc:
        raise InputError(None, str(exc)) from None
    return options


def add_reaction_change(known: pd.DataFrame, change: pd.DataFrame) -> pd.DataFrame:
    """known + change per joint; the change's moment is moved to the known table's point first
    (M at P = M_change + (P_change - P) x F_change)."""
    out = known.copy()
    f = change[["Fx_N", "Fy_N", "Fz_N"]].to_numpy(float)
    shift = cross(change[["X_mm", "Y_mm", "Z_mm"]].to_numpy(float) - known[["X_mm", "Y_mm", "Z_mm"]].to_numpy(float), f)
    out[["Fx_N", "Fy_N", "Fz_N"]] = known[["Fx_N", "Fy_N", "Fz_N"]].to_numpy(float) + f
    out[["Mx_Nmm", "My_Nmm", "Mz_Nmm"]] = (known[["Mx_Nmm", "My_Nmm", "Mz_Nmm"]].to_numpy(float)
                                           + change[["Mx_Nmm", "My_Nmm", "Mz_Nmm"]].to_numpy(float) + shift)
    return out


def shifted_known_reactions(model: EquilibriumModel, geometry, table: pd.DataFrame) -> np.ndarray:
    """(J, 6) known reactions moved to the model's joint centres: M' = M + (P_given - P_model) x F."""
    force = table[["Fx_N", "Fy_N", "Fz_N"]].to_numpy(float)
    moment = table[["Mx_Nmm", "My_Nmm", "Mz_Nmm"]].to_numpy(float)
    given = table[["X_mm", "Y_mm", "Z_mm"]].to_numpy(float)
    moment = moment + cross(given - joint_points(model.layout, geometry), force)
    return np.concatenate([force, moment], axis=1)


def step_geometry(model: EquilibriumModel, subject, poses, secondary, step: int):
    positions, quaternions = step_poses(poses, step, subject.bodies)
    geometry = geometry_from_poses(model.layout, subject.landmarks, positions, quaternions)
    if secondary is not None:
        measured = step_landmarks(secondary, step, model.layout.landmark_names, geometry.landmark_position)
        geometry = geometry_from_poses(model.layout, subject.landmarks, positions, quaternions, measured)
    return geometry


def solve_step(model, subject, poses, secondary, step, options, *, dead_load_N=0.0, appliances=None,
               known=None, iis=False, mps=None):
    """Solve one step; returns the :class:`solve.lp.EquilibriumResult`."""
    if not np.isfinite(dead_load_N) or dead_load_N < 0:
        raise InputError(None, "dead load", key="--dead-load-N", expected="a finite value >= 0 (N)", found=dead_load_N)
    geometry = step_geometry(model, subject, poses, secondary, step)
    known_values = None if known is None else shifted_known_reactions(model, geometry, known)
    if mps:
        write_atomic(mps, lambda tmp: model.write_mps(geometry, options, tmp, dead_load_N=dead_load_N,
                                                      appliances=appliances, known_reactions=known_values))
    return model.solve(geometry, options, dead_load_N=dead_load_N, appliances=appliances,
                       known_reactions=known_values, iis=iis)


def write_outputs(result, folder: Path, extra: dict | None = None) -> None:
    """Write the six output files into ``folder`` (inside a staging folder: spinal.output.staged_folder)."""
    folder.mkdir(parents=True, exist_ok=True)
    for name in ("muscle_forces", "muscle_paths", "reactions", "loads", "residuals"):
        (folder / f"{name}.csv").write_text(result.tables[name].to_csv(index=False), encoding="utf-8")
    summary = result.summary() | (extra or {})
    (folder / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")


def active_table(result) -> str:
    """A short table of the active strands (force > 1e-6 N) by group and side."""
    mf = result.tables["muscle_forces"]
    active = mf[mf["force_N"] > 1e-6]
    if active.empty:
        return "no active strands"
    g = active.groupby(["group", "side"])["force_N"].agg(["count", "sum"]).reset_index()
    lines = [f"{'group':24s} {'side':4s} {'strands':>7s} {'force_N':>10s}"]
    lines += [f"{r.group:24s} {r.side:4s} {int(r['count']):7d} {r['sum']:10.1f}" for _, r in g.iterrows()]
    return "\n".join(lines)


def case_options(case: Case, step: int) -> Options:
    fraction = 0.0
    if case.full_flexion_step:
        fraction = min(max(step / case.full_flexion_step, 0.0), 1.0)
    return lp_options(case.criterion, case.reaction_weight, case.moment_weight, fraction, None, None)


def run_case(case: Case, subject, model: EquilibriumModel | None = None):
    """Solve every step of a study case; returns ``[(step, result), ...]``."""
    model = model or EquilibriumModel(subject.bodies, subject.landmarks, subject.muscles, subject.couplings)
    poses, secondary = read_node_source(case.posture)
    appliances = None if case.appliances is None else read_appliances(case.appliances)
    return [(step, solve_step(model, subject, poses, secondary, step, case_options(case, step),
                              dead_load_N=case.dead_load_N, appliances=appliances)) for step in case.steps]


def solve_study(path, subject, out: Path, sto: bool = False) -> pd.DataFrame:
    """Solve every case and step of a study file, then write each step's outputs and study_summary.csv.

    Everything is read and solved before anything is written; returns the summary table. ``sto``:
    also write each case's strand forces as ``<case>/strand_forces.sto`` (one row per step).
    """
    cases = read_study(path)
    check_output_folder(out, "equilibrium", "--out")
    check_inputs_outside(out, {"STUDY.toml": path} | {f"case.{c.name}.posture": c.posture for c in cases}
                         | {f"case.{c.name}.appliances": c.appliances for c in cases})
    rows, results = [], []
    model = EquilibriumModel(subject.bodies, subject.landmarks, subject.muscles, subject.couplings)
    for case in cases:
        for step, result in run_case(case, subject, model):
            results.append((case.name, f"step_{step}", result, {"case": case.name, "step": step}))
            rows.append({"case": case.name, "step": step, "status": result.status, "objective": result.objective,
                         "total_muscle_force_N": float(result.strand_force_N.sum()),
                         "max_residual": result.max_residual})
    table = pd.DataFrame(rows)
    with staged_folder(out, "equilibrium") as staging:
        for name, step, result, extra in results:
            write_outputs(result, inside(staging, name, path, f"case.{name}") / step, extra)
        if sto:
            from spinal.sto import write_sto

            for case in cases:
                mine = [(extra["step"], result) for _, _, result, extra in results if extra["case"] == case.name]
                write_sto(staging / case.name / "strand_forces.sto", f"{case.name} strand forces (spinal)",
                          [step for step, _ in mine], [result.tables["muscle_forces"] for _, result in mine])
        (staging / "study_summary.csv").write_text(table.to_csv(index=False), encoding="utf-8")
    return table


def known_reactions(model: EquilibriumModel, known_path, change_path) -> pd.DataFrame | None:
    """The known reactions (reactions.csv format), plus a reaction change when one is given; None without."""
    known = None if known_path is None else read_known_reactions(known_path, model.layout.joint_names)
    if change_path is None:
        return known
    if known is None:
        raise InputError(None, "a reaction change needs the reactions it changes", key="--reaction-change",
                         expected="--known-reactions as well")
    return add_reaction_change(known, read_known_reactions(change_path, model.layout.joint_names))


def solve_posture(subject, nodes, step: int, options: Options, *, dead_load_N: float = 0.0, appliances=None,
                  known=None, change=None, iis: bool = False, mps=None):
    """Read a node source (folder or posture CSV) and the optional tables, and solve one step.

    appliances, known, change : paths of the appliance forces, the known reactions and a reaction
    change (reactions.csv format), or None. Returns (EquilibriumResult, the known reactions used or None).
    """
    model = EquilibriumModel(subject.bodies, subject.landmarks, subject.muscles, subject.couplings)
    poses, secondary = read_node_source(nodes)
    loads = None if appliances is None else read_appliances(appliances)
    table = known_reactions(model, known, change)
    result = solve_step(model, subject, poses, secondary, step, options, dead_load_N=dead_load_N,
                        appliances=loads, known=table, iis=iis, mps=mps)
    return result, table
