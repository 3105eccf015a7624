"""Stage 2 orchestration: reconstructed landmarks -> primary and secondary node sets per step.

Reads LANDMARKS.csv and the optional prescribed poses, maps posture labels to steps, runs
``geometry.nodes.build_node_sets`` and turns its errors into one-line InputErrors naming the file,
row and column; for ``spinal nodes`` and ``spinal run`` alike.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from geometry.nodes import (
    BodyModel,
    NodeInputError,
    NodeSets,
    body_model,
    build_node_sets,
    consistency_table,
    primary_table,
    registration_table,
    secondary_table,
)
from geometry.pose import FitStatus
from geometry.rotations import matrix_to_quaternion, quaternion_to_matrix
from spinal import bounds
from spinal.errors import InputError
from spinal.landmarks_io import LandmarkReadings, read_landmarks, readings_error
from spinal.lp_io import POSE_COLUMNS
from spinal.tables import Column, read_table, row_error

UPRIGHT_LABEL = "upright"
QUATERNION_TOLERANCE = 1e-6  # |q| may differ from 1 by this much (then normalised)


@dataclass(frozen=True)
class PostureSteps:
    """Measured postures used, in reading order: indices into the readings, their steps and the final step."""

    indices: tuple
    steps: tuple
    final_step: int


def _trailing_number(label: str) -> int | None:
    if label.lower() == UPRIGHT_LABEL:
        return 0
    match = re.search(r"([0-9]+)$", label)
    if match is None:
        return None
    digits = match.group(1).lstrip("0") or "0"
    return int(digits) if len(digits) <= 9 else bounds.MAX_STEPS + 1      # too many steps in any case


def _chosen_pair(readings: LandmarkReadings, upright, final, steps) -> PostureSteps:
    """--upright/--final given: only those postures, at steps 0 and n."""
    chosen = []
    for option, label in (("--upright", upright), ("--final", final)):
        if label is None:
            continue
        if label not in readings.postures:
            raise InputError(readings.frame.attrs.get("path"), f"posture {label!r} of {option} not in the file",
                             column="posture", expected="one of " + ", ".join(readings.postures), found=label)
        chosen.append(readings.postures.index(label))
    final_step = steps or 1
    numbers = ([0] if upright is not None else []) + ([final_step] if final is not None else [])
    return PostureSteps(tuple(chosen), tuple(numbers), final_step)


def _final_step(readings: LandmarkReadings, numbers: list, steps) -> int:
    """The final step n from the numbered labels and --steps; sets the unnumbered label's step."""
    labels = readings.postures
    unnumbered = [k for k, n in enumerate(numbers) if n is None]
    if len(unnumbered) > 1:
        raise readings_error(readings, unnumbered[1], None, "posture", "more than one posture without a step number",
                             expected="labels ending in their step number (e.g. flexion.2), at most one without",
                             found=labels[unnumbered[1]])
    largest = max([n for n in numbers if n is not None], default=0)
    if unnumbered:
        final_step = steps or max(largest, 1)
        if final_step <= largest and largest > 0:
            raise readings_error(readings, unnumbered[0], None, "posture", "final posture without a step number",
                                 expected=f"--steps greater than the numbered steps (largest {largest})",
                                 found=labels[unnumbered[0]])
        numbers[unnumbered[0]] = final_step
        return final_step
    if steps is not None and steps != largest:
        raise InputError(readings.frame.attrs.get("path"), "--steps disagrees with the posture labels", key="--steps",
                         expected=f"{largest} (the largest step number in column 'posture') or no --steps", found=steps)
    return largest


def posture_steps(readings: LandmarkReadings, upright: str | None, final: str | None,
                  steps: int | None) -> PostureSteps:
    """Map posture labels to steps (see the --upright/--final/--steps help); InputError on conflicts."""
    if steps is not None and steps < 1:
        raise InputError(None, "bad option", key="--steps", expected="a whole number >= 1", found=steps)
    if upright is not None or final is not None:
        return _chosen_pair(readings, upright, final, steps)
    numbers = [_trailing_number(label) for label in readings.postures]
    for k, n in enumerate(numbers):            # a step per increment: the label's number is a count of them
        if n is not None and n > bounds.MAX_STEPS:
            raise readings_error(readings, k, None, "posture", "step number of the posture label out of range",
                                 expected=f"a trailing step number of at most {bounds.MAX_STEPS}",
                                 found=readings.postures[k])
    final_step = _final_step(readings, numbers, steps)
    seen = {}
    for k, n in enumerate(numbers):
        if n in seen:
            raise readings_error(readings, k, None, "posture", "two postures for one step",
                                 expected=f"one posture per step (step {n} is also {readings.postures[seen[n]]!r})",
                                 found=readings.postures[k])
        seen[n] = k
    return PostureSteps(tuple(range(len(numbers))), tuple(numbers), final_step)


def read_prescribed(path: str, model: BodyModel) -> dict:
    """Prescribed primary nodes per step: dict step -> (rotation (B, 3, 3), translation (B, 3)), NaN where not given."""
    frame = read_table(path, [Column("body", "str", choices=model.bodies) if c.name == "body" else c
                              for c in POSE_COLUMNS], key=("step", "body"))
    quat = frame[["qw", "qx", "qy", "qz"]].to_numpy(dtype=float)
    norm = np.linalg.norm(quat, axis=1)
    bad = np.flatnonzero(np.abs(norm - 1) > QUATERNION_TOLERANCE)
    if bad.size:
        raise row_error(frame, int(bad[0]), "qw", "not a unit quaternion",
                        expected=f"|q| = 1 within {QUATERNION_TOLERANCE:g}", found=f"|q| = {norm[bad[0]]:.9g}")
    rotation = quaternion_to_matrix(quat)
    translation = frame[["X_mm", "Y_mm", "Z_mm"]].to_numpy(dtype=float)
    index = {b: i for i, b in enumerate(model.bodies)}
    out = {}
    for step in sorted(set(int(s) for s in frame["step"])):
        rows = np.flatnonzero(frame["step"].to_numpy() == step)
        r, t = np.full((len(model.bodies), 3, 3), np.nan), np.full((len(model.bodies), 3), np.nan)
        where = [index[b] for b in frame["body"].iloc[rows]]
        r[where], t[where] = rotation[rows], translation[rows]
        out[step] = (r, t)
    return out


def translate_error(error: NodeInputError, readings: LandmarkReadings, chosen: PostureSteps, poses) -> InputError:
    """A one-line InputError naming file, row and column for a geometry NodeInputError."""
    path = readings.frame.attrs.get("path")
    if error.kind == "no_step0":
        first = readings.first_row(chosen.indices[0]) if chosen.indices else 0
        return row_error(readings.frame, first, "posture", "no step 0 (upright posture)",
                         expected="a posture labelled 'upright' or ending in 0, or --upright LABEL",
                         found=", ".join(readings.postures))
    if error.posture is None:
        return InputError(poses or path, str(error), column="step" if poses else "posture")
    k = chosen.indices[error.posture]
    read = [i for i in error.landmarks if readings.rows[k, i] >= 0]
    hint = " (give --poses with --mode mixed for a prescribed primary node)" if error.kind == "too_few" else ""
    return readings_error(readings, k, read[0] if read else None, "landmark",
                          f"posture {readings.postures[k]}: {error}{hint}")


def collinear_warnings(nodes: NodeSets, labels) -> list[str]:
    """Warnings for bodies whose landmarks are nearly collinear."""
    if nodes.fits is None:
        return []
    out = []
    for k, b in zip(*np.nonzero(nodes.fits.status == FitStatus.COLLINEAR)):
        out.append(f"posture {labels[k]}: landmarks of {nodes.model.bodies[b]} nearly collinear "
                   f"(spread ratio {nodes.fits.spread_ratio[k, b]:.3g}); "
                   "rotation about their line is poorly determined")
    return out


def summary_lines(nodes: NodeSets, labels, steps) -> list[str]:
    """Per posture: fitted vertebrae, RMS fit residual (mm) and flagged landmarks."""
    model = nodes.model
    movable = ~model.ground
    lines = []
    flagged = {}
    if nodes.consistency is not None:
        for row, k in enumerate(nodes.consistency_postures):
            marks = np.flatnonzero(nodes.consistency.flagged[row])
            flagged[k] = [model.landmarks[i] for i in marks]
    for k, label in enumerate(labels):
        step = steps[k]
        used = nodes.source[step] == "fit"
        fitted = int(np.sum(used & movable))
        if nodes.fits is not None and used.any():
            n = nodes.fits.n_points[k][used]
            rms = float(np.sqrt(np.sum(nodes.fits.rms_residual_mm[k][used] ** 2 * n) / np.sum(n)))
            fit_text = f"RMS fit residual {rms:.3f} mm"
        else:
            fit_text = "no fits"
        marks = flagged.get(k)
        listed = (": " + ", ".join(marks[:6]) + (" ..." if len(marks) > 6 else "")) if marks else ""
        flag_text = ("reference posture for the consistency check" if k == nodes.reference_posture else
                     "not checked" if marks is None else
                     f"{len(marks)} flagged landmark(s)" + listed)
        given = int(np.sum((nodes.source[step] == "prescribed") & movable))
        given_text = f", {given} prescribed" if given else ""
        lines.append(f"posture {label} (step {step}): {fitted} of {int(movable.sum())} vertebrae fitted{given_text}, "
                     f"{fit_text}, {flag_text}")
    interpolated = [int(s) for s in nodes.steps if "interpolated" in set(nodes.source[s])]
    if interpolated:
        lines.append(f"steps {', '.join(map(str, interpolated))} interpolated "
                     "(SO(3) per level, composed from the sacrum)")
    if nodes.consistency is not None:
        estimate = np.nanmedian(nodes.consistency.body_error_estimate_mm[:, movable])
        lines.append(f"rigid-body consistency: median per-point error estimate {estimate:.3f} mm "
                     f"(chi2 tolerance {nodes.consistency.tolerance_chi2:.1f}, 3 dof)")
    return lines


@dataclass(frozen=True)
class NodesRun:
    """Result of :func:`compute_nodes`: node sets, the readings and the posture-to-step map."""

    nodes: NodeSets
    readings: LandmarkReadings
    chosen: PostureSteps

    @property
    def labels(self) -> list[str]:
        """Posture labels used, in the order of ``chosen.steps``."""
        return [self.readings.postures[k] for k in self.chosen.indices]

    def tables(self):
        """(primary, secondary, consistency, registration) DataFrames (schemas in docs/geometry.md)."""
        return (primary_table(self.nodes), secondary_table(self.nodes), consistency_table(self.nodes, self.labels),
                registration_table(self.nodes, self.labels, self.chosen.steps))

    def summary(self) -> list[str]:
        """Warnings (nearly collinear landmarks) and the per-posture summary lines."""
        warnings = [f"warning: {w}" for w in collinear_warnings(self.nodes, self.labels)]
        return warnings + summary_lines(self.nodes, self.labels, self.chosen.steps)


def compute_nodes(landmarks, subject, *, steps=None, upright=None, final=None, poses=None, mode=None) -> NodesRun:
    """Node sets from a LANDMARKS.csv file and a subject (folder path or loaded Subject).

    Options as on the command line (``spinal nodes --help``); raises InputError for bad input.
    """
    if isinstance(subject, (str, bytes)) or hasattr(subject, "__fspath__"):
        from spinal.subject import load_subject  # deferred: only needed when given a path
        subject = load_subject(subject)
    model = body_model(subject.bodies, subject.landmarks)
    readings = read_landmarks(landmarks, model.landmarks)
    mode = mode or ("mixed" if poses else "landmarks")
    if mode != "landmarks" and not poses:
        raise InputError(None, f"--mode {mode} needs prescribed primary nodes", key="--poses",
                         expected="a POSTURE.csv file", found="none")
    prescribed = read_prescribed(poses, model) if poses else None
    chosen = posture_steps(readings, upright, final, steps)
    final_step = chosen.final_step
    if prescribed and mode == "primary" and steps is None:
        final_step = max(final_step, max(prescribed))
    if prescribed:  # poses beyond the final step are not part of this movement
        prescribed = {step: pose for step, pose in prescribed.items() if step <= final_step}
    k = list(chosen.indices)
    try:
        nodes = build_node_sets(model, final_step, measured=readings.measured[k], covariance=readings.covariance[k],
                                measured_steps=chosen.steps, prescribed=prescribed, mode=mode)
    except NodeInputError as error:
        raise translate_error(error, readings, chosen, poses) from None
    return NodesRun(nodes, readings, chosen)


def record_nodes(path, result: NodesRun) -> None:
    """Write the stage's rerun recording (entity tree of spinal.record) to ``path`` atomically."""
    from spinal.run_record import record_stage  # deferred: rerun is only needed with --record

    nodes, model = result.nodes, result.nodes.model
    frames = {b: model.body_frame[model.landmark_body == i] for i, b in enumerate(model.bodies)}
    quats = matrix_to_quaternion(nodes.rotation)
    measured_at = {step: n for n, step in enumerate(result.chosen.steps)}

    def log(recorder) -> None:
        for step in nodes.steps:
            recorder.set_step(int(step))
            if int(step) in measured_at and nodes.registration is not None:
                n = measured_at[int(step)]
                k = result.chosen.indices[n]
                read = np.isfinite(result.readings.measured[k, :, 0])
                points, cov = nodes.registered_landmarks(result.readings.measured[k][read],
                                                         result.readings.covariance[k][read], n)
                recorder.landmarks(points, [model.landmarks[i] for i in np.flatnonzero(read)], cov)
            recorder.vertebrae(model.bodies, nodes.translation[step], quats[step], frames)
        lines = result.summary()
        recorder.summary("## spinal nodes\n\n" + "\n".join(f"- {line}" for line in lines),
                         {"geometry.steps": int(nodes.steps[-1]),
                          "geometry.flagged_landmarks": int(0 if nodes.consistency is None
                                                            else nodes.consistency.flagged.sum())})
    record_stage(path, "nodes", log)
