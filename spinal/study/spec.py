"""What a sensitivity study is: its spec (subject tables, chain settings, truth, noise model).

:func:`build_spec` reads a run configuration and a truth posture file into a small picklable
:class:`StudySpec`, the one object sent to every worker; its ``key`` (a content hash of the
inputs) identifies the worker state cached by :func:`spinal.study.trials.worker_context`.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import pandas as pd

from geometry.rotations import quaternion_to_matrix
from solve.chain import ChainSettings
from solve.reconcile import ReconcileOptions
from spinal.config import chain_settings, input_files
from spinal.errors import InputError
from stereo.dlt import ProjectiveGeometry
from stereo.reconstruct import IdealGeometry

NOISE_TARGETS = ("readings", "landmarks")
DEFAULT_TOLERANCE = 1e-3           # largest slack / scale below which the deformed LP counts as closed
DEFAULT_TRUTH = "postures/consistent_small.csv"    # relative to the subject folder
DEFAULT_CHUNK = 20                                 # trials per chunk (a Dask task costs about 2 ms)
CLOSURE_LEVEL = 0.95                               # joint coverage of the uncertainty-based closure box


@dataclass(frozen=True, eq=False)
class StudySpec:
    """Everything a worker needs to run trials: subject tables, chain settings, truth, noise model.

    truth_positions : (S, B, 3) mm; truth_rotations : (S, B, 3, 3); bodies.csv order, step 0 upright
    stereo : the set-up's geometry for readings noise: IdealGeometry (tube shift, eq. 5-4..5-6) or
        ProjectiveGeometry (projective and biplanar set-ups: DLT matrices); ``view`` and ``origin_mm`` of the set-up
    tolerance : feasibility tolerance relative to the slack scales (dimensionless)
    body_weight_N : the subject's body weight (slack also reported as a fraction of it)
    closure_level : joint coverage of the whitened box of the uncertainty-based closure test
    reconcile : the options of every trial's reconciliation (``spinal study --reconcile``), None: off
    key : identity of the spec (content hash), used to cache the worker state
    """

    tables: dict
    settings: ChainSettings
    truth_positions: np.ndarray
    truth_rotations: np.ndarray
    noise_on: str
    stereo: IdealGeometry | ProjectiveGeometry
    view: str
    origin_mm: tuple
    tolerance: float = DEFAULT_TOLERANCE
    flexion_fraction: float = 0.0
    key: str = ""
    truth_label: str = ""
    body_weight_N: float = float("nan")
    closure_level: float = CLOSURE_LEVEL
    reconcile: ReconcileOptions | None = None


def truth_poses(path: Path, bodies: pd.DataFrame, final_step: int | None) -> tuple[np.ndarray, np.ndarray, int]:
    """Positions (S, B, 3) and rotations (S, B, 3, 3) of steps 0..final of a posture file."""
    from spinal.lp_io import read_poses, step_poses
    poses = read_poses(path)
    steps = sorted(set(int(s) for s in poses["step"]))
    final = steps[-1] if final_step is None else final_step
    if final < 1 or final not in steps:
        raise InputError(path, "no such final step", column="step", expected=f"a step >= 1 of {steps}", found=final)
    pairs = [step_poses(poses, k, bodies) for k in range(final + 1)]
    positions = np.stack([p for p, _ in pairs])
    quats = np.stack([q for _, q in pairs])
    return positions, quaternion_to_matrix(quats / np.linalg.norm(quats, axis=-1, keepdims=True)), final


def content_hash(*parts) -> str:
    """Short SHA-256 of files (Paths) and plain values: the identity of a study's inputs."""
    digest = hashlib.sha256()
    for part in parts:
        digest.update(part.read_bytes() if isinstance(part, Path) else part if isinstance(part, bytes)
                      else repr(part).encode())
    return digest.hexdigest()[:16]


UPRIGHT_METRIC = "upright=effective"      # the upright poses' error in the metric (solve.reconcile_metric)


def reconcile_identity(options: ReconcileOptions) -> bytes:
    """The reconciliation's part of a study's identity: the options' repr and the metric's tag (trials
    reconciled with the upright held exact in the metric do not mix with these).

    Without sampled SEs (``se_samples`` 0, the default of a study, :mod:`spinal.study.session`) the
    SE-sampling keys are left out, so that a study made before they existed resumes."""
    sampled = options.se_samples > 0
    kept = ", ".join(f"{f.name}={getattr(options, f.name)!r}" for f in fields(options)
                     if sampled or not f.name.startswith("se_"))
    return f"{type(options).__name__}({kept}), {UPRIGHT_METRIC}".encode()


def build_spec(config, truth_path: Path, final_step: int | None, noise_on: str,
               tolerance: float = DEFAULT_TOLERANCE, reconcile: ReconcileOptions | None = None) -> StudySpec:
    """The study's spec from a run configuration (spinal.config.RunConfig) and a truth posture file.

    reconcile : options of the per-trial reconciliation, None for none; part of the study's identity
    """
    from spinal.subject import load_subject
    from stereo.setup import StereoSetup
    if noise_on not in NOISE_TARGETS:
        raise InputError(None, "unknown noise target", key="--noise-on", expected=" or ".join(NOISE_TARGETS),
                         found=noise_on)
    subject = load_subject(config.subject.path)
    setup = StereoSetup.from_toml(config.stereo.setup)
    positions, rotations, final = truth_poses(truth_path, subject.bodies, final_step)
    tables = {k: getattr(subject, k) for k in ("bodies", "landmarks", "muscles", "couplings", "elements", "discs")}
    files = input_files(config) + [truth_path]       # every input file, by content: a changed one is another study
    # a study without reconciliation keeps the identity it had before the option existed (it resumes)
    identity = [] if reconcile is None else [reconcile_identity(reconcile)]
    key = content_hash(*files, final, noise_on, tolerance, *identity)
    geometry = setup.geometry if setup.mode == "ideal" else ProjectiveGeometry(setup.projection_matrices)
    return StudySpec(tables, chain_settings(config), positions, rotations, noise_on, geometry, setup.view,
                     tuple(setup.origin_mm), tolerance, 0.0, key, f"{truth_path.name} steps 0..{final}",
                     float(subject.body_weight_N), reconcile=reconcile)
