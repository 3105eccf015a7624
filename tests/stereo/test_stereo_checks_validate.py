"""The y-parallax check's detection and false-alarm rates; phantom validation figures."""

import numpy as np

from stereo.checks import flag_y_parallax, y_parallax, y_parallax_sd
from stereo.reconstruct import project, reconstruct
from stereo.validate import format_report, validation_report


def test_flags_injected_5_sigma_misreadings_and_few_clean_readings(geometry):
    rng = np.random.default_rng(9)
    points = rng.uniform([-60.0, -250.0, 60.0], [60.0, 250.0, 320.0], size=(20000, 3))
    sigma = 0.1
    clean = project(points, geometry) + rng.normal(0, sigma, (20000, 4))
    # misreadings of 5 SD of the y-parallax (5 * sqrt(2) * sigma), on y' or y'', either sign
    bad = clean.copy()
    column = rng.choice([1, 3], 20000)
    bad[np.arange(20000), column] += rng.choice([-1, 1], 20000) * 5 * y_parallax_sd(sigma, "digitised")
    clean_flags, _ = flag_y_parallax(y_parallax(clean, "digitised"), sigma, "digitised", 3.0)
    bad_flags, _ = flag_y_parallax(y_parallax(bad, "digitised"), sigma, "digitised", 3.0)
    assert bad_flags.mean() >= 0.95, bad_flags.mean()
    assert clean_flags.mean() <= 0.01, clean_flags.mean()


def test_comparator_py_uses_its_own_sd():
    flags, tolerance = flag_y_parallax(np.array([0.29, 0.31, np.nan]), 0.1, "comparator", 3.0)
    assert flags.tolist() == [False, True, False] and np.allclose(tolerance, 0.3)


def test_validation_report_figures():
    truth = np.zeros((4, 3))
    estimated = np.array([[1.0, 0, 0], [-1.0, 0, 0], [1.0, 0, 2], [1.0, 0, 2]])
    report = validation_report(estimated, truth, np.broadcast_to(np.eye(3), (4, 3, 3)))
    assert report["bias_X_mm"] == 0.5 and report["bias_Z_mm"] == 1.0
    np.testing.assert_allclose(report["sd_X_mm"], np.std([1, -1, 1, 1], ddof=1))
    np.testing.assert_allclose(report["rms_3d_mm"], np.sqrt((1 + 1 + 5 + 5) / 4))
    assert report["mean_mahalanobis_sq"] == 3.0
    assert "3-D RMS error" in format_report(report, "t")


def test_validation_of_a_noisy_phantom_reconstruction(geometry, spine_points):
    rng = np.random.default_rng(5)
    noisy = project(spine_points, geometry) + rng.normal(0, 0.1, (len(spine_points), 4))
    estimated, covariance = reconstruct(noisy, geometry, sigma_mm=0.1)
    report = validation_report(estimated, spine_points, covariance)
    assert report["sd_Z_mm"] > 5 * report["sd_X_mm"]  # depth is the weak direction
    assert 2.4 < report["mean_mahalanobis_sq"] < 3.6
