"""Film registration from index marks: recovery, RANSAC outliers, residuals."""

import numpy as np
import pytest

from stereo.registration import apply_transform, fit_registration, invert_transform, similarity_matrix

MARKS = np.array([(x, y) for x in (-160.0, 160.0) for y in np.linspace(-400, 400, 6)])


def test_similarity_recovers_misregistration():
    truth = similarity_matrix(0.5, (1.5, -0.4))
    rng = np.random.default_rng(1)
    read = apply_transform(invert_transform(truth), MARKS) + rng.normal(0, 0.1, MARKS.shape)
    reg = fit_registration(read, MARKS, "similarity")
    assert abs(reg.rotation_deg - 0.5) < 0.02
    np.testing.assert_allclose(reg.matrix[:, 2], truth[:, 2], atol=0.15)
    assert 0.05 < reg.rms_mm < 0.2 and reg.inliers.all()
    # a reading in the middle of the film lands within 0.1 mm of its nominal position
    point = np.array([[30.0, 100.0]])
    np.testing.assert_allclose(reg.apply(apply_transform(invert_transform(truth), point)), point, atol=0.1)


def test_ransac_rejects_a_misread_mark():
    truth = similarity_matrix(-0.3, (0.8, 0.2))
    read = apply_transform(invert_transform(truth), MARKS)
    read[3] += (4.0, -3.0)
    reg = fit_registration(read, MARKS, "similarity")
    assert not reg.inliers[3] and reg.inliers.sum() == len(MARKS) - 1
    assert np.linalg.norm(reg.residuals_mm[3]) > 4.0
    np.testing.assert_allclose(reg.matrix, truth, atol=1e-6)


def test_affine_recovers_shear():
    truth = np.array([[1.001, 0.002, 1.0], [-0.001, 0.999, -2.0]])
    read = apply_transform(invert_transform(truth), MARKS)
    reg = fit_registration(read, MARKS, "affine")
    np.testing.assert_allclose(reg.matrix, truth, atol=1e-8)


@pytest.mark.parametrize("transform, n", [("similarity", 1), ("affine", 2)])
def test_too_few_marks(transform, n):
    with pytest.raises(ValueError, match="needs at least"):
        fit_registration(MARKS[:n], MARKS[:n], transform)


def test_unknown_transform():
    with pytest.raises(ValueError, match="transform: expected"):
        fit_registration(MARKS, MARKS, "projective")
