"""The run configuration: a commented TOML file read once into typed, validated dataclasses.

Every key carries its unit in its name; every key has a documented default
(see ``sample_data/boy11/run.toml``). An unknown section or key is an error
that lists the valid ones; a wrong type, a value out of range or a file that
does not exist is an error naming the key. Paths are relative to the config
file's folder.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, fields
from pathlib import Path

from solve.lp.criteria import CRITERIA
from spinal import bounds
from spinal.errors import InputError
from spinal.tables import MAX_PATH_CHARS, read_toml

PARALLAX_ACTIONS = ("warn", "fail")


@dataclass(frozen=True)
class SubjectConfig:
    """[subject]"""
    path: Path                                  # subject folder (docs/subject_schema.md)


@dataclass(frozen=True)
class StereoConfig:
    """[stereo]"""
    setup: Path                                 # stereo set-up TOML (stereo.setup)
    readings: Path                              # film readings CSV of every posture
    fiducials: Path | None = None               # index-mark readings per posture and film, or none
    y_parallax: str = "warn"                    # warn | fail on readings beyond the y-parallax tolerance
    scans: Path | None = None                   # folder of scans <posture>_film1.png, _film2.png + setup.toml [scan]


@dataclass(frozen=True)
class GeometryConfig:
    """[geometry]"""
    upright_posture: str = "0"                  # posture label of the upright readings (step 0)
    final_posture: str = "1"                    # posture label of the deformed readings
    steps: int = 1                              # increments from upright to final (thesis: 1, 3, 4)


@dataclass(frozen=True)
class LoadsConfig:
    """[loads]"""
    dead_load_N: float = 0.0                    # load carried by the arms (thesis: 550 N), N
    appliances: Path | None = None              # external appliance forces CSV, or none


@dataclass(frozen=True)
class LPConfig:
    """[lp]"""
    criterion: str = "linear"                   # linear | minmax | quadratic
    reaction_weight: float = 2.5                # objective weight of reaction forces (thesis 1 or 2.5)
    moment_weight_upright: float = 16.0         # weight of reaction moments, upright (thesis 12 or 16)
    moment_weight_flexed: float = 2.0           # at full flexion (thesis 1 or 2); spinal run gives it to the
                                                # deformed LP, where only the head/T1 reaction is free
    slack_weight: float = 1000.0                # objective weight of each equation's slack (thesis 10.5)


@dataclass(frozen=True)
class ReconcileConfig:
    """[reconcile] (docs/reconcile.md)"""
    enabled: bool = False                       # also reconcile the final posture into reconciled/
    gross_error_sd: float = 4.0                 # normalised adjustment (SD) beyond which a landmark is suspect
    max_iterations: int = 1000                  # SQP steps at most
    bar_rounds: int = 20                        # rounds of "bars held, then the tension-only rule" at most
    tol: float = 1e-8                           # largest missing wrench at the end, of the largest load
    se_samples: int = 20                        # perturbed-data reconciliations for the group-force SEs (0: linearised)
    se_seed: int = 0                            # their random seed
    se_draw_scale: float = 1.0                  # their draws' multiple of the measurements' SD (SD divided by it)


@dataclass(frozen=True)
class RunConfig:
    """The whole configuration."""
    path: Path
    subject: SubjectConfig
    stereo: StereoConfig
    geometry: GeometryConfig
    loads: LoadsConfig
    lp: LPConfig
    reconcile: ReconcileConfig = ReconcileConfig()


SECTIONS = {"subject": SubjectConfig, "stereo": StereoConfig, "geometry": GeometryConfig,
            "loads": LoadsConfig, "lp": LPConfig, "reconcile": ReconcileConfig}
PATH_KEYS = {("subject", "path"), ("stereo", "setup"), ("stereo", "readings"), ("stereo", "fiducials"),
             ("stereo", "scans"), ("loads", "appliances")}
POSITIVE = {("geometry", "steps"), ("lp", "reaction_weight"), ("lp", "slack_weight"), ("reconcile", "gross_error_sd"),
            ("reconcile", "max_iterations"), ("reconcile", "bar_rounds"), ("reconcile", "tol"),
            ("lp", "moment_weight_upright"), ("lp", "moment_weight_flexed")}
NON_NEGATIVE = {("loads", "dead_load_N"), ("reconcile", "se_samples"), ("reconcile", "se_seed")}
MAX_STEPS = bounds.MAX_STEPS
# largest plausible value of a number key (docs/reliability.md)
MAXIMUM = {("geometry", "steps"): MAX_STEPS, ("loads", "dead_load_N"): bounds.FORCE_N,
           ("lp", "reaction_weight"): bounds.OBJECTIVE_WEIGHT, ("lp", "moment_weight_upright"): bounds.OBJECTIVE_WEIGHT,
           ("lp", "moment_weight_flexed"): bounds.OBJECTIVE_WEIGHT, ("lp", "slack_weight"): bounds.OBJECTIVE_WEIGHT,
           ("reconcile", "se_samples"): bounds.MAX_SE_SAMPLES, ("reconcile", "se_draw_scale"): bounds.MAX_SE_DRAW_SCALE,
           ("reconcile", "max_iterations"): bounds.MAX_ITERATIONS, ("reconcile", "gross_error_sd"):
           bounds.MAX_GROSS_ERROR_SD, ("reconcile", "bar_rounds"): bounds.MAX_BAR_ROUNDS,
           ("reconcile", "tol"): bounds.MAX_RECONCILE_TOL, ("reconcile", "se_seed"): 2**63 - 1}
MINIMUM = {("reconcile", "se_draw_scale"): bounds.MIN_SE_DRAW_SCALE}
CHOICES = {("lp", "criterion"): CRITERIA, ("stereo", "y_parallax"): PARALLAX_ACTIONS}


def _bound_text(bound) -> str:
    """A bound as written: an integer in full (2**63 - 1, not 9.22337e+18), a float by ``:g``."""
    return str(bound) if isinstance(bound, int) else f"{bound:g}"


def _typed(path: Path, section: str, name: str, value, kind: str):
    """Check one value's type ('int', 'float', 'str' or a path key); returns it converted."""
    key = f"{section}.{name}"
    if (section, name) in PATH_KEYS:
        if not isinstance(value, str) or not value:
            raise InputError(path, "wrong type", key=key, expected="a file or folder path (string)", found=value)
        if "\0" in value or len(value) > MAX_PATH_CHARS:
            raise InputError(path, "not a usable path", key=key,
                             expected=f"a path of at most {MAX_PATH_CHARS} characters without NUL bytes",
                             found=f"{len(value)} characters" if len(value) > 80 else value)
        try:
            target = (path.parent / value).resolve()
        except (RuntimeError, OSError) as exc:      # a symlink loop (Python 3.11 raises RuntimeError)
            raise InputError(path, f"path cannot be resolved ({exc})", key=key, found=value) from None
        if not target.exists():
            raise InputError(path, "file not found", key=key, expected="an existing path", found=str(target))
        return target
    if kind == "bool":
        if not isinstance(value, bool):
            raise InputError(path, "wrong type", key=key, expected="true or false", found=value)
        return value
    if kind == "int":
        if not isinstance(value, int) or isinstance(value, bool):
            raise InputError(path, "wrong type", key=key, expected="an integer", found=value)
        return value
    if kind == "float":
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise InputError(path, "wrong type", key=key, expected="a number", found=value)
        if not math.isfinite(value):
            raise InputError(path, "not finite", key=key, expected="a finite number", found=value)
        return float(value)
    if not isinstance(value, str):
        raise InputError(path, "wrong type", key=key, expected="a string", found=value)
    return value


def _check_range(path: Path, section: str, name: str, value) -> None:
    key = f"{section}.{name}"
    if (section, name) in POSITIVE and not value > 0:
        raise InputError(path, "out of range", key=key, expected="a value > 0", found=value)
    if (section, name) in MAXIMUM and value > MAXIMUM[(section, name)]:
        raise InputError(path, "out of range", key=key, expected=f"at most {_bound_text(MAXIMUM[(section, name)])}",
                         found=value)
    if (section, name) in MINIMUM and not value >= MINIMUM[(section, name)]:
        raise InputError(path, "out of range", key=key, expected=f"at least {MINIMUM[(section, name)]:g}", found=value)
    if (section, name) in NON_NEGATIVE and not value >= 0:
        raise InputError(path, "out of range", key=key, expected="a value >= 0", found=value)
    if (section, name) == ("reconcile", "se_samples") and value == 1:       # an SD needs two draws
        raise InputError(path, "out of range", key=key, expected="0 (linearised SEs only) or at least 2", found=value)
    if (section, name) in CHOICES and value not in CHOICES[(section, name)]:
        raise InputError(path, "unknown value", key=key, expected="one of " + ", ".join(CHOICES[(section, name)]),
                         found=value)


def _section(path: Path, name: str, table, cls):
    """Build one section's dataclass from its TOML table."""
    if not isinstance(table, dict):
        raise InputError(path, "not a section", key=name, expected=f"[{name}]", found=table)
    spec = {f.name: f for f in fields(cls)}
    for key in table:
        if key not in spec:
            raise InputError(path, "unknown key", key=f"{name}.{key}",
                             expected="one of " + ", ".join(f"{name}.{k}" for k in spec))
    values = {}
    for key, f in spec.items():
        if key in table:
            value = _typed(path, name, key, table[key], str(f.type).split(" ")[0])
            _check_range(path, name, key, value)
            values[key] = value
        elif f.default is MISSING:  # no default: the key is required
            raise InputError(path, "missing key", key=f"{name}.{key}")
    return cls(**values)


def load_config(path: str | Path) -> RunConfig:
    """Read and validate a run configuration; raises :class:`InputError` naming the key."""
    path = Path(path).resolve()
    doc = read_toml(path)
    for name in doc:
        if name not in SECTIONS:
            raise InputError(path, "unknown section", key=name, expected="one of " + ", ".join(SECTIONS))
    for name in ("subject", "stereo"):
        if name not in doc:
            raise InputError(path, "missing section", key=name, expected=f"[{name}]")
    parts = {name: _section(path, name, doc.get(name, {}), cls) for name, cls in SECTIONS.items()}
    return RunConfig(path=path, **parts)


def input_files(config: RunConfig) -> list[Path]:
    """Every file the configuration reads, itself first: the identity of a study's inputs covers their content."""
    from spinal.subject import subject_files
    given = [config.stereo.setup, config.stereo.readings, config.stereo.fiducials, config.loads.appliances]
    return [config.path, *subject_files(config.subject.path), *(p for p in given if p is not None)]


def chain_settings(config: RunConfig):
    """The [lp] and [loads] sections as the complete model's settings (appliance file read here, once)."""
    from solve.chain import ChainSettings
    from spinal.lp_io import read_appliances

    appliances = None if config.loads.appliances is None else read_appliances(config.loads.appliances)
    lp = config.lp
    return ChainSettings(criterion=lp.criterion, reaction_weight=lp.reaction_weight,
                         moment_weight_upright=lp.moment_weight_upright, moment_weight_flexed=lp.moment_weight_flexed,
                         slack_weight=lp.slack_weight, dead_load_N=config.loads.dead_load_N, appliances=appliances)
