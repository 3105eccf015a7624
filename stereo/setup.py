"""The stereo set-up: geometry, view, reading uncertainty, fiducials, distortion; TOML in and out.

The one class in the stage packages that reads a file (issue 3 asks for it).
Errors are ``ValueError`` with one line naming the file and the key,
expected versus found. The TOML it writes is commented, with the unit in every
key name or, for dimensionless numbers, in the comment.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from stereo.biplanar import VIEW_NAMES, RadiographView, projection_matrices
from stereo.distortion import BrownConrady, GridPolynomial, monomial_exponents
from stereo.dlt_exchange import MAX_CONDITION, camera_condition
from stereo.errors import error_line
from stereo.frames import VIEWS
from stereo.reconstruct import IdealGeometry
from stereo.registration import TRANSFORMS

MODES = ("ideal", "projective", "biplanar")
ACTIONS = ("warn", "fail")
DISTORTION_MODELS = ("none", "brown_conrady", "polynomial")
# Plausibility bounds (docs/reliability.md): the thesis's stand has b = 60 mm, c = 1000 mm, readings to 0.1 mm.
MAX_BASE_SHIFT_MM = 5000.0
MAX_FILM_FOCUS_MM = 10000.0       # also bounds |K1|, |K2|
MIN_SIGMA_MM, MAX_SIGMA_MM = 1e-6, 100.0   # 1 nm: its square (1e-12 mm^2) stays a normal float
MAX_K_SIGMA = 100.0               # y-parallax tolerance in SDs


@dataclass(frozen=True, eq=False)
class FiducialSet:
    """Index marks fixed to the stand at the film plane.

    ids : (M,) mark names
    nominal_mm : (M, 2) ndarray, mm, nominal film positions
    transform : 'similarity' or 'affine'
    ransac_threshold_mm : RANSAC inlier distance, mm
    """

    ids: tuple[str, ...]
    nominal_mm: np.ndarray
    transform: str = "similarity"
    ransac_threshold_mm: float = 0.5


@dataclass(frozen=True, eq=False)
class StereoSetup:
    """Everything needed to turn a stereo pair's readings into 3-D points.

    base_shift_mm, film_focus_mm, k1_mm, k2_mm : eq. 5-4..5-6 constants, mm
    view : 'AP', 'PA', 'lateral_L', 'lateral_R' (stereo.frames)
    origin_mm : (3,) anatomical position of the film reference point O3, mm
    mode : 'ideal' (eq. 5-4..5-6), 'projective' (DLT matrices + triangulation) or 'biplanar'
        (frontal + lateral films, each its own source and detector; DLT matrices or the geometry of
        ``radiographs``; reconstructed as 'projective'). Outside 'ideal' the epipolar check replaces the
        y-parallax check (its tolerance and action are the y_parallax keys) and b, c are information only.
    sigma_mm : standard deviation of one reading, mm
    y_parallax_k_sigma : tolerance of the y-parallax check in standard deviations of |y' - y''|
    y_parallax_action : 'warn' or 'fail'
    fiducials : FiducialSet or None
    distortion : BrownConrady, GridPolynomial or None
    projection_matrices : (2, 3, 4) ndarray or None; required by mode 'projective' (and 'biplanar',
        where it follows from ``radiographs`` when not calibrated)
    radiographs : (frontal, lateral) RadiographView or None: the biplanar source and detector geometry
    calibration : dict of reported numbers (standard errors, residuals) or None
    """

    base_shift_mm: float
    film_focus_mm: float
    k1_mm: float = 0.0
    k2_mm: float = 0.0
    view: str = "AP"
    origin_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mode: str = "ideal"
    sigma_mm: float = 0.1
    y_parallax_k_sigma: float = 3.0
    y_parallax_action: str = "warn"
    fiducials: FiducialSet | None = None
    distortion: BrownConrady | GridPolynomial | None = None
    projection_matrices: np.ndarray | None = None
    calibration: dict | None = field(default=None)
    radiographs: tuple[RadiographView, RadiographView] | None = None

    @property
    def uses_projections(self) -> bool:
        """True when points are triangulated from the DLT matrices (modes 'projective' and 'biplanar')."""
        return self.mode != "ideal"

    @property
    def geometry_covariance(self) -> np.ndarray | None:
        """(4, 4) ndarray, mm^2: covariance of b, c, K1, K2 from the calibration record, or None."""
        rows = (self.calibration or {}).get("geometry_covariance_mm2")
        return None if rows is None else np.asarray(rows, dtype=float)

    @property
    def geometry(self) -> IdealGeometry:
        return IdealGeometry(self.base_shift_mm, self.film_focus_mm, self.k1_mm, self.k2_mm)

    def with_geometry(self, geometry: IdealGeometry, **changes) -> StereoSetup:
        """A copy with new eq. 5-4..5-6 constants (and any other field changes)."""
        return replace(self, base_shift_mm=geometry.base_shift_mm, film_focus_mm=geometry.film_focus_mm,
                       k1_mm=geometry.k1_mm, k2_mm=geometry.k2_mm, **changes)

    @classmethod
    def from_toml(cls, path: str | Path, start: bool = False) -> StereoSetup:
        """Load and validate a set-up file; ValueError naming the file and key on any defect.

        ``start``: a calibration's starting set-up, which may name a projective or biplanar mode
        before any projections exist (the calibration fits them).
        """
        path = Path(path)
        if path.is_dir():
            raise ValueError(f"{path}: is a folder; expected a TOML file (the stereo set-up)")
        if not path.is_file():
            raise ValueError(f"{path}: file not found")
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: not valid TOML: {exc}") from None
        except UnicodeDecodeError as exc:
            raise ValueError(f"{path}: not UTF-8 text ({exc.reason})") from None
        return setup_from_dict(data, TomlKeys(path), start)


class TomlKeys:
    """Typed access to TOML keys with one-line errors naming the file and key."""

    def __init__(self, path: Path):
        self.path = path

    def error(self, key: str, expected: str, found) -> ValueError:
        return ValueError(error_line(self.path, key=key, expected=expected, found=found))

    def table(self, data: dict, name: str, required: bool, known: tuple[str, ...]) -> dict | None:
        if name not in data:
            if required:
                raise ValueError(error_line(self.path, f"missing section [{name}]", key=name))
            return None
        table = data[name]
        if not isinstance(table, dict):
            raise self.error(name, "a table", table)
        for key in table:
            if key not in known:
                raise self.error(f"{name}.{key}", "one of " + ", ".join(known), key)
        return table

    def default(self, full: str, default):
        """The default of an absent key; an absent key without one is an error naming it."""
        if default is None:
            raise ValueError(error_line(self.path, "missing", key=full))
        return default

    def number(self, table: dict, section: str, key: str, default=None, minimum=None, strict=False,
               maximum=None) -> float:
        full = f"{section}.{key}"
        if key not in table:
            return float(self.default(full, default))
        value = table[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.error(full, "a finite number", value)
        if minimum is not None and (value < minimum or (strict and value == minimum)):
            raise self.error(full, f"a value {'>' if strict else '>='} {minimum:g}", value)
        if maximum is not None and abs(value) > maximum:
            raise self.error(full, f"|value| <= {maximum:g} (plausibility bound)", value)
        return float(value)

    def choice(self, table: dict, section: str, key: str, choices, default=None) -> str:
        full = f"{section}.{key}"
        value = table.get(key, default)
        if value is None:
            raise ValueError(error_line(self.path, "missing", key=full))
        if value not in choices:
            raise self.error(full, "one of " + ", ".join(choices), value)
        return value

    def numbers(self, table: dict, section: str, key: str, length: int | None = None, default=None) -> tuple:
        full = f"{section}.{key}"
        if key not in table:
            return tuple(self.default(full, default))
        value = table[key]
        ok = isinstance(value, list) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
        if not ok or (length is not None and len(value) != length):
            size = f"{length} " if length is not None else ""
            raise self.error(full, f"a list of {size}finite numbers", value)
        return tuple(float(v) for v in value)


_STEREO_KEYS = ("base_shift_mm", "film_focus_mm", "k1_mm", "k2_mm", "view", "origin_mm", "mode")
_READING_KEYS = ("sigma_mm",)
_CHECK_KEYS = ("y_parallax_k_sigma", "y_parallax_action")
_FIDUCIAL_KEYS = ("transform", "ransac_threshold_mm", "ids", "x_mm", "y_mm")
_DISTORTION_KEYS = ("model", "centre_mm", "scale_mm", "coefficients", "degree", "coefficients_x_mm",
                    "coefficients_y_mm")
_PROJECTIVE_KEYS = ("film1_matrix", "film2_matrix")
_VIEW_FIELDS = ("source_mm", "detector_origin_mm", "detector_x", "detector_y")
_BIPLANAR_KEYS = tuple(f"{view}_{name}" for view in VIEW_NAMES for name in _VIEW_FIELDS)
# [scan] (scan resolution and orientation of digitised films) is read by stereo.scans; accepted here so one
# set-up file serves both the digitiser and the reconstruction.
_SECTIONS = ("stereo", "readings", "checks", "fiducials", "distortion", "projective", "biplanar", "calibration",
             "scan")


def setup_from_dict(data: dict, keys: TomlKeys, start: bool = False) -> StereoSetup:
    for name in data:
        if name not in _SECTIONS:
            raise keys.error(name, "a section among " + ", ".join(_SECTIONS), name)
    stereo = keys.table(data, "stereo", True, _STEREO_KEYS)
    readings = keys.table(data, "readings", False, _READING_KEYS) or {}
    checks = keys.table(data, "checks", False, _CHECK_KEYS) or {}
    mode = keys.choice(stereo, "stereo", "mode", MODES, default="ideal")
    radiographs = _biplanar(data, keys, mode)
    matrices = _projective(data, keys)
    if matrices is None and radiographs is not None:
        matrices = projection_matrices(*radiographs)
    if mode != "ideal" and matrices is None and not start:
        section = "[projective] or [biplanar]" if mode == "biplanar" else "[projective]"
        raise ValueError(error_line(keys.path, f"missing section {section}, required by stereo.mode = '{mode}'",
                                    key="projective"))
    if mode == "ideal":
        nominal = (None, None)
    else:
        nominal = (1.0, 1.0) if matrices is None else nominal_base_and_distance(matrices)
    values = dict(
        base_shift_mm=keys.number(stereo, "stereo", "base_shift_mm", default=nominal[0], minimum=0, strict=True,
                                  maximum=MAX_BASE_SHIFT_MM),
        film_focus_mm=keys.number(stereo, "stereo", "film_focus_mm", default=nominal[1], minimum=0, strict=True,
                                  maximum=MAX_FILM_FOCUS_MM),
        k1_mm=keys.number(stereo, "stereo", "k1_mm", default=0.0, maximum=MAX_FILM_FOCUS_MM),
        k2_mm=keys.number(stereo, "stereo", "k2_mm", default=0.0, maximum=MAX_FILM_FOCUS_MM),
        view=keys.choice(stereo, "stereo", "view", VIEWS),
        origin_mm=keys.numbers(stereo, "stereo", "origin_mm", 3, default=(0.0, 0.0, 0.0)),
        mode=mode,
        sigma_mm=keys.number(readings, "readings", "sigma_mm", default=0.1, minimum=MIN_SIGMA_MM, maximum=MAX_SIGMA_MM),
        y_parallax_k_sigma=keys.number(checks, "checks", "y_parallax_k_sigma", default=3.0, minimum=0, strict=True,
                                       maximum=MAX_K_SIGMA),
        y_parallax_action=keys.choice(checks, "checks", "y_parallax_action", ACTIONS, default="warn"),
        fiducials=_fiducials(data, keys),
        distortion=_distortion(data, keys),
        projection_matrices=matrices,
        calibration=_calibration(data, keys),
        radiographs=radiographs,
    )
    return StereoSetup(**values)


def nominal_base_and_distance(matrices: np.ndarray) -> tuple[float, float]:
    """(distance between the two foci, mean focus distance from the frame origin), mm, of (2, 3, 4) projections.

    The b and c a non-ideal set-up reports for information (they enter no reconstruction).
    """
    centres = [np.linalg.svd(m)[2][-1] for m in matrices]
    centres = np.array([c[:3] / c[3] if abs(c[3]) > 1e-12 else np.full(3, np.inf) for c in centres])
    base = float(np.linalg.norm(centres[0] - centres[1]))
    distance = float(np.mean(np.linalg.norm(centres, axis=1)))
    return ((base if np.isfinite(base) and base > 0 else 1.0),
            (distance if np.isfinite(distance) and distance > 0 else 1.0))


def _biplanar(data: dict, keys: TomlKeys, mode: str) -> tuple[RadiographView, RadiographView] | None:
    """The [biplanar] source and detector geometry (mode 'biplanar' only), or None."""
    table = keys.table(data, "biplanar", False, _BIPLANAR_KEYS)
    if table is None:
        return None
    if mode != "biplanar":
        raise keys.error("stereo.mode", "'biplanar' with a [biplanar] section", mode)
    views = []
    for view in VIEW_NAMES:
        fields = {name: keys.numbers(table, "biplanar", f"{view}_{name}", 3) for name in _VIEW_FIELDS}
        try:
            views.append(RadiographView(**fields))
        except ValueError as exc:
            raise ValueError(error_line(keys.path, str(exc), key=f"biplanar.{view}_*")) from None
    return views[0], views[1]


def _calibration(data: dict, keys: TomlKeys) -> dict | None:
    """The [calibration] record; its geometry_covariance_mm2 must be 4 rows of 4 numbers."""
    table = data.get("calibration")
    if table is None:
        return None
    if not isinstance(table, dict):
        raise keys.error("calibration", "a table", table)
    rows = table.get("geometry_covariance_mm2")
    if rows is not None:
        if not isinstance(rows, list) or len(rows) != 4 or not all(isinstance(r, list) for r in rows):
            raise keys.error("calibration.geometry_covariance_mm2", "4 rows of 4 numbers", rows)
        matrix = np.array([keys.numbers({"geometry_covariance_mm2": r}, "calibration", "geometry_covariance_mm2", 4)
                           for r in rows])
        symmetric = np.allclose(matrix, matrix.T)
        if not symmetric or np.linalg.eigvalsh((matrix + matrix.T) / 2).min() < -1e-12 * abs(matrix).max():
            raise keys.error("calibration.geometry_covariance_mm2", "a symmetric positive semi-definite matrix", rows)
    return dict(table)


def _fiducials(data: dict, keys: TomlKeys) -> FiducialSet | None:
    table = keys.table(data, "fiducials", False, _FIDUCIAL_KEYS)
    if table is None:
        return None
    ids = table.get("ids")
    if not isinstance(ids, list) or not all(isinstance(i, str) and i for i in ids) or len(set(ids)) != len(ids):
        raise keys.error("fiducials.ids", "a list of distinct non-empty mark names", ids)
    x = keys.numbers(table, "fiducials", "x_mm", len(ids))
    y = keys.numbers(table, "fiducials", "y_mm", len(ids))
    transform = keys.choice(table, "fiducials", "transform", TRANSFORMS, default="similarity")
    least = 2 if transform == "similarity" else 3
    if len(ids) < least:
        raise keys.error("fiducials.ids", f"at least {least} marks for a {transform} transform", len(ids))
    threshold = keys.number(table, "fiducials", "ransac_threshold_mm", default=0.5, minimum=0, strict=True,
                            maximum=MAX_BASE_SHIFT_MM)
    nominal = np.column_stack([x, y])
    apart = np.linalg.norm(nominal[:, None] - nominal[None], axis=-1) + np.eye(len(ids))
    if (apart <= 1e-6).any():
        # two marks at one place are one mark: a registration then fits whichever of them it likes
        first = int(np.argwhere(apart <= 1e-6)[0][0])
        raise keys.error("fiducials.x_mm", "marks at distinct positions (x_mm, y_mm)",
                         f"{ids[first]} at the position of another mark")
    if transform == "affine" and _collinear(nominal):
        # an affine fit is fixed in one direction only (a similarity, by two marks, is not)
        raise keys.error("fiducials.y_mm", "marks around the film for an affine transform, not all on one line "
                         "(x_mm, y_mm)", "all marks on one line")
    return FiducialSet(tuple(ids), nominal, transform, threshold)


def _collinear(points: np.ndarray, tolerance: float = 1e-6) -> bool:
    """Whether (N, 2) points lie on one line (or one point): the smaller singular value of their
    centred positions below ``tolerance`` of the larger (or both zero)."""
    singular = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    return bool(singular[-1] <= tolerance * singular[0] or singular[0] == 0.0)


def _distortion(data: dict, keys: TomlKeys) -> BrownConrady | GridPolynomial | None:
    table = keys.table(data, "distortion", False, _DISTORTION_KEYS)
    if table is None:
        return None
    model = keys.choice(table, "distortion", "model", DISTORTION_MODELS)
    if model == "none":
        return None
    centre = keys.numbers(table, "distortion", "centre_mm", 2)
    scale = keys.number(table, "distortion", "scale_mm", minimum=0, strict=True, maximum=MAX_FILM_FOCUS_MM)
    if model == "brown_conrady":
        return BrownConrady(centre, scale, keys.numbers(table, "distortion", "coefficients", 5))
    degree = table.get("degree")
    if isinstance(degree, bool) or not isinstance(degree, int) or not 1 <= degree <= 9:
        raise keys.error("distortion.degree", "an integer from 1 to 9", degree)
    n_terms = len(monomial_exponents(degree))
    return GridPolynomial(centre, scale, degree, keys.numbers(table, "distortion", "coefficients_x_mm", n_terms),
                          keys.numbers(table, "distortion", "coefficients_y_mm", n_terms))


def _projective(data: dict, keys: TomlKeys) -> np.ndarray | None:
    table = keys.table(data, "projective", False, _PROJECTIVE_KEYS)
    if table is None:
        return None
    matrices = []
    for key in _PROJECTIVE_KEYS:
        rows = table.get(key)
        if not isinstance(rows, list) or len(rows) != 3 or not all(isinstance(r, list) for r in rows):
            raise keys.error(f"projective.{key}", "3 rows of 4 numbers", rows)
        matrices.append([keys.numbers({key: row}, "projective", key, 4) for row in rows])
        if not camera_condition(matrices[-1]) < MAX_CONDITION:
            raise keys.error(f"projective.{key}", f"a projection whose left 3x3 block is invertible (condition < "
                             f"{MAX_CONDITION:.0e})", f"condition {camera_condition(matrices[-1]):.3g}")
    return np.array(matrices, dtype=float)


def _fmt(value) -> str:
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return repr(float(value))


def setup_to_toml_text(setup: StereoSetup) -> str:
    """The commented TOML text of a set-up (read back by :meth:`StereoSetup.from_toml`)."""
    out = ["# Stereo X-ray set-up (spinal, stage 1). Thesis ch. 5.5, eq. 5-4..5-6.", ""]
    out += _stereo_lines(setup) + _fiducial_lines(setup.fiducials) + _distortion_lines(setup.distortion)
    if setup.projection_matrices is not None:
        out += ["", "[projective]  # DLT projections, stereo frame (mm) -> film (mm), homogeneous 3x4, rows"]
        for key, matrix in zip(_PROJECTIVE_KEYS, setup.projection_matrices):
            out.append(f"{key} = [{', '.join(_fmt(row) for row in matrix)}]")
    out += _biplanar_lines(setup.radiographs)
    if setup.calibration:
        out += ["", "[calibration]  # how the values above were fitted (information only)"]
        out += [f"{k} = {_fmt(v)}" for k, v in setup.calibration.items()]
    return "\n".join(out) + "\n"


def _biplanar_lines(radiographs) -> list[str]:
    if radiographs is None:
        return []
    out = ["", "[biplanar]  # frontal (film 1) and lateral (film 2) views, stereo frame, mm; film axes orthonormal"]
    for view, geometry in zip(VIEW_NAMES, radiographs):
        out += [f"{view}_source_mm = {_fmt(geometry.source_mm)}  # focus position, mm",
                f"{view}_detector_origin_mm = {_fmt(geometry.detector_origin_mm)}  # detector point read as (0, 0), mm",
                f"{view}_detector_x = {_fmt(geometry.detector_x)}  # film x axis (unit vector)",
                f"{view}_detector_y = {_fmt(geometry.detector_y)}  # film y axis (unit vector)"]
    return out


def _stereo_lines(setup: StereoSetup) -> list[str]:
    return ["[stereo]",
            f"base_shift_mm = {_fmt(setup.base_shift_mm)}  # b: tube shift between the exposures, mm (> 0)",
            f"film_focus_mm = {_fmt(setup.film_focus_mm)}  # c: film to focus distance, mm (> 0)",
            f"k1_mm = {_fmt(setup.k1_mm)}  # K1: film x of the foot of the mid-focus point, mm",
            f"k2_mm = {_fmt(setup.k2_mm)}  # K2: film y of the foot of the mid-focus point, mm",
            f"view = {_fmt(setup.view)}  # where the film is: AP, PA, lateral_L, lateral_R",
            f"origin_mm = {_fmt(setup.origin_mm)}  # anatomical X, Y, Z of the film reference point O3, mm",
            f"mode = {_fmt(setup.mode)}  # ideal (eq. 5-4..5-6), projective or biplanar (DLT + triangulation)",
            "", "[readings]",
            f"sigma_mm = {_fmt(setup.sigma_mm)}  # standard deviation of one film reading, mm",
            "", "[checks]",
            f"y_parallax_k_sigma = {_fmt(setup.y_parallax_k_sigma)}  # tolerance, in SDs of |y' - y''| (ideal) or of "
            "the epipolar distance (projective, biplanar), dimensionless",
            f"y_parallax_action = {_fmt(setup.y_parallax_action)}  # warn or fail"]


def _fiducial_lines(fid: FiducialSet | None) -> list[str]:
    if fid is None:
        return []
    return ["", "[fiducials]  # index marks fixed to the stand at the film plane",
            f"transform = {_fmt(fid.transform)}  # similarity or affine",
            f"ransac_threshold_mm = {_fmt(fid.ransac_threshold_mm)}  # RANSAC inlier distance, mm",
            f"ids = {_fmt(list(fid.ids))}  # mark names",
            f"x_mm = {_fmt(fid.nominal_mm[:, 0])}  # nominal film x, mm",
            f"y_mm = {_fmt(fid.nominal_mm[:, 1])}  # nominal film y, mm"]


def _distortion_lines(model) -> list[str]:
    lines = ["", "[distortion]  # of the reading chain, applied to film readings before registration"]
    if model is None:
        return lines + ['model = "none"  # none, brown_conrady or polynomial']
    lines += [f"model = {_fmt(model.model)}  # none, brown_conrady or polynomial",
              f"centre_mm = {_fmt(model.centre_mm)}  # distortion / normalisation centre, film x, y, mm",
              f"scale_mm = {_fmt(model.scale_mm)}  # normalising length, mm"]
    if isinstance(model, BrownConrady):
        return lines + [f"coefficients = {_fmt(model.coefficients)}"
                        "  # k1, k2, p1, p2, k3 (OpenCV order), dimensionless"]
    return lines + [f"degree = {model.degree}  # total degree of the correction polynomial",
                    f"coefficients_x_mm = {_fmt(model.coefficients_x_mm)}  # ideal x = sum a_ij u^i v^j, mm",
                    f"coefficients_y_mm = {_fmt(model.coefficients_y_mm)}  # ideal y, mm"]
