"""``spinal subject build``: a patient's own subject from the upright landmarks of the patient's films.

The thesis built its model from the patient's X-rays: the points read on the upright films are
the secondary nodes of each vertebra and the muscles and ligaments run between them (App. 3,
MJJ3). What is measured and what is carried from the template (docs/subject_schema.md,
"Building a subject"):

- measured: every digitised landmark (its upright world position), and from them each
  vertebra's body frame (endplate centres and spinous process tip,
  :func:`geometry.similarity.anatomical_frame`), its height and the disc heights;
- carried by a per-body similarity fit of the template onto the landmarks both share
  (:func:`geometry.similarity.similarity_fit`, as OpenSim scales bones from marker pairs):
  landmarks that were not digitised, the centre of mass of each slice, the frame of a body
  whose endplates or spinous process were not read (head, sacrum, pelvis always); a body with
  fewer than 3 shared landmarks (or shared ones on one line) takes the mean scale of its nearest
  fitted neighbours, the rotation of the nearest one, and is shifted onto the points it has;
- from the template unchanged: muscles, couplings and ligament bars (by landmark id), the disc
  material (E, G, A, I, J behind K1..K6, re-derived at the measured height:
  :func:`solve.disc_constants.constants_at_length`), and the weight fractions of body weight.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from geometry.similarity import Similarity, anatomical_frame, collinear, similarity_fit
from solve.disc_constants import constants_at_length
from spinal.bounds import WORLD_MM
from spinal.errors import InputError
from spinal.output import check_not_inside
from spinal.subject import DISC_K, VERTEBRAE, Subject, load_subject, upright_landmarks
from spinal.subject_files import (
    REPORT_FILE,
    SubjectTables,
    body_rows,
    disc_lengths,
    local_coordinates,
    write_subject_folder,
)
from spinal.tables import Column, read_table, row_error

CHAIN = ("head", *VERTEBRAE, "sacrum", "pelvis")     # neighbour order for the scale of unfitted bodies
FRAME_POINTS = ("endplate_sup", "endplate_inf", "SP_tip")
INPUT_COLUMNS = [Column("posture", "str"), Column("landmark", "str"), Column("X_mm", magnitude=WORLD_MM),
                 Column("Y_mm", magnitude=WORLD_MM), Column("Z_mm", magnitude=WORLD_MM)]


@dataclass(frozen=True)
class BodyFit:
    """How one body of the template was carried onto the patient."""

    body: str
    carry: Similarity          # template world -> patient world
    rms_mm: float              # RMS of the fit over the shared landmarks (NaN: none)
    shared: tuple[str, ...]
    how: str                   # 'fit' or "neighbours' scale (...)"


def read_measured(path: str | Path, posture: str, template: Subject) -> dict[str, np.ndarray]:
    """Upright landmark positions (mm, world) of one posture of LANDMARKS.csv, by landmark id.

    Accepts ``spinal reconstruct`` output (covariance columns are ignored) or any table with
    ``posture, landmark, X_mm, Y_mm, Z_mm``; every landmark must sit on a body of the template.
    """
    frame = read_table(path, INPUT_COLUMNS, key=("posture", "landmark"), allow_extra=True)
    rows = np.flatnonzero((frame["posture"] == posture).to_numpy())
    if rows.size == 0:
        raise InputError(path, "posture not in the file", column="posture",
                         expected="one of " + ", ".join(pd.unique(frame["posture"])), found=posture)
    bodies = set(template.bodies["body"])
    out = {}
    for i in rows:
        lid = frame.iloc[i]["landmark"]
        if lid.split(".", 1)[0] not in bodies or "." not in lid:
            raise row_error(frame, int(i), "landmark", "not a landmark of a template body",
                            expected="'<body>.<point>' with a body of the template", found=lid)
        out[lid] = frame.iloc[i][["X_mm", "Y_mm", "Z_mm"]].to_numpy(float)
    missing = [v for v in VERTEBRAE if not any(lid.split(".", 1)[0] == v for lid in out)]
    if missing:
        raise InputError(path, f"posture {posture}: vertebrae without any digitised landmark", column="landmark",
                         expected="at least one landmark on each of T1..L5 (the others are carried from the "
                                  "template)", found=", ".join(missing))
    return out


def fit_bodies(template: Subject, template_world: dict, measured: dict, source=None) -> dict[str, BodyFit]:
    """The similarity of every body with >= 3 shared landmarks (not on one line); the others after.

    ``source``: the landmark file, named by the error when no body can be fitted.
    """
    fits = {}
    for body in CHAIN:
        ids = tuple(lid for lid in template.landmarks.loc[template.landmarks["body"] == body, "landmark"]
                    if lid in measured)
        points = np.array([template_world[lid] for lid in ids]).reshape(-1, 3)
        if len(ids) >= 3 and not collinear(points):
            carry, rms = similarity_fit(points, np.array([measured[lid] for lid in ids]))
            fits[body] = BodyFit(body, carry, rms, ids, "fit")
    if not fits:
        raise InputError(source, "no body has 3 digitised landmarks of the template", column="landmark",
                         expected="at least one body with 3 landmarks not on one line")
    for body in CHAIN:
        if body not in fits:
            fits[body] = neighbour_fit(body, fits, template, template_world, measured)
    return fits


def nearest_fitted(body: str, fits: dict) -> list[str]:
    """The nearest fitted body above and below ``body`` in the column (one or two names)."""
    i = CHAIN.index(body)
    above = next((CHAIN[k] for k in range(i - 1, -1, -1) if CHAIN[k] in fits and fits[CHAIN[k]].how == "fit"), None)
    below = next((CHAIN[k] for k in range(i + 1, len(CHAIN)) if CHAIN[k] in fits and fits[CHAIN[k]].how == "fit"),
                 None)
    return [b for b in (above, below) if b is not None]


def neighbour_fit(body: str, fits: dict, template: Subject, template_world: dict, measured: dict) -> BodyFit:
    """A body with too few shared landmarks: its neighbours' mean scale, the nearest one's rotation,
    placed where that neighbour's similarity puts the body's primary node, then shifted by the mean
    offset of the landmarks it does have."""
    names = nearest_fitted(body, fits)
    nearest = min(names, key=lambda b: abs(CHAIN.index(b) - CHAIN.index(body)))
    scale = float(np.mean([fits[b].carry.scale for b in names]))
    node = template.bodies.set_index("body").loc[body, ["X_mm", "Y_mm", "Z_mm"]].to_numpy(float)
    rotation = fits[nearest].carry.rotation
    translation = fits[nearest].carry.apply(node) - scale * rotation @ node
    carry = Similarity(scale, rotation, translation)
    ids = tuple(lid for lid in measured if lid.split(".", 1)[0] == body and lid in template_world)
    rms = np.nan
    if ids:
        offset = np.array([measured[lid] - carry.apply(template_world[lid]) for lid in ids])
        carry = Similarity(scale, rotation, translation + offset.mean(axis=0))
        rms = float(np.sqrt(np.mean(np.sum((offset - offset.mean(axis=0)) ** 2, axis=1))))
    return BodyFit(body, carry, rms, ids, f"neighbours' scale ({', '.join(names)}), rotation of {nearest}")


def patient_world(template: Subject, template_world: dict, measured: dict, fits: dict) -> dict:
    """World position of every landmark: measured where digitised, carried otherwise; plus extras."""
    world = {lid: (measured[lid] if lid in measured else fits[body].carry.apply(template_world[lid]))
             for lid, body in zip(template.landmarks["landmark"], template.landmarks["body"])}
    world.update({lid: p for lid, p in measured.items() if lid not in world})
    return world


def body_frame(body: str, template: Subject, fits: dict, world: dict, measured: dict):
    """(rotation body -> world, origin mm, how) of a body of the patient.

    Vertebrae whose endplate centres and spinous process were read: the anatomical frame of those
    points. The head: the carried orientation about the superior endplate of T1 (its pivot,
    thesis 6.3). Others: the template's frame carried by the body's similarity.
    """
    row = template.bodies.set_index("body").loc[body]
    rotation = fits[body].carry.rotation @ quaternion_matrix(row)
    origin = fits[body].carry.apply(row[["X_mm", "Y_mm", "Z_mm"]].to_numpy(float))
    if body in VERTEBRAE and all(f"{body}.{p}" in measured for p in FRAME_POINTS):
        rotation, origin = anatomical_frame(*(measured[f"{body}.{p}"] for p in FRAME_POINTS))
        return rotation, origin, "endplates + SP (measured)"
    if body == "head":
        return rotation, world["T1.endplate_sup"], "carried, about T1.endplate_sup"
    return rotation, origin, "carried by the fit"


def quaternion_matrix(row: pd.Series) -> np.ndarray:
    """Rotation matrix of a bodies.csv row's quaternion."""
    from geometry.rotations import quaternion_to_matrix

    return quaternion_to_matrix(row[["qw", "qx", "qy", "qz"]].to_numpy(float))


def built_bodies(template: Subject, fits: dict, world: dict, frames: dict, body_weight_N: float) -> pd.DataFrame:
    """bodies.csv: measured frames, heights from the endplates, weights by the template's fractions,
    centres of mass carried like landmarks into each body's frame."""
    rotation = {b: f[0] for b, f in frames.items()}
    origin = {b: f[1] for b, f in frames.items()}
    out = body_rows(template.bodies, rotation, origin)
    for i, row in enumerate(template.bodies.itertuples(index=False)):
        body, r_t = row.body, quaternion_matrix(template.bodies.iloc[i])
        com_world = fits[body].carry.apply(np.array([row.X_mm, row.Y_mm, row.Z_mm])
                                           + r_t @ np.array([row.com_x_mm, row.com_y_mm, row.com_z_mm]))
        height = (np.linalg.norm(world[f"{body}.endplate_sup"] - world[f"{body}.endplate_inf"])
                  if body in VERTEBRAE else row.height_mm * fits[body].carry.scale)
        out.loc[i, "height_mm"] = float(height)
        out.loc[i, "weight_N"] = row.weight_N / template.body_weight_N * body_weight_N
        out.loc[i, ["com_x_mm", "com_y_mm", "com_z_mm"]] = local_coordinates(com_world, rotation[body], origin[body])
    return out


def built_landmarks(world: dict, frames: dict) -> pd.DataFrame:
    """landmarks.csv: every landmark in its body's new frame."""
    ids = list(world)
    bodies = [lid.split(".", 1)[0] for lid in ids]
    local = np.array([local_coordinates(world[lid], frames[b][0], frames[b][1]) for lid, b in zip(ids, bodies)])
    return pd.DataFrame({"landmark": ids, "body": bodies, "x_mm": local[:, 0], "y_mm": local[:, 1],
                         "z_mm": local[:, 2]})


def built_muscles(template: Subject, fits: dict, frames: dict) -> pd.DataFrame:
    """muscles.csv of the template; a fixed-direction link keeps its upright world direction as the
    similarity turns it (R_new^T Q R_template dir), expressed in its body's new frame."""
    out = template.muscles.copy()
    body_of = dict(zip(template.landmarks["landmark"], template.landmarks["body"]))
    r_template = {r.body: quaternion_matrix(r) for _, r in template.bodies.iterrows()}
    for i, row in enumerate(template.muscles.itertuples(index=False)):
        direction = np.array([row.dir_x, row.dir_y, row.dir_z], float)
        if not np.isfinite(direction).all():
            continue
        body = body_of[row.origin or row.insertion]
        turned = frames[body][0].T @ fits[body].carry.rotation @ r_template[body] @ direction
        out.loc[out.index[i], ["dir_x", "dir_y", "dir_z"]] = turned / np.linalg.norm(turned)
    return out


def built_discs(template: Subject, world: dict) -> pd.DataFrame:
    """discs.csv: the template's discs re-derived at the measured endplate distances (App. 4)."""
    out = template.discs.copy()
    lengths = disc_lengths(template.discs, world)
    out[list(DISC_K)] = constants_at_length(template.discs[list(DISC_K)].to_numpy(float), lengths)
    return out


def build_report(template: Subject, fits: dict, frames: dict, measured: dict) -> pd.DataFrame:
    """report.csv: per body the frame, scale, template-fit RMS (mm), measured and carried landmarks."""
    rows = []
    for body in template.bodies["body"]:
        ids = list(template.landmarks.loc[template.landmarks["body"] == body, "landmark"])
        got = [lid for lid in ids if lid in measured]
        extra = [lid for lid in measured if lid.split(".", 1)[0] == body and lid not in ids]
        fit = fits[body]
        rows.append({"body": body, "frame": frames[body][2], "scale": fit.carry.scale,
                     "fit": fit.how, "shared": len(fit.shared), "fit_rms_mm": fit.rms_mm,
                     "measured": len(got) + len(extra), "carried": len(ids) - len(got),
                     "measured_landmarks": ";".join(got + extra),
                     "carried_landmarks": ";".join(lid for lid in ids if lid not in measured)})
    return pd.DataFrame(rows)


def build_subject(landmarks_path: str | Path, posture: str, body_weight_N: float, template_path: str | Path,
                  name: str) -> tuple[SubjectTables, dict]:
    """All tables of the patient's subject and the upright world landmarks (mm), not yet written."""
    if not (np.isfinite(body_weight_N) and body_weight_N > 0):
        raise InputError(None, "body weight", key="--body-weight-N", expected="a finite value > 0 (N)",
                         found=body_weight_N)
    template = load_subject(template_path)
    measured = read_measured(landmarks_path, posture, template)
    template_world = upright_landmarks(template.bodies, template.landmarks)
    try:
        fits = fit_bodies(template, template_world, measured, landmarks_path)
        world = patient_world(template, template_world, measured, fits)
        frames = {b: body_frame(b, template, fits, world, measured) for b in template.bodies["body"]}
    except InputError:
        raise
    except ValueError as exc:          # a degenerate fit or frame (numpy's LinAlgError is a ValueError)
        raise InputError(landmarks_path, f"posture {posture}: {exc}", column="landmark") from None
    tables = {"bodies": built_bodies(template, fits, world, frames, body_weight_N),
              "landmarks": built_landmarks(world, frames), "muscles": built_muscles(template, fits, frames),
              "couplings": template.couplings, "elements": template.elements,
              "discs": built_discs(template, world)}
    made = SubjectTables(name=name, body_weight_N=float(body_weight_N), tables=tables,
                         comments=build_comments(template, landmarks_path, posture), sources={
                             "made_by": "spinal subject build", "template": template.name,
                             "landmarks": Path(landmarks_path).name, "posture": posture},
                         reports={REPORT_FILE: build_report(template, fits, frames, measured)})
    return made, world


def build_comments(template: Subject, landmarks_path, posture: str) -> dict:
    """The comment heading each written table."""
    src = f"from the landmarks of posture {posture} in {Path(landmarks_path).name}, template {template.name}"
    return {"bodies": f"Bodies {src}: frames from the endplate centres and SP tip (docs/subject_schema.md);\n"
                      "weights = body weight x the template's fractions; centres of mass carried by the fit.",
            "landmarks": f"Landmarks {src}: measured where digitised, else carried (report.csv).",
            "muscles": f"Strands of template {template.name}, by landmark id.",
            "couplings": f"Couplings of template {template.name}.",
            "elements": f"Ligament bars of template {template.name}, by landmark id.",
            "discs": f"Discs of template {template.name} (E, G, A, I, J kept) at the measured endplate\n"
                     "distances: K1..K6 re-derived with the App. 4 relations."}


def report_lines(report: pd.DataFrame) -> list[str]:
    """The printed report: one line per body, then the carried landmarks."""
    lines = [f"{'body':7s} {'scale':>7s} {'RMS_mm':>7s} {'meas':>4s} {'carr':>4s}  frame; fit"]
    for r in report.itertuples(index=False):
        lines.append(f"{r.body:7s} {r.scale:7.4f} {r.fit_rms_mm:7.3f} {r.measured:4d} {r.carried:4d}  "
                     f"{r.frame}; {r.fit}")
    carried = [lid for text in report["carried_landmarks"] for lid in text.split(";") if lid]
    lines.append(f"carried from the template: {len(carried)} landmark(s)"
                 + (": " + ", ".join(carried[:12]) + (", ..." if len(carried) > 12 else "") if carried else ""))
    return lines


def build_and_write(landmarks_path, posture: str, body_weight_N: float, template_path, out) -> list[str]:
    """``spinal subject build``: build, validate (``spinal subject``'s checks), write; the report lines."""
    check_not_inside(out, {"--template": template_path, "LANDMARKS.csv": landmarks_path})
    made, world = build_subject(landmarks_path, posture, body_weight_N, template_path, Path(out).name)
    write_subject_folder(out, made, world, validate=load_subject, source=landmarks_path)
    return report_lines(made.reports[REPORT_FILE])
