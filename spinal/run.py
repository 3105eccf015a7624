"""``spinal run``: the complete model (thesis Fig. 77) from film readings to the deformed-posture LP.

film readings -> 3-D landmarks (stereo) -> node sets and increments (geometry) -> upright LP ->
structural analysis -> deformed-posture LP with known reactions and slack (solve), every stage's
tables, figures, the LPs as MPS, ``summary.json`` and ``recording.rrd`` written into one folder.

Everything is written into a staging folder beside the target and moved into place only when the
whole run succeeded (:func:`spinal.output.staged_folder`): a failed run leaves no partial files
and never overwrites an earlier good result.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from solve.chain import ChainResult, CompleteModel
from spinal import figures
from spinal.config import RunConfig, chain_settings
from spinal.errors import InputError
from spinal.output import staged_folder
from spinal.subject import Subject, load_subject
from spinal.tables import row_error

LOG = logging.getLogger("spinal.run")
OUTPUT_FILES = ("landmarks.csv", "nodes/primary.csv", "nodes/secondary.csv", "nodes/consistency.csv",
                "upright/muscle_forces.csv", "upright/muscle_paths.csv", "upright/reactions.csv", "upright/loads.csv",
                "upright/residuals.csv",
                "structural/applied_forces.csv", "structural/applied_forces_total.csv",
                "structural/element_forces.csv", "structural/joint_reactions.csv",
                "structural/joint_reactions_total.csv", "deformed/muscle_forces.csv", "deformed/muscle_paths.csv",
                "deformed/reactions.csv",
                "deformed/loads.csv", "deformed/residuals.csv", "known_reactions.csv", "upright.mps", "deformed.mps",
                "strand_forces.png", "reactions.png", "applied_forces.png", "slack.png", "summary.json",
                "recording.rrd", "run.log")


@dataclass(frozen=True)
class StereoStage:
    """What the stereo stage produced: readings, their corrected values, registrations, landmarks."""

    readings: object
    corrected: np.ndarray
    registrations: dict | None
    landmarks: pd.DataFrame
    lines: list[str]
    fiducials: dict | None = None       # posture -> ((M, 2) film 1, (M, 2) film 2) index marks as read, mm


def reconstruct_stage(config: RunConfig, setup) -> StereoStage:
    """Readings -> corrected readings -> 3-D landmarks with covariance (as ``spinal reconstruct``)."""
    from spinal.reconstruction import reconstruct_readings

    result = reconstruct_readings(config.stereo.readings, setup, config.stereo.setup, config.stereo.fiducials)
    readings = result.readings
    lines = [f"stereo: {len(result.points)} points from {readings.frame['posture'].nunique()} postures "
             f"({readings.mode} readings, {setup.mode} model, distortion "
             f"{'none' if setup.distortion is None else setup.distortion.model})"]
    for posture, pair in (result.registrations or {}).items():
        for film, reg in zip((1, 2), pair):
            lines.append(f"  registration {posture} film {film}: rotation {reg.rotation_deg:+.3f} deg, "
                         f"shift ({reg.matrix[0, 2]:+.3f}, {reg.matrix[1, 2]:+.3f}) mm, "
                         f"fiducial RMS residual {reg.rms_mm:.3f} mm")
    sd = np.sqrt(np.diagonal(result.covariance, axis1=1, axis2=2))
    lines.append(f"  median SD X {np.median(sd[:, 0]):.3f}, Y {np.median(sd[:, 1]):.3f}, "
                 f"Z {np.median(sd[:, 2]):.3f} mm; "
                 f"|{'y-parallax' if result.parallax.name == 'y_parallax_mm' else 'epipolar distance'}| median "
                 f"{np.median(np.abs(result.parallax)):.3f} mm")
    return StereoStage(readings, result.corrected, result.registrations, result.table, lines,
                       fiducial_readings(config, setup, readings))


def fiducial_readings(config: RunConfig, setup, readings) -> dict | None:
    """The index marks as read, per posture and film (for the recording), or None without a file."""
    if config.stereo.fiducials is None or setup.fiducials is None:
        return None
    from spinal.readings import fiducial_arrays, read_fiducials

    frame = read_fiducials(config.stereo.fiducials, setup.fiducials.ids)
    known = set(frame["posture"])
    return {p: fiducial_arrays(frame, p if p in known else "", setup.fiducials.ids)
            for p in readings.frame["posture"].unique() if p in known or known == {""}}


def lp_lines(name: str, result) -> list[str]:
    """A short summary of one LP solve, with units."""
    summary = result.summary()
    line = (f"{name} LP: {summary['status']}, objective {summary['objective']:.6g}, total muscle force "
            f"{summary['total_muscle_force_N']:.1f} N, max |Ax - b| {summary['max_residual']:.2e}")
    lines = [line]
    largest = summary.get("largest_slack")
    if largest:
        lines.append(f"  largest slack {largest['slack']:.4g} {largest['unit']} on {largest['row']} "
                     f"({largest['percent_of_equilibrant']:.3g} % of the equilibrant)")
        res = result.tables["residuals"]
        top = res[res["slack_abs"] > 0].nlargest(6, "slack_abs")
        lines.append(f"  slack per equation ({int((res['slack_abs'] > 0).sum())} of {len(res)} rows nonzero; all in "
                     "residuals.csv, slack.png): " + ", ".join(f"{r.row} {r.slack:+.4g} {r.unit}"
                                                                for r in top.itertuples()))
    forces = result.tables["muscle_forces"]
    active = forces[forces["force_N"] > 1e-6].groupby(["group", "side"])["force_N"].sum()
    if len(active):
        lines.append("  active: " + ", ".join(f"{g} {s} {f:.1f} N" for (g, s), f in active.items()))
    return lines


def structural_lines(result, model: CompleteModel) -> list[str]:
    """A short summary of the structural analysis."""
    total = result.applied_total
    force = np.linalg.norm(total[:, :3], axis=1)
    moment = np.linalg.norm(total[:, 3:], axis=1)
    names = model.structure.body_names
    i, j = int(np.argmax(force[:-1])), int(np.argmax(moment[:-1]))
    level = list(model.structure.level_names).index("L5/S1") if "L5/S1" in model.structure.level_names else -1
    lowest = result.joint_reaction_total[level]
    return [f"structural: {result.applied.shape[0]} increment(s); "
            f"largest applied force {force[i]:.2f} N on {names[i]}, "
            f"largest applied moment {moment[j]:.1f} N mm on {names[j]}",
            f"  {model.structure.level_names[level]} reaction change: F = ({lowest[0]:+.2f}, {lowest[1]:+.2f}, "
            f"{lowest[2]:+.2f}) N, "
            f"M = ({lowest[3]:+.1f}, {lowest[4]:+.1f}, {lowest[5]:+.1f}) N mm"]


def known_table(model: CompleteModel, known: np.ndarray, centres: np.ndarray) -> pd.DataFrame:
    """The reactions given to the deformed LP (NaN = left unknown), world frame, at the joint centres."""
    layout = model.lp.layout
    names = np.array(layout.body_names, dtype=object)
    table = pd.DataFrame({"joint": list(layout.joint_names), "superior_body": names[layout.joint_superior],
                          "inferior_body": names[layout.joint_inferior], "X_mm": centres[:, 0],
                          "Y_mm": centres[:, 1], "Z_mm": centres[:, 2]})
    for k, column in enumerate(("Fx_N", "Fy_N", "Fz_N", "Mx_Nmm", "My_Nmm", "Mz_Nmm")):
        table[column] = known[:, k]
    return table


def summary_numbers(result: ChainResult, stereo: StereoStage, nodes_lines: list[str], elapsed: float) -> dict:
    """summary.json: the key numbers of every stage (floats kept exact)."""
    deformed = result.deformed.summary()
    forces = result.deformed.tables["muscle_forces"].set_index("strand")["force_N"]
    top = {k: float(v) for k, v in forces.sort_values(ascending=False).head(5).items() if v > 0}
    return {"upright": result.upright.summary(), "deformed": deformed, "deformed_top_strands_N": top,
            "largest_slack": result.largest_slack, "largest_load_N": result.largest_load_N,
            "largest_slack_force_N": result.largest_slack_force_N,
            "largest_slack_moment_Nmm": result.largest_slack_moment_Nmm,
            "largest_slack_force_relative": result.largest_slack_force_N / max(result.largest_load_N, 1e-300),
            "landmarks": int(len(stereo.landmarks)), "nodes": nodes_lines,
            "applied_force_max_N": float(np.linalg.norm(result.structural.applied_total[:, :3], axis=1).max()),
            "elapsed_s": elapsed}


def write_tables(folder: Path, model: CompleteModel, subject: Subject, stereo: StereoStage, nodes_run,
                 result: ChainResult) -> None:
    """The stage tables (CSV) into the staging folder."""
    from spinal.nodes_io import write_node_tables
    from spinal.structural_analysis import result_tables

    write_node_tables(folder / "nodes", *nodes_run.tables())
    for name, lp in (("upright", result.upright), ("deformed", result.deformed)):
        (folder / name).mkdir()
        for table in ("muscle_forces", "muscle_paths", "reactions", "loads", "residuals"):
            lp.tables[table].to_csv(folder / name / f"{table}.csv", index=False, float_format="%.9g")
    (folder / "structural").mkdir()
    n_inc = result.structural.applied.shape[0]
    for name, table in result_tables(model.structure, subject, result.structural, n_inc).items():
        table.to_csv(folder / "structural" / name, index=False, float_format="%.9g")


def write_mps(folder: Path, model: CompleteModel, positions: np.ndarray, rotations: np.ndarray,
              result: ChainResult) -> None:
    """Both LPs in MPS (the thesis's APEX input format)."""
    s = model.settings
    model.lp.write_mps(model.geometry(positions[0], rotations[0]), model.options(0.0), folder / "upright.mps",
                       dead_load_N=s.dead_load_N, appliances=s.appliances)
    model.lp.write_mps(model.geometry(positions[-1], rotations[-1]), model.options(0.0, slack=True),
                       folder / "deformed.mps", dead_load_N=s.dead_load_N, appliances=s.appliances,
                       known_reactions=result.known_reactions)


def write_figures(folder: Path, result: ChainResult, structural_tables_dir: Path) -> None:
    figures.strand_forces_figure(result.upright.tables["muscle_forces"], result.deformed.tables["muscle_forces"],
                                 folder / "strand_forces.png")
    figures.reactions_figure(result.upright.tables["reactions"], result.deformed.tables["reactions"],
                             folder / "reactions.png")
    figures.applied_forces_figure(pd.read_csv(structural_tables_dir / "applied_forces_total.csv"),
                                  folder / "applied_forces.png")
    residuals = result.deformed.tables["residuals"]
    figures.slack_figure(residuals[residuals["kind"] == "equilibrium"], folder / "slack.png")


def poses_from_nodes(nodes) -> tuple[np.ndarray, np.ndarray]:
    """Positions (S, B, 3) and rotations (S, B, 3, 3) of the node sets, bodies.csv order."""
    return np.asarray(nodes.translation, float), np.asarray(nodes.rotation, float)


def run_complete_model(config: RunConfig, out: Path, *, record: bool = True, sto: bool = False) -> dict:
    """The whole chain into ``out`` (replaced atomically); returns summary.json's content.

    ``sto``: also write ``strand_forces.sto`` (OpenSim storage; rows: step 0 upright, step n deformed).
    """
    from spinal.node_sets import compute_nodes
    from stereo.setup import StereoSetup

    start = time.perf_counter()
    with staged_folder(out, "run") as folder:
        handler = logging.FileHandler(folder / "run.log", encoding="utf-8")
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
        LOG.addHandler(handler)
        try:
            numbers = _run_into(config, folder, record, start, compute_nodes, StereoSetup, sto)
        finally:
            LOG.removeHandler(handler)
            handler.close()
    return numbers


def _say(lines) -> None:
    for line in lines:
        LOG.info(line)


def _run_into(config, folder: Path, record: bool, start: float, compute_nodes, StereoSetup, sto: bool = False) -> dict:
    subject = load_subject(config.subject.path)
    _say([f"subject {subject.name}: {len(subject.muscles)} strands, {len(subject.discs)} levels"])
    setup = replace(StereoSetup.from_toml(config.stereo.setup), y_parallax_action=config.stereo.y_parallax)
    stereo = reconstruct_stage(config, setup)
    _say(stereo.lines)
    stereo.landmarks.to_csv(folder / "landmarks.csv", index=False, float_format="%.9g")
    g = config.geometry
    check_postures(config, set(stereo.landmarks["posture"]))
    try:
        nodes_run = compute_nodes(folder / "landmarks.csv", subject, steps=g.steps, upright=g.upright_posture,
                                  final=g.final_posture)
    except InputError as error:
        raise at_reading(error, folder, stereo.readings) from None
    nodes_lines = [f"geometry: {line}" for line in nodes_run.summary()]
    _say(nodes_lines)
    model = CompleteModel.from_subject(subject, chain_settings(config))
    positions, rotations = poses_from_nodes(nodes_run.nodes)
    result = model.run(positions, rotations, flexion_fraction=1.0)   # the deformed LP: lp.moment_weight_flexed
    _say(lp_lines("upright", result.upright) + structural_lines(result.structural, model)
         + lp_lines("deformed (known reactions, slack)", result.deformed))
    write_tables(folder, model, subject, stereo, nodes_run, result)
    if sto:
        from spinal.sto import write_sto

        write_sto(folder / "strand_forces.sto", f"{subject.name} strand forces (spinal run)", [0, g.steps],
                  [result.upright.tables["muscle_forces"], result.deformed.tables["muscle_forces"]])
    centres = result.deformed.tables["reactions"][["X_mm", "Y_mm", "Z_mm"]].to_numpy(float)
    known_table(model, result.known_reactions, centres).to_csv(folder / "known_reactions.csv", index=False,
                                                                float_format="%.9g")
    write_mps(folder, model, positions, rotations, result)
    write_figures(folder, result, folder / "structural")
    numbers = summary_numbers(result, stereo, nodes_run.summary(), time.perf_counter() - start)
    reconciled = None
    if config.reconcile.enabled:
        numbers["reconcile"], reconciled = reconcile_run(config, folder, subject, model, positions, rotations, result,
                                                         nodes_run)
    if record:
        from spinal.run_record import record_run
        record_run(folder / "recording.rrd", subject, stereo, nodes_run, model, positions, rotations, result, numbers,
                   summary_markdown(numbers), scans=config.stereo.scans, reconciled=reconciled)
    (folder / "summary.json").write_text(json.dumps(numbers, indent=2) + "\n", encoding="utf-8")
    return numbers


def reconcile_run(config: RunConfig, folder: Path, subject, model, positions, rotations, result, nodes_run):
    """[reconcile]: the final posture reconciled into ``folder/reconciled``, with the upright's error from
    the node sets (``nodes_run``: spinal.node_sets.NodesRun); its summary numbers and the Reconciliation."""
    from spinal.reconciliation import (
        UPRIGHT_COUNTED,
        final_error,
        final_readings,
        reconcile_options,
        reconcile_posture,
        registered_upright,
        summary_lines,
        write_reconciled,
    )
    from spinal.reconciliation import summary_numbers as reconcile_numbers

    label = config.geometry.final_posture
    nodes, steps = nodes_run.nodes, list(nodes_run.chosen.steps)     # the run measures step 0: its upright
    k = steps.index(0)
    errors = registered_upright(nodes.covariance[0], nodes.translation[0],
                                (nodes.registration.rotation[k], nodes.registration.covariance[k]))
    readings = final_readings(folder / "landmarks.csv", subject, label)
    rec = reconcile_posture(model, positions, rotations, readings.points, readings.covariance,
                            reconcile_options(config.reconcile), progress=True,
                            final_registration=final_error(readings), **errors)
    numbers = reconcile_numbers(model, rec, result, label) | {"upright_error": UPRIGHT_COUNTED}
    write_reconciled(folder / "reconciled", model, rec, result, label, numbers)
    _say(summary_lines(numbers))
    return numbers, rec


def at_reading(error: InputError, folder: Path, readings) -> InputError:
    """An error found in the run's own landmarks.csv, named at the user's readings file and line instead.

    landmarks.csv holds one row per reading, in the readings' order, so row R of one is row R of the other.
    """
    if error.path is None or Path(error.path).parent != folder:
        return error
    frame = readings.frame
    column = error.column if error.column in frame.columns else "landmark"
    where = f" (landmark reconstructed from this reading, {error.column})" if column != error.column else ""
    if error.row is None:
        return InputError(frame.attrs.get("path"), error.message + where, expected=error.expected, found=error.found)
    return row_error(frame, error.row - 1, column, error.message + where, expected=error.expected, found=error.found)


def check_postures(config: RunConfig, postures: set) -> None:
    """The config's upright and final posture labels name two different postures of the readings."""
    g = config.geometry
    for key, label in (("geometry.upright_posture", g.upright_posture), ("geometry.final_posture", g.final_posture)):
        if label not in postures:
            raise InputError(config.path, "posture not in the readings", key=key,
                             expected="one of " + ", ".join(sorted(postures)), found=label)
    if g.upright_posture == g.final_posture:
        raise InputError(config.path, "upright and final posture are the same", key="geometry.final_posture",
                         expected="a deformed posture other than the upright one", found=g.final_posture)


def summary_markdown(numbers: dict) -> str:
    """The text summary logged to the recording."""
    up, de = numbers["upright"], numbers["deformed"]
    largest = de.get("largest_slack") or {}
    return "\n".join([
        "# spinal run", "",
        f"* upright LP: **{up['status']}**, objective {up['objective']:.6g}, "
        f"muscle force {up['total_muscle_force_N']:.1f} N",
        f"* deformed LP (known reactions): **{de['status']}**, objective {de['objective']:.6g}",
        f"* largest slack: {numbers['largest_slack']:.4g} ({largest.get('row', '-')}, {largest.get('unit', '')}); "
        f"force rows {numbers['largest_slack_force_N']:.4g} N ({numbers['largest_slack_force_relative']:.3g} of the "
        f"largest load {numbers['largest_load_N']:.1f} N), moment rows {numbers['largest_slack_moment_Nmm']:.4g} N mm",
        f"* largest applied force (structural): {numbers['applied_force_max_N']:.2f} N", "",
        "## geometry", "", *[f"* {line}" for line in numbers["nodes"]]])
