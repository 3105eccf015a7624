"""``spinal study --noise-on readings`` on a biplanar set-up, against the tube-shift pair at the same noise."""

import json
from pathlib import Path

import numpy as np
import pandas as pd

from spinal.cli import main

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data" / "boy11"


def landmark_errors(config: str, out: Path) -> pd.Series:
    argv = ["study", str(SAMPLE / config), "--noise-on", "readings", "--sigma-mm", "0.1", "--trials", "6",
            "--seed", "3", "--no-progress", "--out", str(out)]
    assert main(argv) == 0
    return pd.read_parquet(out / "trials.parquet")["landmark_rms_error_mm"]


def test_biplanar_readings_noise_beats_the_tube_shift_at_the_same_sigma(tmp_path):
    biplanar = landmark_errors("run_biplanar.toml", tmp_path / "biplanar")
    tube = landmark_errors("run.toml", tmp_path / "tube")
    # biplanar: every co-ordinate seen in full on one film at magnification 1.25, Y on both: per-axis SD
    # about 0.08, 0.057, 0.08 mm, 3-D RMS about 0.13 mm; tube shift: depth SD dZ/dp * sigma sqrt(2) with
    # dZ/dp = c b / (b + p)^2 = 11..17 over the spine's heights above the film, 3-D RMS about 1.5-2.4 mm
    assert np.all((biplanar > 0.07) & (biplanar < 0.2))
    assert np.all((tube > 1.0) & (tube < 3.0))
    assert tube.median() > 8 * biplanar.median()
    headline = json.loads((tmp_path / "tube" / "summary.json").read_text())["headline"]
    assert headline.startswith("With film reading errors of SD 0.1 mm")          # not "landmark errors"
