"""Orchestration of the reconciliation stage: node sets + landmarks -> reconciled/ tables and summary.

Used by ``spinal reconcile`` (on ``spinal nodes`` output) and by ``spinal run`` ([reconcile]).
The numerical work is :func:`solve.reconcile.reconcile`; here the inputs are read, the tables
laid out (the tables of ``spinal equilibrium`` for the reconciled posture, the landmark
adjustments, the group forces with standard errors) and the summary numbers made.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from geometry.rotations import matrix_to_quaternion
from solve.chain import ChainResult, CompleteModel
from solve.reconcile import ReconcileOptions, Reconciliation, reconcile
from spinal.errors import InputError
from spinal.output import json_ready

EQUILIBRIUM_TABLES = ("muscle_forces", "muscle_paths", "reactions", "loads", "residuals")


def reconcile_posture(model: CompleteModel, positions: np.ndarray, rotations: np.ndarray, measured: np.ndarray,
                      covariance: np.ndarray, options: ReconcileOptions, progress: bool = False,
                      upright_covariance: np.ndarray | None = None, **registrations) -> Reconciliation:
    """Reconcile the final step of node-set poses (S, B, ...) with the final posture's landmarks (L, 3);
    ``upright_covariance`` (B, 6, 6): the upright poses' (None: exact); ``registrations``:
    ``upright_registration`` and ``final_registration`` of :func:`solve.reconcile.reconcile`;
    ``progress``: a progress bar (on a terminal) over the SE reconciliations."""
    from tqdm import tqdm

    options = ReconcileOptions(**{**options.__dict__, "n_steps": len(positions) - 1})
    with tqdm(total=options.se_samples, desc="reconcile: SE fits", unit="fit",
              disable=None if progress and options.se_samples else True) as bar:
        return reconcile(model, (positions[0], rotations[0]), (positions[-1], rotations[-1]), measured, covariance,
                         options, progress=lambda done, total: bar.update(done - bar.n),
                         upright_covariance=upright_covariance, **registrations)


def pose_table(model: CompleteModel, positions: np.ndarray, rotations: np.ndarray) -> pd.DataFrame:
    """Primary nodes per step (step, body, X_mm, Y_mm, Z_mm, qw, qx, qy, qz): the postures/ schema."""
    n_s, n_b = positions.shape[:2]
    quat = matrix_to_quaternion(rotations.reshape(-1, 3, 3))
    return pd.DataFrame({"step": np.repeat(np.arange(n_s), n_b), "body": np.tile(model.body_names, n_s),
                         "X_mm": positions[..., 0].ravel(), "Y_mm": positions[..., 1].ravel(),
                         "Z_mm": positions[..., 2].ravel(), "qw": quat[:, 0], "qx": quat[:, 1], "qy": quat[:, 2],
                         "qz": quat[:, 3]})


def adjustment_table(model: CompleteModel, rec: Reconciliation, posture: str) -> pd.DataFrame:
    """One row per landmark used: measured, reconciled, adjustment (mm and SDs), suspect flag."""
    names = np.asarray(model.lp.layout.landmark_names)[rec.landmarks]
    bodies = np.asarray(model.body_names)[model.landmark_body[rec.landmarks]]
    adj = rec.adjustment_mm
    frame = pd.DataFrame({"posture": posture, "landmark": names, "body": bodies})
    for k, axis in enumerate("XYZ"):
        frame[f"measured_{axis}_mm"] = rec.measured[:, k]
    for k, axis in enumerate("XYZ"):
        frame[f"reconciled_{axis}_mm"] = rec.reconciled[:, k]
    for k, axis in enumerate("XYZ"):
        frame[f"adjust_{axis}_mm"] = adj[:, k]
    frame["adjust_mm"] = np.linalg.norm(adj, axis=1)
    stats = rec.statistics
    if stats is not None:
        for k, axis in enumerate("XYZ"):
            frame[f"adjust_{axis}_sd"] = stats.normalised[:, k]
        frame["largest_sd"] = np.abs(stats.normalised).max(axis=1)
        frame["suspect"] = np.isin(np.arange(len(names)), stats.suspects)
    return frame


def group_forces(layout, forces: np.ndarray) -> dict[str, float]:
    """Total strand force per muscle group, N."""
    groups = np.asarray(layout.strand_groups)
    return {g: float(forces[groups == g].sum()) for g in dict.fromkeys(layout.strand_groups)}


def group_table(model: CompleteModel, rec: Reconciliation, slack: ChainResult | None) -> pd.DataFrame:
    """Per muscle group: reconciled total force and its SE, and the slack LP's total at the measured posture.

    ``reconciled_se_N`` is the sampled SE where the reconciliation sampled one (``se_samples`` > 0),
    else the linearised; both are also given on their own (NaN where not computed), with the mean over
    the sampled reconciliations and the bias extrapolated from it (``Statistics.group_bias_estimate_N``),
    and the fraction of those reconciliations in which the group carries force.
    """
    layout = model.lp.layout
    recon = group_forces(layout, rec.strand_force_N)
    stats = rec.statistics

    def column(attribute: str) -> list[float]:
        """One of the statistics' (G,) group arrays in this table's group order (NaN where absent)."""
        values = getattr(stats, attribute) if stats is not None else None
        found = dict(zip(stats.group_names, values)) if values is not None else {}
        return [float(found.get(g, np.nan)) for g in recon]

    frame = pd.DataFrame({"group": list(recon), "reconciled_force_N": list(recon.values()),
                          "reconciled_se_N": column("group_se_best_N"),
                          "reconciled_se_linearised_N": column("group_se_N"),
                          "reconciled_se_sampled_N": column("group_se_sampled_N"),
                          "sampled_mean_N": column("group_sampled_mean_N"),
                          "bias_estimate_N": column("group_bias_estimate_N"),
                          "sampled_active_fraction": column("group_sampled_active")})
    if slack is not None:
        frame["slack_lp_force_N"] = list(group_forces(layout, slack.deformed.strand_force_N).values())
    return frame


def summary_numbers(model: CompleteModel, rec: Reconciliation, slack: ChainResult | None, posture: str) -> dict:
    """summary.json's ``reconcile`` block: status, global test, largest adjustments, group forces."""
    stats = rec.statistics
    adj = adjustment_table(model, rec, posture).sort_values("adjust_mm", ascending=False)
    numbers = {"status": rec.status, "message": rec.message, "steps": len(rec.history),
               "accepted_steps": int(sum(s.accepted for s in rec.history)),
               "relative_residual": rec.residual, "forces_source": rec.forces_source,
               "largest_slack": rec.result.largest_slack if rec.result is not None else None,
               "largest_adjustments_mm": {r.landmark: float(r.adjust_mm) for r in adj.head(5).itertuples()},
               "groups": group_table(model, rec, slack).to_dict(orient="records")}
    if stats is not None:
        numbers |= {"chi2": stats.chi2, "dof": stats.dof, "dof_reason": stats.dof_reason, "p_value": stats.p_value,
                    "gross_error_sd": model_threshold(rec), "suspects": adj.loc[adj["suspect"], "landmark"].tolist(),
                    "largest_normalised_sd": float(np.abs(stats.normalised).max()) if len(stats.normalised) else 0.0,
                    "not_identified_directions": stats.unidentified, "se_method": stats.se_method}
    return json_ready(numbers)              # strict JSON: a group without a sampled SE gets null, not NaN


def model_threshold(rec: Reconciliation) -> float | None:
    """The gross-error threshold the statistics used (SD)."""
    return float(rec.statistics.threshold_sd) if rec.statistics is not None else None


def summary_lines(numbers: dict) -> list[str]:
    """Console lines of the reconciliation."""
    lines = [f"reconcile: {numbers['status']}{' (' + numbers['message'] + ')' if numbers['message'] else ''}, "
             f"{numbers['steps']} steps, residual {_shown(numbers['relative_residual'], '.2e')} of the largest load"]
    if numbers.get("forces_source"):
        lines.append(f"reconcile: forces: {numbers['forces_source']}")
    if "chi2" in numbers:
        lines.append(f"reconcile: chi2 {numbers['chi2']:.1f} on {numbers['dof']} dof, "
                     f"p = {_shown(numbers['p_value'], '.3f')}; "
                     f"largest adjustment {max(numbers['largest_adjustments_mm'].values(), default=0):.4f} mm, "
                     f"largest normalised {numbers['largest_normalised_sd']:.2f} SD; suspects: "
                     f"{', '.join(numbers['suspects']) or 'none'}")
    if "se_method" in numbers:
        lines.append(f"reconcile: group-force SEs: {numbers['se_method']}")
    if "upright_error" in numbers:
        lines.append(f"reconcile: the upright's error: {numbers['upright_error']}")
    for g in numbers["groups"]:
        if (g["reconciled_force_N"] or 0) > 0 or (g.get("slack_lp_force_N") or 0) > 0:
            slack = f" (slack LP {_shown(g['slack_lp_force_N'], '.1f')} N)" if "slack_lp_force_N" in g else ""
            lines.append(f"reconcile: {g['group']:<22} {_shown(g['reconciled_force_N'], '8.1f')} +- "
                         f"{_shown(g['reconciled_se_N'], '.1f')} N" + slack)
    return lines


def _shown(value, spec: str) -> str:
    """A number of the summary (None where it was not finite) as text; no "-0.0" for a rounded zero."""
    if value is None:
        return "n/a"
    text = format(value, spec)
    return format(0.0, spec) if float(text) == 0.0 else text


def write_reconciled(folder: Path, model: CompleteModel, rec: Reconciliation, slack: ChainResult | None,
                     posture: str, numbers: dict) -> None:
    """reconciled/ tables into a (staging) folder."""
    folder.mkdir(parents=True, exist_ok=True)
    pose_table(model, rec.positions, rec.rotations).to_csv(folder / "poses.csv", index=False, float_format="%.17g")
    adjustment_table(model, rec, posture).to_csv(folder / "adjustments.csv", index=False, float_format="%.9g")
    group_table(model, rec, slack).to_csv(folder / "groups.csv", index=False, float_format="%.9g")
    if rec.result is not None:
        for name in EQUILIBRIUM_TABLES:
            rec.result.deformed.tables[name].to_csv(folder / f"{name}.csv", index=False, float_format="%.9g")
    (folder / "summary.json").write_text(json.dumps(numbers, indent=2) + "\n", encoding="utf-8")


def nodes_poses(nodes_dir: str | Path, bodies: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions (S, B, 3) and rotations (S, B, 3, 3) of primary.csv, steps 0..n, and the upright's
    (step 0) pose covariances (B, 6, 6) (tangent, mm and rad; zero for the bodies not in the file)."""
    from geometry.rotations import quaternion_to_matrix
    from spinal.lp_io import step_poses
    from spinal.nodes_io import PRIMARY_FILE, read_primary

    if Path(nodes_dir).is_file():
        raise InputError(nodes_dir, "not a folder", key="NODES_DIR",
                         expected="the output folder of spinal nodes (primary.csv in it)")
    path = Path(nodes_dir) / PRIMARY_FILE
    primary = read_primary(path)
    steps = sorted(set(int(s) for s in primary["step"]))
    if len(steps) < 2:
        raise InputError(path, "no final posture to reconcile", column="step",
                         expected="step 0 (the upright) and at least one step more", found=f"only step {steps[0]}")
    poses = [step_poses(primary, s, bodies) for s in steps]
    return (np.stack([p for p, _ in poses]), quaternion_to_matrix(np.stack([q for _, q in poses])),
            step_covariance(primary, steps[0], bodies))


_DIAGONAL = [int(k) for k in np.flatnonzero(np.equal(*np.triu_indices(6)))]   # cov_tx_tx .. cov_rz_rz


def step_covariance(primary: pd.DataFrame, step: int, bodies: pd.DataFrame) -> np.ndarray:
    """(B, 6, 6) pose covariances of one step of primary.csv in bodies.csv order (zero where absent);
    InputError naming the row of one that is not positive semi-definite."""
    position = {body: i for i, body in enumerate(bodies["body"])}
    out = np.zeros((len(bodies), 6, 6))
    for index in np.flatnonzero((primary["step"] == step).to_numpy()):
        body = primary["body"].iloc[index]
        if body in position:
            out[position[body]] = covariance_block(primary, int(index), f"the pose covariance of {body}")
    return out


def covariance_block(table: pd.DataFrame, index: int, what: str) -> np.ndarray:
    """The (6, 6) covariance of row ``index`` of a table with the 21 ``cov_*`` columns; InputError naming
    the row and the term most involved when it is not positive semi-definite."""
    from geometry.nodes import COVARIANCE_COLUMNS
    from spinal.tables import row_error

    rows, cols = np.triu_indices(6)
    block = np.zeros((6, 6))
    block[rows, cols] = block[cols, rows] = table[list(COVARIANCE_COLUMNS)].iloc[index].to_numpy(float)
    values, vectors = np.linalg.eigh(block)
    if values[0] < -1e-9 * max(np.abs(block).max(), 1e-300):
        raise row_error(table, index, _most_involved(vectors[:, 0]), f"{what} is not positive semi-definite",
                        expected="eigenvalues >= 0", found=f"smallest {values[0]:.3g}")
    return block


def _most_involved(vector: np.ndarray) -> str:
    """The diagonal covariance column (cov_tx_tx_mm2 .. cov_rz_rz_rad2) of the largest entry of a (6,) vector."""
    from geometry.nodes import COVARIANCE_COLUMNS

    return COVARIANCE_COLUMNS[_DIAGONAL[int(np.argmax(np.abs(vector)))]]


def nodes_registration(nodes_dir: str | Path) -> pd.DataFrame | None:
    """The nodes' registration.csv, read and checked, or None without it (node sets of an earlier version)."""
    from spinal.nodes_io import REGISTRATION_FILE, read_registration

    path = Path(nodes_dir) / REGISTRATION_FILE
    return read_registration(path) if path.exists() else None      # not a file: the reader says so


def upright_errors(table: pd.DataFrame | None, positions: np.ndarray, covariance: np.ndarray,
                   body_names=None) -> tuple[dict, str]:
    """The upright's error as the keywords of :func:`solve.reconcile.reconcile`, and how it was counted,
    from the upright's (step 0) row of the nodes' registration.csv (``table``, :func:`nodes_registration`;
    :func:`registered_upright`); without it (node sets of an earlier version) the pose covariances stay
    as they are, each body counting its own copy of the registration's error (conservative).
    InputError naming the row when the registration's share is larger than a body's pose covariance
    (each body's carries it)."""
    from geometry.rotations import quaternion_to_matrix
    from spinal.nodes_io import REGISTRATION_FILE
    from spinal.tables import row_error

    rows = [] if table is None else np.flatnonzero((table["step"] == 0).to_numpy())
    if not len(rows):
        return ({"upright_covariance": covariance},
                f"upright pose covariances per body ({REGISTRATION_FILE} without step 0, or absent)")
    index = int(rows[0])
    if len(rows) > 1:
        raise row_error(table, int(rows[1]), "step", "a second registration of the upright (step 0)",
                        expected="one row with step 0", found=f"{len(rows)} rows")
    registration = (quaternion_to_matrix(table[["qw", "qx", "qy", "qz"]].iloc[index].to_numpy(float)),
                    covariance_block(table, index, "the registration covariance"))
    errors = registered_upright(covariance, positions, registration)
    _check_share(table, index, errors, body_names)
    return errors, UPRIGHT_COUNTED


def _check_share(table: pd.DataFrame, index: int, errors: dict, body_names) -> None:
    """InputError naming the registration's row where a body's pose covariance less the registration's
    share (``errors``: :func:`registered_upright`'s) is not positive semi-definite, and the registration
    term most involved: of ``u = J' v`` (v: the offending direction), the largest ``u_i (Sigma_G u)_i``."""
    from spinal.tables import row_error

    own, shared = errors["upright_covariance"], errors["upright_registration"]
    values, vectors = np.linalg.eigh(own)
    larger = np.flatnonzero(values[:, 0] < -1e-9 * np.abs(own).max(axis=(1, 2), initial=0.0))
    if len(larger):
        b = int(larger[0])
        body = body_names[b] if body_names is not None and b < len(body_names) else f"body {b}"
        u = shared.jacobian[b].T @ vectors[b, :, 0]
        column = _most_involved(u * (shared.covariance @ u))
        raise row_error(table, index, column, f"the registration covariance is larger than the step-0 pose "
                        f"covariance of {body} in primary.csv, which carries it",
                        expected="the pose covariance less the registration's share positive semi-definite",
                        found=f"smallest eigenvalue {values[b, 0]:.3g}")


UPRIGHT_COUNTED = "upright fits' own covariances and their registration's common error"


def registered_upright(covariance: np.ndarray, positions: np.ndarray, registration) -> dict:
    """Keywords ``upright_covariance`` (the fits' own) and ``upright_registration`` of
    :func:`solve.reconcile.reconcile` from the node sets' step-0 covariances (B, 6, 6), poses (B, 3) mm and
    the upright's registration (G (3, 3), Sigma_G (6, 6)); its error is common to all bodies
    (geometry.nodes.split_registration_share)."""
    from geometry.nodes import split_registration_share
    from solve.reconcile_metric import SharedError

    own, jacobian = split_registration_share(covariance, positions, *registration)
    return {"upright_covariance": own, "upright_registration": SharedError(jacobian, registration[1])}


def final_readings(path, subject, label: str):
    """Measured landmarks (L, 3) and covariances (L, 3, 3) of one posture of LANDMARKS.csv, registered on
    its sacrum and pelvis landmarks into the upright frame (as ``spinal nodes`` registers its poses),
    with the registration's common error: geometry.nodes.RegisteredReadings."""
    from geometry.nodes import NodeInputError, body_model, upright_frame_readings
    from spinal.landmarks_io import read_landmarks, readings_error

    readings = read_landmarks(path, list(subject.landmarks["landmark"]))
    if label not in readings.postures:
        raise InputError(path, f"posture {label!r} not in the file", column="posture",
                         expected="one of " + ", ".join(readings.postures), found=label)
    k = readings.postures.index(label)
    bodies = body_model(subject.bodies, subject.landmarks)
    ground = bodies.ground[bodies.landmark_body]
    read = np.isfinite(readings.measured[k]).all(axis=1)
    if not read[~ground].any():
        raise readings_error(readings, k, None, "landmark", f"posture {label!r} has nothing to reconcile",
                             expected="at least one read landmark off the sacrum and pelvis",
                             found="only sacrum and pelvis landmarks")
    unseen = [name for b, name in enumerate(bodies.bodies)
              if not bodies.ground[b] and not read[bodies.landmark_body == b].any()]
    if unseen:
        import warnings

        from spinal.errors import InputWarning
        warnings.warn(f"{path}: posture {label!r} reads no landmark of {len(unseen)} bodies ({', '.join(unseen[:4])}"
                      f"{', ...' if len(unseen) > 4 else ''}): the equilibrium alone places them", InputWarning,
                      stacklevel=2)
    try:
        return upright_frame_readings(bodies, readings.measured[k], readings.covariance[k])
    except NodeInputError:
        raise readings_error(readings, k, None, "landmark", f"posture {label!r} cannot be registered to the "
                             "upright frame on its sacrum and pelvis landmarks", expected="at least 3 read",
                             found=int(read[ground].sum())) from None


def check_final_label(table: pd.DataFrame | None, final: str) -> None:
    """InputError when ``--final`` is not the nodes' final posture: the posture of the last step that
    their registration.csv (``table``, :func:`nodes_registration`) names (with only the upright's there,
    any label but the upright's passes); silent without the file."""
    from spinal.tables import row_error

    if table is None or not len(table):
        return
    steps = table["step"].astype(int).to_numpy()
    last = int(steps.max())
    rows = np.flatnonzero((table["posture"] == final).to_numpy())
    if (last > 0 and (not len(rows) or steps[rows[0]] != last)) or (last == 0 and len(rows)):
        index = int(rows[0]) if len(rows) else int(np.argmax(steps))
        named = ", ".join(table["posture"][steps == last])
        raise row_error(table, index, "posture", "--final is not the node sets' final posture",
                        expected=f"{named} (step {last}, the last)" if last > 0 else "a posture after step 0",
                        found=f"{final} (step {steps[rows[0]]})" if len(rows) else final)


def reconcile_stage(nodes_dir, landmarks_path, subject_dir, final: str, out, *, config=None, gross_error_sd=None,
                    max_iterations=None, se_samples=None) -> dict:
    """``spinal reconcile``: read, reconcile, write ``out`` atomically; returns the summary numbers."""
    from solve.chain import ChainSettings
    from spinal.config import chain_settings, load_config
    from spinal.output import check_inputs_outside, check_output_folder, staged_folder
    from spinal.subject import load_subject

    subject = load_subject(subject_dir)
    run_config = load_config(config) if config else None
    settings = chain_settings(run_config) if run_config else ChainSettings()
    options = reconcile_options(run_config.reconcile if run_config else None, gross_error_sd, max_iterations,
                                se_samples)
    check_output_folder(out, "reconcile")                    # before the work: a refused --out costs nothing
    check_inputs_outside(out, {"NODES_DIR": nodes_dir, "LANDMARKS.csv": landmarks_path, "--subject": subject_dir,
                               "--config": config})
    positions, rotations, upright_covariance = nodes_poses(nodes_dir, subject.bodies)
    registration = nodes_registration(nodes_dir)
    check_final_label(registration, final)
    errors, counted = upright_errors(registration, positions[0], upright_covariance, list(subject.bodies["body"]))
    readings = final_readings(landmarks_path, subject, final)
    model = CompleteModel.from_subject(subject, settings)
    slack = model.run(positions, rotations, flexion_fraction=1.0, tables=False)
    rec = reconcile_posture(model, positions, rotations, readings.points, readings.covariance, options,
                            progress=True, final_registration=final_error(readings), **errors)
    numbers = summary_numbers(model, rec, slack, final) | {"upright_error": counted}
    with staged_folder(out, "reconcile") as folder:
        write_reconciled(folder, model, rec, slack, final, numbers)
    return numbers


def final_error(readings):
    """The final readings' registration error as ``final_registration`` of :func:`solve.reconcile.reconcile`."""
    from solve.reconcile_metric import SharedError

    return SharedError(readings.jacobian, readings.registration_covariance)


def reconcile_options(section, gross_error_sd=None, max_iterations=None, se_samples=None) -> ReconcileOptions:
    """ReconcileOptions from a [reconcile] section (None: its defaults) and command-line overrides (None: not given)."""
    from spinal.config import ReconcileConfig

    section = ReconcileConfig() if section is None else section
    values = {"gross_error_sd": section.gross_error_sd, "max_iterations": section.max_iterations,
              "bar_rounds": section.bar_rounds, "tol": section.tol, "se_samples": section.se_samples,
              "se_seed": section.se_seed, "se_draw_scale": section.se_draw_scale}
    given = {"gross_error_sd": gross_error_sd, "max_iterations": max_iterations, "se_samples": se_samples}
    return ReconcileOptions(**values | {k: v for k, v in given.items() if v is not None})
