"""``spinal subject import-osim``: an OpenSim model (4.x or 3.x) to a spinal subject folder.

What comes from the model (:mod:`spinal.osim`, default pose): the bodies of the vertebrae T1..L5,
the head/neck, the sacrum and the pelvis (by the name rules of ``spinal/data/osim_rules.toml``),
their masses and centres of mass, the joint centres, and the muscles, each a straight strand from
its first to its last active path point (via points, conditional points and wrap objects are
reported, not followed), max isometric force as capacity (pcsa_mm2 = F_max / specific tension).
What comes from the template subject: the posterior-element landmarks, the ligament bars and the
disc beams, each template vertebra carried onto the model's vertebra by the similarity that puts
its two joint centres (discs above and below) on the model's; the endplate centres are then placed
half the carried disc height either side of each model joint centre, so the subject's joint
centres are the model's, and the discs' K1..K6 re-derived at that height (App. 4).

Axes: OpenSim X anterior, Y up, Z right, metres; spinal X left, Y up, Z anterior, mm:
``spinal = 1000 * C @ opensim`` with C below (a proper rotation).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from geometry.similarity import Similarity, aligning_rotation
from solve.disc_constants import constants_at_length
from spinal.errors import InputError
from spinal.osim import Model, read_model
from spinal.osim_thorax import (
    THORACIC,
    THORAX,
    template_frames,
    thoracic_frames,
    thoracic_level,
    thoracic_slices,
    thorax_similarity,
)
from spinal.output import check_not_inside
from spinal.subject import DISC_K, GROUND, MUSCLE_GROUPS, VERTEBRAE, Subject, load_subject, upright_landmarks
from spinal.subject_files import (
    REPORT_FILE,
    SubjectTables,
    body_rows,
    disc_lengths,
    local_coordinates,
    write_subject_folder,
)
from spinal.tables import read_toml

OPENSIM_TO_SPINAL = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])   # rows: spinal X, Y, Z
MM_PER_M = 1000.0
DEFAULT_RULES = Path(__file__).parent / "data" / "osim_rules.toml"
SPINAL_BODIES = ("head", *VERTEBRAE, "sacrum", "pelvis")
MUSCLE_REPORT = "muscle_report.csv"


@dataclass(frozen=True)
class Rules:
    """The compiled name rules."""

    bodies: dict          # spinal body -> list of compiled patterns
    groups: dict          # group -> list of compiled patterns
    sides: dict           # 'L' / 'R' -> list of compiled patterns
    specific_tension: float
    gravity: float
    weights: dict


def _patterns(path: Path, key: str, values) -> list:
    if not isinstance(values, list) or not all(isinstance(v, str) for v in values):
        raise InputError(path, "not a list of patterns", key=key, expected='["regex", ...]', found=values)
    try:
        return [re.compile(v, re.IGNORECASE) for v in values]
    except re.error as exc:
        raise InputError(path, f"bad regular expression ({exc})", key=key) from None


def _section(path: Path, doc: dict, name: str, keys) -> dict:
    section = doc.get(name, {})
    unknown = [k for k in section if k not in keys]
    if not isinstance(section, dict) or unknown:
        raise InputError(path, "unknown key", key=f"{name}.{unknown[0] if unknown else ''}",
                         expected=", ".join(keys))
    return section


def read_rules(path: str | Path | None) -> Rules:
    """Read and check a rules file (default: the commented ``spinal/data/osim_rules.toml``)."""
    path = Path(path) if path else DEFAULT_RULES
    doc = read_toml(path, "name rules for import-osim")
    bodies = _section(path, doc, "bodies", ("thoracic", "lumbar", THORAX, "head", "sacrum", "pelvis"))
    for section, entries in (("bodies", bodies), ("groups", doc.get("groups", {})), ("sides", doc.get("sides", {}))):
        for key, value in (entries.items() if isinstance(entries, dict) else ()):
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise InputError(path, "not a list of patterns", key=f"{section}.{key}",
                                 expected='a list of regular expressions, e.g. ["T{n}"]', found=value)
    compiled = {}
    for body in SPINAL_BODIES:
        region = "thoracic" if body.startswith("T") else "lumbar" if body.startswith("L") else body
        texts = [t.replace("{n}", body[1:]).replace("{name}", body) for t in bodies.get(region, [])] \
            if body in VERTEBRAE else bodies.get(body, [])
        compiled[body] = _patterns(path, f"bodies.{region}", texts)
    compiled[THORAX] = _patterns(path, f"bodies.{THORAX}", bodies.get(THORAX, []))
    groups = {g: _patterns(path, f"groups.{g}", v) for g, v in _section(path, doc, "groups", MUSCLE_GROUPS).items()}
    sides = {s[0].upper(): _patterns(path, f"sides.{s}", v)
             for s, v in _section(path, doc, "sides", ("left", "right")).items()}
    numbers = _section(path, doc, "muscles", ("specific_tension_N_per_mm2", "gravity_m_per_s2"))
    weights = _section(path, doc, "weights", MUSCLE_GROUPS)
    for key, value in [(f"muscles.{k}", v) for k, v in numbers.items()] + [(f"weights.{k}", v)
                                                                          for k, v in weights.items()]:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
            raise InputError(path, "not a positive number", key=key, expected="a number > 0", found=value)
    return Rules(compiled, groups, sides, float(numbers.get("specific_tension_N_per_mm2", 1.0)),
                 float(numbers.get("gravity_m_per_s2", 9.80665)),
                 {g: float(weights.get(g, 1.0)) for g in MUSCLE_GROUPS})


def first_match(name: str, table: dict) -> str | None:
    """The first key of ``table`` one of whose patterns matches the whole ``name``."""
    return next((key for key, patterns in table.items() if any(p.fullmatch(name) for p in patterns)), None)


# --------------------------------------------------------------------------- bodies
def map_bodies(model: Model, rules: Rules) -> tuple[dict, list, dict]:
    """spinal body (and ``thorax``) -> OpenSim bodies (model order), the unmapped OpenSim bodies, and
    the bodies carried by a mapped one (body -> the mapped body the joint tree hangs it on).

    Raises InputError (one line) for a model without a body per lumbar vertebra and per thoracic
    vertebra or one thorax body, e.g. a lumped torso on the pelvis.
    """
    mapped = {b: [] for b in (*SPINAL_BODIES, THORAX)}
    unmapped = []
    for name in model.mass_kg:
        body = first_match(name, rules.bodies)
        (mapped[body] if body else unmapped).append(name)
    if any(mapped[t] for t in THORACIC):           # per-vertebra thorax: a torso body is just carried
        unmapped, mapped[THORAX] = unmapped + mapped[THORAX], []
    missing = [b for b in VERTEBRAE if not mapped[b] and not (mapped[THORAX] and b in THORACIC)]
    if missing:
        raise InputError(model.path, "no body per vertebra (a lumped torso cannot be split)", key="BodySet",
                         expected="a body for each of L1..L5 and for each of T1..T12 or one thorax body (rules: "
                                  f"bodies.thoracic/lumbar/thorax); missing {', '.join(missing)}",
                         found=", ".join(model.mass_kg))
    if not mapped["head"]:
        raise InputError(model.path, "no head/neck body", key="BodySet",
                         expected="a body matching bodies.head (its joint to T1 is the head's pivot)",
                         found=", ".join(unmapped))
    if not mapped["pelvis"] and not mapped["sacrum"]:
        raise InputError(model.path, "no pelvis or sacrum body", key="BodySet",
                         expected="a body matching bodies.pelvis or bodies.sacrum", found=", ".join(unmapped))
    mapped["pelvis"] = mapped["pelvis"] or mapped["sacrum"][:1]
    mapped["sacrum"] = mapped["sacrum"] or mapped["pelvis"][:1]
    carried = carried_bodies(model, mapped, unmapped)
    for name, owner in carried.items():
        mapped[owner].append(name)
    loose = [n for names in mapped.values() for n in names if n not in model.pose]
    if loose:
        raise InputError(model.path, "bodies without a joint to ground", key="BodySet",
                         expected="every spinal body connected to ground by joints", found=", ".join(loose))
    return mapped, [n for n in unmapped if n not in carried], carried


def carried_bodies(model: Model, mapped: dict, unmapped: list) -> dict:
    """Unmapped body -> the mapped body of its nearest mapped ancestor in the joint tree (an arm on
    the thorax, a rib on its vertebra, a leg on the pelvis): rigid with it in the default pose."""
    parent = {j.child: j.parent for j in model.joints}
    owner_of = {name: body for body, names in mapped.items() for name in names}
    out = {}
    for name in unmapped:
        here, seen = parent.get(name), {name}
        while here is not None and here not in owner_of and here not in seen:
            seen.add(here)
            here = parent.get(here)
        if here in owner_of:
            out[name] = owner_of[here]
    return out


def level_bodies(mapped: dict, body: str) -> list:
    """The OpenSim bodies standing for ``body``: its own, or the thorax's for a lumped T1..T12."""
    return mapped[body] or (mapped[THORAX] if body in THORACIC else [])


def to_spinal(points_m: np.ndarray) -> np.ndarray:
    """OpenSim ground/body co-ordinates (m) -> spinal axes (mm)."""
    return MM_PER_M * np.asarray(points_m, float) @ OPENSIM_TO_SPINAL.T


def find_joint(model: Model, upper: list, lower: list):
    """The joint between one of ``upper``'s and one of ``lower``'s OpenSim bodies, or None."""
    return next((j for j in model.joints if {j.parent, j.child} & set(upper) and {j.parent, j.child} & set(lower)
                 and j.parent != j.child), None)


def joint_centres(model: Model, mapped: dict, tcentres: dict, template_bodies: pd.DataFrame) -> tuple[dict, dict]:
    """Joint centre (spinal axes, mm) of head/T1 and every level T1/T2 .. L5/S1, keyed by the upper
    body, and the thoracic frames carried from the template ({} unless the thorax is one body)."""
    chain = ["head", *VERTEBRAE, "sacrum"]
    out = {}
    for upper, lower in zip(chain, chain[1:]):
        above, below = level_bodies(mapped, upper), level_bodies(mapped, lower)
        if above is below:
            continue
        joint = find_joint(model, above, below)
        if joint is None:
            raise InputError(model.path, "no joint between two spinal bodies", key="JointSet",
                             expected=f"a joint joining {upper} ({', '.join(above)}) and {lower} "
                                      f"({', '.join(below)})")
        out[upper] = to_spinal(joint.centre)
    if not mapped[THORAX]:
        return out, {}
    tilt = OPENSIM_TO_SPINAL @ model.pose[mapped[THORAX][0]].rotation @ OPENSIM_TO_SPINAL.T
    carry = thorax_similarity(tcentres, out["head"], out["T12"], tilt, template_frames(template_bodies)[0])
    out.update({t: carry.apply(tcentres[t]) for t in THORACIC[:-1]})
    return out, {"carry": carry, "frames": thoracic_frames(carry, template_bodies)}


def spinal_poses(model: Model, mapped: dict, centres: dict, thorax: dict) -> tuple[dict, dict]:
    """Rotation (body -> world) and origin (mm) of every spinal body, spinal axes.

    A vertebra, the sacrum and the pelvis take the frame of their first OpenSim body (a lumped
    thorax's T1..T12 the template's, carried); the head the orientation of its body jointed to T1,
    about the head/T1 joint centre (its pivot, thesis 6.3).
    """
    rotation, origin = {}, {}
    for body in SPINAL_BODIES:
        if not mapped[body] and thorax:
            rotation[body], origin[body] = thorax["frames"][0][body], thorax["frames"][1][body]
            continue
        names = mapped[body]
        chosen = names[0]
        if body == "head":
            joint = find_joint(model, names, level_bodies(mapped, "T1"))
            chosen = joint.child if joint.child in names else joint.parent
        pose = model.pose[chosen]
        rotation[body] = OPENSIM_TO_SPINAL @ pose.rotation @ OPENSIM_TO_SPINAL.T
        origin[body] = centres["head"] if body == "head" else to_spinal(pose.translation)
    return rotation, origin


def merged_mass(model: Model, names: list) -> tuple[float, np.ndarray | None]:
    """Total mass (kg) and centre of mass (world, spinal axes, mm; None without mass) of bodies."""
    mass = np.array([model.mass_kg[n] for n in names])
    centres = np.array([model.pose[n].apply(model.com_m[n]) for n in names]).reshape(-1, 3)
    return float(mass.sum()), (to_spinal(mass @ centres / mass.sum()) if mass.sum() > 0 else None)


def mass_properties(model: Model, mapped: dict, rotation: dict, origin: dict, gravity: float,
                    slices: dict) -> dict:
    """spinal body -> (weight N, centre of mass in its frame mm) of its OpenSim bodies merged (a
    lumped thorax's T1..T12: ``slices``); the fixed sacrum and pelvis carry no weight slice (their
    mass rests on the ground)."""
    out = {}
    for body in SPINAL_BODIES:
        mass, com = slices[body] if body in slices else merged_mass(model, mapped[body])
        com = origin[body] if com is None else com
        weight = 0.0 if body in GROUND else float(mass * gravity)
        out[body] = (weight, local_coordinates(com, rotation[body], origin[body]))
    return out


# --------------------------------------------------------------------------- template landmarks
def template_centres(template: Subject, world: dict) -> dict:
    """Template joint centres keyed by the upper body: the head's node for head/T1, else the
    midpoint of the endplate centres (as :func:`solve.lp.assemble.joint_points`)."""
    bodies = template.bodies.set_index("body")
    out = {"head": bodies.loc["head", ["X_mm", "Y_mm", "Z_mm"]].to_numpy(float)}
    for upper, lower in zip(VERTEBRAE, [*VERTEBRAE[1:], "sacrum"]):
        out[upper] = 0.5 * (world[f"{upper}.endplate_inf"] + world[f"{lower}.endplate_sup"])
    return out


def vertebra_carries(template: Subject, tcentres: dict, centres: dict, rotation: dict) -> dict:
    """The similarity of each template vertebra (and the sacrum) onto the model: the joint centres
    above and below land on the model's; the axial turn is the model body's relative to the template's."""
    r_template = template_frames(template.bodies)[0]
    carries = {}
    for above, body in zip(["head", *VERTEBRAE[:-1]], VERTEBRAE):
        base = rotation[body] @ r_template[body].T
        d_template, d_model = tcentres[above] - tcentres[body], centres[above] - centres[body]
        turn = aligning_rotation(base @ d_template, d_model) @ base
        scale = float(np.linalg.norm(d_model) / np.linalg.norm(d_template))
        mid = 0.5 * (centres[above] + centres[body]) - scale * turn @ (0.5 * (tcentres[above] + tcentres[body]))
        carries[body] = Similarity(scale, turn, mid)
    last = carries[VERTEBRAE[-1]]
    carries["sacrum"] = Similarity(last.scale, last.rotation,
                                   centres[VERTEBRAE[-1]] - last.scale * last.rotation @ tcentres[VERTEBRAE[-1]])
    return carries


def carried_landmarks(template: Subject, tworld: dict, carries: dict, centres: dict) -> dict:
    """World positions of the template's vertebra and sacrum landmarks on the model; each level's
    endplate centres placed half the carried disc height either side of the model's joint centre."""
    world = {lid: carries[body].apply(tworld[lid])
             for lid, body in zip(template.landmarks["landmark"], template.landmarks["body"]) if body in carries}
    for upper, lower in zip(VERTEBRAE, [*VERTEBRAE[1:], "sacrum"]):
        top, bottom = world[f"{upper}.endplate_inf"], world[f"{lower}.endplate_sup"]
        half = 0.5 * (top - bottom)
        world[f"{upper}.endplate_inf"] = centres[upper] + half
        world[f"{lower}.endplate_sup"] = centres[upper] - half
    return world


# --------------------------------------------------------------------------- muscles
def muscle_strands(model: Model, mapped: dict, rules: Rules, centres: dict) -> tuple[list, dict, list]:
    """(strand rows, {landmark id: (body, world mm)}, report rows) of the model's muscles."""
    spinal_of = {name: body for body, names in mapped.items() for name in names}
    strands, points, report = [], {}, []
    for muscle in model.muscles:
        if len(muscle.points) < 2:
            raise InputError(model.path, "a muscle path of fewer than 2 path points", key=muscle.name,
                             expected="2 or more path points", found=len(muscle.points))
        active = [p for p in muscle.points if p.active]
        row = report_row(muscle, active)
        report.append(row)
        if len(active) < 2:
            row["status"] = "skipped: fewer than 2 active path points"
            continue
        ends = (active[0], active[-1])
        world = [to_spinal(p.ground) for p in ends]
        bodies = [spinal_of.get(p.body) for p in ends]
        bodies = [thoracic_level(w, centres) if b == THORAX else b for b, w in zip(bodies, world)]
        row["origin_body"], row["insertion_body"] = (b or p.body for b, p in zip(bodies, ends))
        group = first_match(muscle.name, rules.groups)
        status = skip_reason(bodies, ends, group, muscle)
        if status:
            row["status"] = status
            continue
        side = first_match(muscle.name, rules.sides) or ("L" if (world[0][0] + world[1][0]) >= 0 else "R")
        ids = [f"{b}.{muscle.name}_{end}" for b, end in zip(bodies, ("origin", "insertion"))]
        points.update({lid: (b, w) for lid, b, w in zip(ids, bodies, world)})
        strands.append({"strand": muscle.name, "group": group, "side": side, "origin": ids[0], "insertion": ids[1],
                        "weight": rules.weights[group], "dir_x": np.nan, "dir_y": np.nan, "dir_z": np.nan,
                        "pcsa_mm2": muscle.max_isometric_force_N / rules.specific_tension})
        row["group"], row["side"] = group, side
    return strands, points, report


def report_row(muscle, active: list) -> dict:
    """A muscle_report.csv row before the muscle is classified."""
    return {"muscle": muscle.name, "type": muscle.kind, "status": "imported", "group": "", "side": "",
            "origin_body": "", "insertion_body": "", "via_points": max(len(active) - 2, 0),
            "via_point_names": ";".join(p.name for p in active[1:-1]),
            "inactive_points": ";".join(p.name for p in muscle.points if not p.active),
            "wraps": ";".join(muscle.wraps), "max_isometric_force_N": muscle.max_isometric_force_N}


def skip_reason(bodies: list, ends: tuple, group: str | None, muscle) -> str:
    """Why a muscle is not imported ('' when it is)."""
    if None in bodies:
        return "skipped: end on a body the rules do not map (" + ", ".join(
            p.body for b, p in zip(bodies, ends) if b is None) + ")"
    if bodies[0] == bodies[1]:
        return f"skipped: both ends on {bodies[0]}"
    if all(b in GROUND for b in bodies):
        return "skipped: both ends on the fixed sacrum/pelvis"
    if not muscle.max_isometric_force_N > 0:
        return "skipped: max_isometric_force is not > 0"
    return "" if group else "unknown name: no group pattern matches (rules: [groups])"


# --------------------------------------------------------------------------- the subject
def imported_tables(model: Model, template: Subject, rules: Rules) -> tuple[SubjectTables, dict]:
    """Every table of the imported subject and its world landmarks (mm), not yet written."""
    mapped, unmapped, carried = map_bodies(model, rules)
    tworld = upright_landmarks(template.bodies, template.landmarks)
    tcentres = template_centres(template, tworld)
    centres, thorax = joint_centres(model, mapped, tcentres, template.bodies)
    rotation, origin = spinal_poses(model, mapped, centres, thorax)
    carries = vertebra_carries(template, tcentres, centres, rotation)
    world = carried_landmarks(template, tworld, carries, centres)
    strands, points, muscle_report = muscle_strands(model, mapped, rules, centres)
    slices = thoracic_slices(thorax["carry"], template.bodies, *merged_mass(model, mapped[THORAX])) \
        if thorax else {}
    world.update({lid: w for lid, (_, w) in points.items()})
    ids = list(world)
    body_of = [lid.split(".", 1)[0] for lid in ids]
    local = np.array([local_coordinates(world[lid], rotation[b], origin[b]) for lid, b in zip(ids, body_of)])
    landmarks = pd.DataFrame({"landmark": ids, "body": body_of, "x_mm": local[:, 0], "y_mm": local[:, 1],
                              "z_mm": local[:, 2]})
    bodies = imported_bodies(template, model, mapped, (rotation, origin, slices), world, carries, rules)
    discs = template.discs.copy()
    discs[list(DISC_K)] = constants_at_length(template.discs[list(DISC_K)].to_numpy(float),
                                              disc_lengths(template.discs, world))
    couplings = pd.DataFrame(columns=["coupling", "kind", "members", "others", "low", "high"])
    tables = {"bodies": bodies, "landmarks": landmarks, "muscles": pd.DataFrame(strands, columns=list(
        template.muscles.columns)), "couplings": couplings, "elements": template.elements, "discs": discs}
    reports = {REPORT_FILE: body_report(mapped, (unmapped, carried), model, carries, centres, bodies),
               MUSCLE_REPORT: pd.DataFrame(muscle_report)}
    made = SubjectTables(model.name, float(sum(model.mass_kg.values()) * rules.gravity), tables,
                         import_comments(model, template), {"made_by": "spinal subject import-osim",
                                                            "model": model.path.name, "template": template.name},
                         reports)
    return made, world


def imported_bodies(template: Subject, model: Model, mapped: dict, frames: tuple, world: dict,
                    carries: dict, rules: Rules) -> pd.DataFrame:
    """bodies.csv: model frames, masses and centres of mass; vertebra heights from the endplates.
    ``frames``: (rotation, origin, thoracic slices) of :func:`spinal_poses` and :func:`thoracic_slices`."""
    rotation, origin, slices = frames
    out = body_rows(template.bodies, rotation, origin)
    masses = mass_properties(model, mapped, rotation, origin, rules.gravity, slices)
    for i, body in enumerate(out["body"]):
        height = (np.linalg.norm(world[f"{body}.endplate_sup"] - world[f"{body}.endplate_inf"]) if body in VERTEBRAE
                  else template.bodies.iloc[i]["height_mm"] * carries["sacrum"].scale if body == "sacrum" else 0.0)
        out.loc[i, "height_mm"] = float(height)
        out.loc[i, "weight_N"] = masses[body][0]
        out.loc[i, ["com_x_mm", "com_y_mm", "com_z_mm"]] = masses[body][1]
    return out


def body_report(mapped: dict, unmapped: tuple, model: Model, carries: dict, centres: dict,
                bodies: pd.DataFrame) -> pd.DataFrame:
    """report.csv: per spinal body its OpenSim bodies (those carried by it through the joint tree
    among them), mass, template scale and joint centre below; then a lumped thorax, then the
    bodies mapped to nothing. ``unmapped``: (unmapped bodies, carried body -> owner)."""
    unmapped, carried = unmapped
    rows = []
    for body in SPINAL_BODIES:
        centre = centres.get(body, np.full(3, np.nan))
        rows.append({"body": body, "opensim_bodies": ";".join(mapped[body]),
                     "carried_bodies": ";".join(n for n in mapped[body] if n in carried),
                     "mass_kg": sum(model.mass_kg[n] for n in mapped[body]),
                     "weight_N": float(bodies.set_index("body").loc[body, "weight_N"]),
                     "template_scale": carries[body].scale if body in carries else np.nan,
                     "joint_below_X_mm": centre[0], "joint_below_Y_mm": centre[1], "joint_below_Z_mm": centre[2]})
    if mapped[THORAX]:
        rows.append({"body": f"{THORAX} (split over T1..T12)", "opensim_bodies": ";".join(mapped[THORAX]),
                     "carried_bodies": ";".join(n for n in mapped[THORAX] if n in carried),
                     "mass_kg": sum(model.mass_kg[n] for n in mapped[THORAX])})
    rows.append({"body": "(not mapped)", "opensim_bodies": ";".join(unmapped),
                 "mass_kg": sum(model.mass_kg[n] for n in unmapped)})
    return pd.DataFrame(rows)


def import_comments(model: Model, template: Subject) -> dict:
    """The comment heading each written table."""
    src = f"OpenSim model {model.name} ({model.path.name}), default pose"
    return {"bodies": f"Bodies of {src}: frames, masses x g, centres of mass (spinal axes, mm).",
            "landmarks": f"Strand ends of {src}; posterior elements and endplates of template {template.name},\n"
                         "carried onto the model's joint centres (report.csv).",
            "muscles": f"Muscles of {src}: first to last path point; pcsa_mm2 = max isometric force / specific "
                       "tension.",
            "couplings": "No couplings (the model's strands are independent).",
            "elements": f"Ligament bars of template {template.name}, by landmark id.",
            "discs": f"Discs of template {template.name} (E, G, A, I, J kept) at the carried disc heights (App. 4)."}


def import_lines(made: SubjectTables) -> list[str]:
    """The printed summary: bodies, strands per group, unknown names, skipped muscles, via points."""
    bodies, muscles = made.reports[REPORT_FILE], made.reports[MUSCLE_REPORT]
    unmapped = bodies.iloc[-1]["opensim_bodies"]
    strands = made.tables["muscles"]
    own = bodies.iloc[:-1]
    lines = [f"bodies: {len(SPINAL_BODIES)} spinal bodies from " + ", ".join(
        f"{r.body}={';'.join(n for n in r.opensim_bodies.split(';') if n not in r.carried_bodies.split(';'))}"
        for r in own.itertuples() if r.opensim_bodies),
             "carried through the joint tree (mass and attachments): " + (", ".join(
                 f"{r.body.split()[0]}<-{r.carried_bodies}" for r in own.itertuples() if r.carried_bodies) or "none"),
             f"not mapped: {unmapped or 'none'}",
             f"strands: {len(strands)} of {len(muscles)} muscles; " + ", ".join(
                 f"{g} {n}" for g, n in strands.groupby("group", sort=False).size().items())]
    unknown = muscles.loc[muscles["status"].str.startswith("unknown"), "muscle"]
    lines.append(f"unknown names (not imported; add a [groups] pattern): {', '.join(unknown) or 'none'}")
    skipped = muscles[muscles["status"].str.startswith("skipped")]
    lines += [f"skipped {len(rows)} ({reason}): {', '.join(rows['muscle'])}"
              for reason, rows in skipped.groupby(skipped["status"].str[9:].str.split(" \\(").str[0], sort=False)]
    via = muscles[muscles["via_points"] > 0]
    listed = (": " + ", ".join(f"{r.muscle} {r.via_points}" for r in via.itertuples())) if len(via) else ""
    lines.append("via points (the strand runs straight from the first to the last point): "
                 f"{int(via['via_points'].sum())} in {len(via)} muscle(s)" + listed)
    return lines


def import_and_write(model_path, template_path, rules_path, out) -> list[str]:
    """``spinal subject import-osim``: read, import, validate, write; the printed lines."""
    check_not_inside(out, {"--template": template_path, "MODEL.osim": model_path})
    rules = read_rules(rules_path)
    model = read_model(model_path)
    template = load_subject(template_path)
    made, world = imported_tables(model, template, rules)
    write_subject_folder(out, made, world, validate=load_subject, source=model_path)
    return import_lines(made)
