"""Distortion models: exact OpenCV inverse, grid calibration, residuals."""

import numpy as np
import pytest

from stereo.distortion import BrownConrady, fit_brown_conrady, fit_grid_polynomial

GRID = np.array([(x, y) for y in np.arange(-440.0, 441, 20) for x in np.arange(-160.0, 161, 20)])
TRUE = BrownConrady((4.0, -12.0), 500.0, (2e-3, -6e-4, 1.5e-4, -1e-4, 0.0))


def test_undistort_inverts_the_forward_model():
    observed = TRUE.distort(GRID)
    assert np.abs(observed - GRID).max() > 0.5  # the distortion is not negligible
    np.testing.assert_allclose(TRUE.correct(observed), GRID, atol=1e-9)


@pytest.mark.parametrize("fit", [fit_brown_conrady, fit_grid_polynomial])
def test_grid_calibration_removes_distortion(fit):
    rng = np.random.default_rng(2)
    observed = TRUE.distort(GRID) + rng.normal(0, 0.1, GRID.shape)
    result = fit(GRID, observed)
    # residuals are the reading noise: 2-D RMS of 0.1 mm per axis is 0.141 mm
    assert 0.12 < result.rms_mm < 0.16
    points = np.array([[0.0, 0.0], [150.0, 420.0], [-150.0, -420.0], [80.0, -200.0]])
    np.testing.assert_allclose(result.model.correct(TRUE.distort(points)), points, atol=0.06)


def test_noise_free_brown_conrady_fit_is_exact():
    result = fit_brown_conrady(GRID, TRUE.distort(GRID))
    assert result.rms_mm < 1e-6


def test_too_few_grid_nodes():
    with pytest.raises(ValueError, match="at least 21 nodes"):
        fit_grid_polynomial(GRID[:10], GRID[:10], degree=5)
