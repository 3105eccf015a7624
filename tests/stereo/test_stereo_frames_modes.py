"""Views (stereo <-> anatomical axes) and the comparator reading mode through the CLI."""

import numpy as np
import pandas as pd
import pytest

from spinal.cli import main
from stereo.frames import VIEWS, to_anatomical, to_stereo, view_rotation


@pytest.mark.parametrize("view", VIEWS)
def test_views_are_rotations_and_round_trip(view):
    rot = view_rotation(view)
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    points = np.random.default_rng(0).normal(size=(5, 3)) * 100
    back, _ = to_anatomical(to_stereo(points, view, (1.0, 2.0, 3.0)), None, view, (1.0, 2.0, 3.0))
    np.testing.assert_allclose(back, points, atol=1e-12)


def test_lateral_left_film_measures_depth_towards_the_right():
    # film on the subject's left: height above the film grows towards the right (-X), film y is up
    anatomical, _ = to_anatomical(np.array([[0.0, 0.0, 10.0], [0.0, 5.0, 0.0], [7.0, 0.0, 0.0]]), None, "lateral_L")
    np.testing.assert_allclose(anatomical, [[-10.0, 0, 0], [0, 5.0, 0], [0, 0, 7.0]])


def test_covariance_is_rotated():
    cov = np.diag([1.0, 2.0, 30.0])[None]
    _, rotated = to_anatomical(np.zeros((1, 3)), cov, "lateral_R")
    np.testing.assert_allclose(np.diag(rotated[0]), [30.0, 2.0, 1.0])


def test_unknown_view():
    with pytest.raises(ValueError, match="view: expected one of"):
        view_rotation("oblique")


def test_comparator_readings_give_the_digitised_result(sample, tmp_path, capsys):
    readings = pd.read_csv(sample / "readings.csv", comment="#")
    comparator = pd.DataFrame({"posture": readings["posture"], "landmark": readings["landmark"],
                               "x1_mm": readings["x1_mm"], "y1_mm": readings["y1_mm"],
                               "px_mm": readings["x1_mm"] - readings["x2_mm"],
                               "py_mm": readings["y1_mm"] - readings["y2_mm"], "sigma_mm": 0.1})
    comparator.to_csv(tmp_path / "comparator.csv", index=False, float_format="%.10f")
    for name, source in (("a.csv", sample / "readings.csv"), ("b.csv", tmp_path / "comparator.csv")):
        assert main(["reconstruct", str(source), "--setup", str(sample / "setup.toml"), "--fiducials",
                     str(sample / "fiducials.csv"), "-o", str(tmp_path / name)]) == 0
    capsys.readouterr()
    a, b = (pd.read_csv(tmp_path / n, comment="#") for n in ("a.csv", "b.csv"))
    np.testing.assert_allclose(a[["X_mm", "Y_mm", "Z_mm"]], b[["X_mm", "Y_mm", "Z_mm"]], atol=1e-6)
    # py read directly: the mean-y term and the parallax term each carry one reading's variance
    assert (b["cov_ZZ_mm2"] < a["cov_ZZ_mm2"]).all()
