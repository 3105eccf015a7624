"""Shared set-up of the study tests: the sample config, truth posture files, small specs."""

from pathlib import Path

import numpy as np
import pandas as pd

from spinal.config import load_config
from spinal.study import build_spec

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data" / "boy11"
CONFIG = SAMPLE / "run.toml"
FLEXION = SAMPLE / "postures" / "flexion.csv"


def still_posture(folder: Path) -> Path:
    """A truth whose step 1 is its upright step 0: the chain closes with zero slack on it exactly."""
    poses = pd.read_csv(FLEXION, comment="#")
    upright = poses[poses["step"] == 0]
    moved = upright.assign(step=1)
    path = folder / "still.csv"
    pd.concat([upright, moved]).to_csv(path, index=False, float_format="%.17g")
    return path


def spec(truth: Path = FLEXION, noise_on: str = "landmarks", final_step: int | None = 1, tolerance: float = 1e-3):
    return build_spec(load_config(CONFIG), truth, final_step, noise_on, tolerance)


def bar_values(path) -> dict:
    """BarChart values of a recording's static bar charts by entity, and every entity under 'entities'."""
    from rerun.chunk import RrdReader
    out = {"entities": set()}
    for chunk in RrdReader(str(path)).store().stream().to_chunks():
        out["entities"].add(chunk.entity_path)
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if n.endswith("BarChart:values")]
        if names:
            cell = batch.column(batch.schema.names.index(names[0])).to_pylist()[-1]
            out[chunk.entity_path] = np.asarray(cell[0]["buffer"] if isinstance(cell[0], dict) else cell, float).ravel()
    return out
