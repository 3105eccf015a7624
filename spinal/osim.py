"""Read an OpenSim model (.osim; 4.x, or 3.x via :mod:`spinal.osim_v3`) as XML: bodies, joints, muscle paths,
and the default pose.

The XML is read directly (``xml.etree``) rather than through the ``opensim`` package: nothing to
install (the package is large and not on every platform's registry), and a fresh machine can read
any model. The price is that the default-pose kinematics are computed here from the joints' offset
frames (PhysicalOffsetFrame: translation, orientation as body-fixed X-Y-Z angles) and each joint's
motion at its coordinates' default values:

- WeldJoint: none; PinJoint: rotation q about the common Z axis; SliderJoint: translation q along X;
  Gimbal/Ball: body-fixed X-Y-Z angles; Universal: X then Y; Free: X-Y-Z angles and a translation;
  Planar: Z angle, X and Y translation;
- CustomJoint: the SpatialTransform's six TransformAxis functions (Constant, LinearFunction,
  MultiplierFunction, PolynomialFunction, PiecewiseLinearFunction, SimmSpline, NaturalCubicSpline,
  GCVSpline inside their knots) evaluated at the default values: rotations body-fixed in turn,
  translations in the parent frame (Simbody's FunctionBased mobilizer);
- CoordinateCouplerConstraints set their dependent coordinate from the independent one first;
- every other joint (Ellipsoid, ScapulothoracicJoint, ...): all default values must be zero.

Anything else is refused with one line naming the joint (the pose would be guessed otherwise).
Lengths stay in metres and axes in OpenSim's (X anterior, Y up, Z right) here; the import
(:mod:`spinal.osim_import`) converts them.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
import xml.parsers.expat
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from geometry.rotations import rotvec_to_matrix
from spinal.bounds import BODY_WEIGHT_N
from spinal.errors import InputError
from spinal.osim_v3 import upgrade
from spinal.tables import check_path, existing_file

FUNCTIONS = ("Constant", "LinearFunction", "MultiplierFunction", "PolynomialFunction", "PiecewiseLinearFunction",
             "SimmSpline", "NaturalCubicSpline", "GCVSpline")
PATH_POINTS = ("PathPoint", "ConditionalPathPoint", "MovingPathPoint")
FRAME_TAGS = ("Body", "Ground")
MIN_VERSION = 40000               # the 4.x layout; 3.x files (30000 on) are rewritten by spinal.osim_v3
MIN_V3_VERSION = 30000
MAX_BODY_MASS_KG = BODY_WEIGHT_N / 9.80665    # no body heavier than the heaviest subject
MAX_BYTES = 256 * 2**20           # the largest published full-body models are a few tens of MB
SCOPED_TAG = re.compile(r"<(/?)([A-Za-z_][\w.-]*)::")
XML_DECLARATION = re.compile(r"\A\ufeff?\s*<\?xml[^>]*\?>")     # <?xml version=... encoding=...?>
EULER_JOINTS = {"GimbalJoint": "XYZ", "BallJoint": "XYZ", "UniversalJoint": "XY"}


@dataclass(frozen=True)
class Pose:
    """A rigid transform: ``parent_point = rotation @ point + translation`` (metres)."""

    rotation: np.ndarray
    translation: np.ndarray

    def then(self, inner: Pose) -> Pose:
        """The composition self o inner (inner's frame expressed through self)."""
        return Pose(self.rotation @ inner.rotation, self.rotation @ inner.translation + self.translation)

    def inverse(self) -> Pose:
        return Pose(self.rotation.T, -self.rotation.T @ self.translation)

    def apply(self, point: np.ndarray) -> np.ndarray:
        return self.rotation @ np.asarray(point, float) + self.translation


IDENTITY = Pose(np.eye(3), np.zeros(3))


@dataclass(frozen=True)
class PathPoint:
    """One point of a muscle path: its body, location in that body (m) and in ground (m)."""

    name: str
    kind: str
    body: str
    ground: np.ndarray
    active: bool


@dataclass(frozen=True)
class Muscle:
    """A muscle of the ForceSet: its points in path order, max isometric force (N), wrap objects."""

    name: str
    kind: str
    max_isometric_force_N: float
    points: tuple
    wraps: tuple


@dataclass(frozen=True)
class Joint:
    """A joint: kind, parent and child bodies, and the child frame's origin in ground (m)."""

    name: str
    kind: str
    parent: str
    child: str
    centre: np.ndarray


@dataclass(frozen=True)
class Model:
    """What the import needs of a model, default pose, OpenSim axes, metres, kg."""

    path: Path
    name: str
    mass_kg: dict
    com_m: dict          # body -> (3,) centre of mass in the body frame
    pose: dict           # body -> Pose body -> ground
    joints: tuple
    muscles: tuple


# --------------------------------------------------------------------------- the XML tree
class Tree:
    """The model element with OpenSim component paths (``/bodyset/T1``) of every named element."""

    def __init__(self, path: Path, model: ET.Element):
        self.path, self.model, self.by_path, self._paths = path, model, {}, {}
        self._walk(model)

    def _walk(self, model: ET.Element) -> None:
        """Index every named element by its path (iteratively: a hostile file may nest deeply)."""
        stack = [(child, "") for child in reversed(list(model)) if child.tag != "defaults"]
        while stack:                       # depth first, in document order
            element, prefix = stack.pop()
            name = element.get("name")
            here = f"{prefix}/{name}" if name else prefix
            if name and element.tag == "Body" and here in self.by_path:
                raise InputError(self.path, "two bodies of the same name", key=here,
                                 expected="unique body names", found=name)
            if name:
                self.by_path.setdefault(here, element)
            self._paths[id(element)] = here if name else f"{prefix}/{element.tag}"   # unnamed: for messages
            # <defaults> holds templates of each class (3.x and early 4.x files), not model components
            stack.extend((child, here) for child in reversed(list(element)) if child.tag != "defaults")

    def path_of(self, element: ET.Element) -> str:
        return self._paths[id(element)]

    def resolve(self, owner: str, ref: str, what: str) -> tuple[str, ET.Element]:
        """The element a socket names: absolute (``/bodyset/T1``) or relative to the owning component."""
        ref = (ref or "").strip()
        parts = ref.split("/") if ref.startswith("/") else owner.split("/") + ref.split("/")
        stack: list[str] = []
        for part in parts:
            if part == "..":
                stack = stack[:-1]
            elif part not in ("", "."):
                stack.append(part)
        here = "/" + "/".join(stack)
        if here in self.by_path:
            return here, self.by_path[here]
        last = ref.rstrip("/").rsplit("/", 1)[-1]
        matches = [p for p, e in self.by_path.items() if p.rsplit("/", 1)[-1] == last and e.tag in FRAME_TAGS]
        if len(matches) == 1:
            return matches[0], self.by_path[matches[0]]
        raise InputError(self.path, "socket names no component", key=f"{owner}/{what}",
                         expected="a path to a body or frame of the model", found=ref)


class _Doctype(Exception):
    """Raised by the expat handler at a document type declaration (see :func:`refuse_doctype`)."""


def refuse_doctype(path: Path, text: str) -> None:
    """Refuse a document type declaration before the XML is parsed for its content.

    An OpenSim model has none; a DTD is how entity expansion ("billion laughs") and external
    entities get into XML, so ``text`` (exactly what is then parsed) is first scanned with a bare
    expat parser that stops at the declaration (nothing is expanded or fetched) and the line is
    named. Malformed XML is left to ElementTree, which stops at the same place on the same text.
    """
    scanner = xml.parsers.expat.ParserCreate()

    def stop(*_):
        raise _Doctype

    scanner.StartDoctypeDeclHandler = stop
    scanner.EntityDeclHandler = stop
    try:
        scanner.Parse(text, True)
    except _Doctype:
        raise InputError(path, "document type declaration (DOCTYPE) refused", line=scanner.CurrentLineNumber,
                         expected="an OpenSim model without a DTD or entities (they can expand or read "
                                  "other files)") from None
    except xml.parsers.expat.ExpatError:
        return      # malformed XML: ElementTree reports it with its line and column


def parse_model(path: str | Path) -> Tree:
    """Parse the file; one InputError line for a missing file, malformed XML or a 3.x model."""
    path = existing_file(check_path(path), "an OpenSim model (.osim)")
    if path.stat().st_size > MAX_BYTES:
        raise InputError(path, "file too large for an OpenSim model", expected=f"at most {MAX_BYTES} bytes",
                         found=path.stat().st_size)
    # the text as decoded (a byte that is not UTF-8 replaced), its declaration, which could name
    # another encoding, dropped: the DOCTYPE scan and the parser read the same characters
    text = XML_DECLARATION.sub(lambda found: "\n" * found.group().count("\n"),      # the line numbers kept
                               path.read_text(encoding="utf-8", errors="replace"), count=1)
    refuse_doctype(path, text)
    try:
        # OpenSim writes a few tags with '::' (HuntCrossleyForce::ContactParametersSet), not XML names
        root = ET.fromstring(SCOPED_TAG.sub(r"<\1\2__", text))
    except ET.ParseError as exc:
        raise InputError(path, f"not well-formed XML ({exc})") from None
    model = root.find("Model") if root.tag == "OpenSimDocument" else (root if root.tag == "Model" else None)
    if model is None:
        raise InputError(path, "not an OpenSim model", expected="<OpenSimDocument> holding a <Model>",
                         found=f"<{root.tag}>")
    version = root.get("Version", str(MIN_VERSION))
    if re.fullmatch(r"[0-9]+", version) and len(version) > 9:   # 40600 is OpenSim 4.6
        raise InputError(path, "not a known OpenSim model format", key="OpenSimDocument.Version",
                         expected="a version number such as 40000", found=f"{len(version)} digits")
    if not re.fullmatch(r"[0-9]+", version) or int(version) < MIN_V3_VERSION:
        raise InputError(path, "OpenSim model format older than 3.0", key="OpenSimDocument.Version",
                         expected=f">= {MIN_V3_VERSION} (open and save the model in OpenSim 4 first)", found=version)
    return Tree(path, model if int(version) >= MIN_VERSION else upgrade(model))


def numbers(tree: Tree, element: ET.Element | None, tag: str, count: int, owner: str) -> np.ndarray:
    """The ``count`` numbers of child ``tag`` (missing: zeros)."""
    node = None if element is None else element.find(tag)
    if node is None or not (node.text or "").strip():
        return np.zeros(count)
    try:
        values = np.array([float(v) for v in node.text.split()])
    except ValueError:
        raise InputError(tree.path, "not numbers", key=f"{owner}/{tag}", expected=f"{count} numbers",
                         found=node.text.strip()) from None
    if values.size != count or not np.isfinite(values).all():
        raise InputError(tree.path, "wrong numbers", key=f"{owner}/{tag}", expected=f"{count} finite numbers",
                         found=node.text.strip())
    return values


def xyz_rotation(angles: np.ndarray) -> np.ndarray:
    """Body-fixed X-Y-Z rotation (OpenSim's ``orientation``): Rx(a) @ Ry(b) @ Rz(c)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("XYZ", angles).as_matrix()


# --------------------------------------------------------------------------- frames and functions
def frame_in_base(tree: Tree, path: str, element: ET.Element, depth: int = 0) -> tuple[str, Pose]:
    """(base body path, pose of the frame in its base body) of a body, ground or offset frame."""
    if element.tag in FRAME_TAGS:
        return path, IDENTITY
    if depth > 50 or element.find("socket_parent") is None:
        raise InputError(tree.path, "not a frame", key=path, expected="a Body, Ground or PhysicalOffsetFrame",
                         found=element.tag)
    parent_path, parent = tree.resolve(path, element.findtext("socket_parent"), "socket_parent")
    base, outer = frame_in_base(tree, parent_path, parent, depth + 1)
    angles = numbers(tree, element, "orientation", 3, path)
    for angle in angles:
        bounded(tree, float(angle), f"{path}/orientation")
    offset = Pose(xyz_rotation(angles), numbers(tree, element, "translation", 3, path))
    return base, outer.then(offset)


MAX_NESTED_FUNCTIONS = 100       # MultiplierFunctions inside each other (a model has one or two)


def function_value(tree: Tree, element: ET.Element, x: float, owner: str) -> float:
    """Value at ``x`` of an OpenSim function element (the kinds in FUNCTIONS); InputError naming the
    function for a value that is not finite."""
    scale = 1.0
    for _ in range(MAX_NESTED_FUNCTIONS + 1):
        if element.tag != "MultiplierFunction":
            break
        scale *= float(numbers(tree, element, "scale", 1, owner)[0])
        element = inner_function(tree, element, owner)
    else:
        raise InputError(tree.path, "functions nested too deep", key=f"{owner}/MultiplierFunction",
                         expected=f"at most {MAX_NESTED_FUNCTIONS} MultiplierFunctions inside each other",
                         found=f"more than {MAX_NESTED_FUNCTIONS}")
    with np.errstate(over="ignore", invalid="ignore"):         # an overflow is reported by bounded()
        value = scale * _plain_function_value(tree, element, x, owner)
    return bounded(tree, value, f"{owner}/{element.tag}")


COORDINATE_BOUND = 1000.0        # a joint coordinate, rad or m: beyond it no joint of a body is meant


def bounded(tree: Tree, value: float, key: str) -> float:
    """A coordinate's value (rad or m), InputError naming ``key`` when it is not finite or beyond
    COORDINATE_BOUND (a rotation of 1e300 rad loses every digit of its angle)."""
    if not (math.isfinite(value) and abs(value) <= COORDINATE_BOUND):
        raise InputError(tree.path, "coordinate value beyond the physical bound", key=key,
                         expected=f"a finite value of at most {COORDINATE_BOUND:g} (rad or m) in size", found=value)
    return value


def _plain_function_value(tree: Tree, element: ET.Element, x: float, owner: str) -> float:
    tag = element.tag
    if tag == "Constant":
        return float(numbers(tree, element, "value", 1, owner)[0])
    if tag == "LinearFunction":
        slope, intercept = numbers(tree, element, "coefficients", 2, owner)
        return float(slope * x + intercept)
    if tag == "PolynomialFunction":
        text = (element.findtext("coefficients") or "0").split()
        count = len(text)
        return float(np.polyval(numbers(tree, element, "coefficients", count, owner) if count else [0.0], x))
    return spline_value(tree, element, x, owner)


def spline_value(tree: Tree, element: ET.Element, x: float, owner: str) -> float:
    """A PiecewiseLinearFunction or spline at ``x`` inside its knots' range.

    At a knot every kind gives the knot's value exactly. Between knots: linear interpolation for a
    PiecewiseLinearFunction; an interpolating cubic (natural for NaturalCubicSpline, not-a-knot for
    SimmSpline and GCVSpline) for the splines. SimmSpline's own end conditions and GCVSpline's degree
    differ from these between knots, by the curvature of the data over one knot interval; outside the
    knots the model's curve is extrapolated by OpenSim in ways spinal does not reproduce, so refused.
    """
    from scipy.interpolate import CubicSpline

    try:
        xs = np.array([float(v) for v in (element.findtext("x") or "").split()])
        ys = np.array([float(v) for v in (element.findtext("y") or "").split()])
    except ValueError:
        raise InputError(tree.path, "not numbers", key=f"{owner}/{element.tag}", expected="knots x and y") from None
    if not (xs.size and xs.size == ys.size and np.isfinite(xs).all() and np.isfinite(ys).all()
            and (np.diff(xs) > 0).all() and xs[0] <= x <= xs[-1]):
        raise InputError(tree.path, "cannot evaluate this function at the default coordinate value", key=owner,
                         expected="finite, increasing knots x with as many y, and the value inside the knots' range",
                         found=f"{element.tag} with {xs.size} x, {ys.size} y, at {x:g}")
    knot = np.flatnonzero(np.abs(xs - x) <= 1e-12 * max(1.0, abs(x)))
    if knot.size:
        return float(ys[knot[0]])
    if element.tag == "PiecewiseLinearFunction" or xs.size < 3:
        return float(np.interp(x, xs, ys))
    return float(CubicSpline(xs, ys, bc_type="natural" if element.tag == "NaturalCubicSpline" else "not-a-knot")(x))


def inner_function(tree: Tree, element: ET.Element, owner: str) -> ET.Element:
    """The function element inside ``element`` (directly, or in a ``<function>`` wrapper)."""
    for child in list(element) + [g for c in element if c.tag == "function" for g in c]:
        if child.tag in FUNCTIONS:
            return child
    raise InputError(tree.path, "no function", key=owner, expected="one of " + ", ".join(FUNCTIONS))


# --------------------------------------------------------------------------- joints and the default pose
def default_values(tree: Tree) -> dict[str, float]:
    """Coordinate name -> default value (rad or m), dependent coordinates of the enabled
    CoordinateCouplerConstraints set from their independent ones (OpenSim assembles them so)."""
    out = {}
    for element in (e for e in tree.by_path.values() if e.tag == "Coordinate"):
        path = tree.path_of(element)
        out[element.get("name")] = bounded(tree, float(numbers(tree, element, "default_value", 1, path)[0]),
                                           f"{path}/default_value")
    couplers = [c for c in tree.by_path.values() if c.tag == "CoordinateCouplerConstraint"
                if (c.findtext("isEnforced") or "true").strip() != "false"
                and (c.findtext("isDisabled") or "false").strip() != "true"]
    for _ in range(len(couplers)):           # a chain of couplers settles in at most as many passes
        for coupler in couplers:
            owner = tree.path_of(coupler)
            independent = (coupler.findtext("independent_coordinate_names") or "").split()
            dependent = (coupler.findtext("dependent_coordinate_name") or "").strip()
            holder = coupler.find("coupled_coordinates_function")
            if len(independent) != 1 or dependent not in out or holder is None:
                raise InputError(tree.path, "coordinate coupler spinal cannot evaluate", key=owner,
                                 expected="one independent coordinate, a known dependent one and a function",
                                 found=f"{' '.join(independent) or 'none'} -> {dependent or 'none'}")
            out[dependent] = function_value(tree, inner_function(tree, holder, owner),
                                            out.get(independent[0], 0.0), owner)
    return out


def axis_value(tree: Tree, axis: ET.Element, defaults: dict, owner: str) -> float:
    """A TransformAxis' value at the default coordinates (rad or m)."""
    names = (axis.findtext("coordinates") or "").split()
    if len(names) > 1:
        raise InputError(tree.path, "a transform axis of several coordinates", key=owner,
                         expected="one coordinate per axis", found=" ".join(names))
    x = defaults.get(names[0], 0.0) if names else 0.0
    return function_value(tree, inner_function(tree, axis, owner), x, owner)


def axis_rotation(direction: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` (rad) about the unit of ``direction``, (3, 3)."""
    norm = np.linalg.norm(direction)
    return np.eye(3) if norm == 0 or angle == 0 else rotvec_to_matrix(angle * direction / norm)


def custom_motion(tree: Tree, joint: ET.Element, path: str, defaults: dict) -> Pose:
    """A CustomJoint's SpatialTransform at the default coordinates (Simbody's FunctionBased
    mobilizer): rotation1..3 about their axes in turn, each axis in the frame the previous rotations
    left (body-fixed); translation1..3 along their axes in the parent frame."""
    rotation, translation = np.eye(3), np.zeros(3)
    for axis in joint.iter("TransformAxis"):
        name = axis.get("name", "")
        owner = f"{path}/{name}"
        value = axis_value(tree, axis, defaults, owner)
        direction = numbers(tree, axis, "axis", 3, owner)
        if name.startswith("rotation"):
            rotation = rotation @ axis_rotation(direction, value)
        elif name.startswith("translation"):
            translation += value * direction
    return Pose(rotation, translation)


def joint_motion(tree: Tree, joint: ET.Element, path: str, defaults: dict) -> Pose:
    """Pose of the child frame M in the parent frame F at the default coordinates."""
    coords = [c.get("name") for c in joint.iter("Coordinate")]
    values = [defaults.get(c, 0.0) for c in coords]
    if joint.tag == "WeldJoint":
        return IDENTITY
    if joint.tag == "CustomJoint":
        return custom_motion(tree, joint, path, defaults)
    if joint.tag == "PinJoint" and values:
        return Pose(xyz_rotation(np.array([0.0, 0.0, values[0]])), np.zeros(3))
    if joint.tag == "SliderJoint" and values:
        return Pose(np.eye(3), np.array([values[0], 0.0, 0.0]))
    sequence = EULER_JOINTS.get(joint.tag)
    if sequence and len(values) == len(sequence):     # "XY" is "XYZ" with no Z turn
        return Pose(xyz_rotation(np.pad(np.asarray(values, float), (0, 3 - len(values)))), np.zeros(3))
    if joint.tag == "FreeJoint" and len(values) == 6:
        return Pose(xyz_rotation(np.array(values[:3])), np.array(values[3:]))
    if joint.tag == "PlanarJoint" and len(values) == 3:
        return Pose(xyz_rotation(np.array([0.0, 0.0, values[0]])), np.array([values[1], values[2], 0.0]))
    moving = [f"{c} = {v:g}" for c, v in zip(coords, values) if abs(v) > 1e-12]
    if moving:
        raise InputError(tree.path, "non-zero default coordinate", key=path,
                         expected=f"0 for every coordinate of a {joint.tag} (spinal computes its default pose "
                                  "only at zero)", found=", ".join(moving))
    return IDENTITY


def joint_elements(tree: Tree) -> list[tuple[str, ET.Element]]:
    """(path, element) of every joint of the JointSet."""
    return [(p, e) for p, e in tree.by_path.items() if e.find("socket_parent_frame") is not None
            and e.find("socket_child_frame") is not None]


def body_poses(tree: Tree) -> tuple[dict, tuple]:
    """Pose in ground of every body (default pose) and the joints, walking the tree from ground."""
    defaults = default_values(tree)
    links = []
    for path, element in joint_elements(tree):
        parent_base, in_parent = frame_in_base(tree, *tree.resolve(path, element.findtext("socket_parent_frame"),
                                                                   "socket_parent_frame"))
        child_base, in_child = frame_in_base(tree, *tree.resolve(path, element.findtext("socket_child_frame"),
                                                                 "socket_child_frame"))
        links.append((path, element, parent_base, in_parent, child_base, in_child,
                      joint_motion(tree, element, path, defaults)))
    ground = next((p for p, e in tree.by_path.items() if e.tag == "Ground"), "/ground")
    pose, joints, pending = {ground: IDENTITY}, [], list(links)
    while pending:
        ready = [link for link in pending if link[2] in pose]
        if not ready:
            raise InputError(tree.path, "joints do not connect these bodies to ground", key="JointSet",
                             expected="a tree of joints rooted at ground", found=", ".join(link[0] for link in pending))
        for _path, element, parent, in_parent, child, in_child, motion in ready:
            frame = pose[parent].then(in_parent).then(motion)
            pose[child] = frame.then(in_child.inverse())
            joints.append(Joint(element.get("name"), element.tag, name_of(parent), name_of(child), frame.translation))
        pending = [link for link in pending if all(link is not r for r in ready)]
    return {name_of(p): q for p, q in pose.items() if p != ground}, tuple(joints)


def name_of(path: str) -> str:
    """Last component of a component path."""
    return path.rsplit("/", 1)[-1]


# --------------------------------------------------------------------------- muscles
def point_in_ground(tree: Tree, path: str, element: ET.Element, pose: dict, defaults: dict) -> PathPoint:
    """A path point's body and ground position at the default pose; inactive conditional points flagged."""
    frame_path, frame = tree.resolve(path, element.findtext("socket_parent_frame"), "socket_parent_frame")
    base, in_base = frame_in_base(tree, frame_path, frame)
    location = numbers(tree, element, "location", 3, path)
    active = True
    if element.tag == "MovingPathPoint":
        location = moving_location(tree, path, element, defaults, location)
    if element.tag == "ConditionalPathPoint":
        low, high = numbers(tree, element, "range", 2, path)
        coordinate = name_of(element.findtext("socket_coordinate") or "")
        active = bool(low <= defaults.get(coordinate, 0.0) <= high)
    if name_of(base) not in pose:
        raise InputError(tree.path, "path point on a body no joint connects", key=path, found=name_of(base))
    ground = pose[name_of(base)].then(in_base).apply(location)
    return PathPoint(element.get("name"), element.tag, name_of(base), ground, active)


def moving_location(tree: Tree, path: str, element: ET.Element, defaults: dict, location: np.ndarray) -> np.ndarray:
    """A MovingPathPoint's location: its x/y/z_location functions at their coordinates' defaults."""
    out = location.copy()
    for k, axis in enumerate("xyz"):
        holder = element.find(f"{axis}_location")
        if holder is None:
            continue
        coordinate = name_of(element.findtext(f"socket_{axis}_coordinate") or "")
        out[k] = function_value(tree, inner_function(tree, holder, f"{path}/{axis}_location"),
                                defaults.get(coordinate, 0.0), f"{path}/{axis}_location")
    return out


def read_muscles(tree: Tree, pose: dict) -> tuple:
    """Every force element with a GeometryPath and a max_isometric_force, its points in path order."""
    defaults = default_values(tree)
    muscles = []
    for path, element in tree.by_path.items():
        geometry = element.find("GeometryPath")
        if geometry is None or element.find("max_isometric_force") is None:
            continue
        points = tuple(point_in_ground(tree, tree.path_of(p), p, pose, defaults)
                       for p in geometry.iter() if p.tag in PATH_POINTS)
        wraps = tuple(w.findtext("wrap_object") or w.get("name", "") for w in geometry.iter("PathWrap"))
        force = float(numbers(tree, element, "max_isometric_force", 1, path)[0])
        muscles.append(Muscle(element.get("name"), element.tag, force, points, wraps))
    return tuple(muscles)


def body_mass(tree: Tree, element: ET.Element, owner: str) -> float:
    """A body's mass (kg), at least 0 and at most the heaviest subject (spinal.bounds.BODY_WEIGHT_N / g)."""
    mass = float(numbers(tree, element, "mass", 1, owner)[0])
    if not 0.0 <= mass <= MAX_BODY_MASS_KG:
        raise InputError(tree.path, "body mass out of range", key=f"{owner}/mass",
                         expected=f"0 .. {MAX_BODY_MASS_KG:.0f} kg (plausibility bound)", found=mass)
    return mass


def read_model(path: str | Path) -> Model:
    """The model's bodies (mass kg, centre of mass m), default pose, joints and muscles."""
    tree = parse_model(path)
    pose, joints = body_poses(tree)
    mass, com = {}, {}
    for body_path, element in tree.by_path.items():
        if element.tag == "Body":
            mass[element.get("name")] = body_mass(tree, element, body_path)
            com[element.get("name")] = numbers(tree, element, "mass_center", 3, body_path)
    return Model(Path(path), tree.model.get("name", Path(path).stem), mass, com, pose, joints,
                 read_muscles(tree, pose))
