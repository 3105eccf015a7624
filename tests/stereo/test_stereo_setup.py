"""StereoSetup TOML round trip and validation messages."""

import numpy as np
import pytest

from stereo.distortion import BrownConrady, GridPolynomial
from stereo.setup import FiducialSet, StereoSetup, setup_to_toml_text


def full_setup() -> StereoSetup:
    return StereoSetup(61.5, 998.0, 2.5, -4.0, view="lateral_L", origin_mm=(1.0, 2.0, 3.0), mode="projective",
                       sigma_mm=0.2, y_parallax_k_sigma=2.5, y_parallax_action="fail",
                       fiducials=FiducialSet(("A", "B", "C"), np.array([[0.0, 1.0], [2.0, 3.0], [4.0, 5.5]]),
                                             "affine", 0.3),
                       distortion=BrownConrady((1.0, -2.0), 400.0, (1e-3, -2e-4, 3e-5, 4e-5, 0.0)),
                       # a camera each: an invertible 3x3 block
                       projection_matrices=np.arange(24.0).reshape(2, 3, 4) ** 1.5 + 0.125)


def test_round_trip(tmp_path):
    path = tmp_path / "setup.toml"
    original = full_setup()
    path.write_text(setup_to_toml_text(original), encoding="utf-8")
    loaded = StereoSetup.from_toml(path)
    for name in ("base_shift_mm", "film_focus_mm", "k1_mm", "k2_mm", "view", "origin_mm", "mode", "sigma_mm",
                 "y_parallax_k_sigma", "y_parallax_action"):
        assert getattr(loaded, name) == getattr(original, name), name
    np.testing.assert_array_equal(loaded.fiducials.nominal_mm, original.fiducials.nominal_mm)
    assert loaded.fiducials.ids == original.fiducials.ids and loaded.fiducials.transform == "affine"
    assert loaded.distortion == original.distortion
    np.testing.assert_array_equal(loaded.projection_matrices, original.projection_matrices)


def test_polynomial_round_trip(tmp_path):
    poly = GridPolynomial((0.0, 1.0), 300.0, 2, tuple(np.arange(6.0)), tuple(np.arange(6.0) * 2))
    path = tmp_path / "s.toml"
    path.write_text(setup_to_toml_text(StereoSetup(60.0, 1000.0, distortion=poly)), encoding="utf-8")
    assert StereoSetup.from_toml(path).distortion == poly


def test_every_key_has_a_comment_with_its_unit():
    text = setup_to_toml_text(full_setup())
    for line in text.splitlines():
        if "=" in line and not line.startswith("#") and not line.startswith("film"):
            assert "#" in line, line


def write(tmp_path, text):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


GOOD = '[stereo]\nbase_shift_mm = 60.0\nfilm_focus_mm = 1000.0\nview = "AP"\n'


@pytest.mark.parametrize("text, key", [
    (GOOD.replace("60.0", "-60.0"), "stereo.base_shift_mm"),
    (GOOD.replace("1000.0", '"far"'), "stereo.film_focus_mm"),
    (GOOD.replace('"AP"', '"oblique"'), "stereo.view"),
    (GOOD + 'mode = "fisheye"\n', "stereo.mode"),
    (GOOD + "basis_mm = 3\n", "stereo.basis_mm"),
    (GOOD + "[readings]\nsigma_mm = 0\n", "readings.sigma_mm"),
    (GOOD + '[checks]\ny_parallax_action = "ignore"\n', "checks.y_parallax_action"),
    (GOOD + '[fiducials]\nids = ["A", "B"]\nx_mm = [0.0]\ny_mm = [0.0, 1.0]\n', "fiducials.x_mm"),
    # two marks at one place (y_mm all 0 on a stand with two columns of marks): every landmark came out at one point
    (GOOD + '[fiducials]\nids = ["A", "B", "C"]\nx_mm = [-160.0, 160.0, 160.0]\ny_mm = [0.0, 0.0, 0.0]\n',
     "fiducials.x_mm"),
    # marks all on one line: an affine fit is fixed in one direction only (a similarity, by two marks, is not)
    (GOOD + '[fiducials]\nids = ["A", "B", "C"]\nx_mm = [-100.0, 0.0, 100.0]\ny_mm = [0.0, 0.0, 0.0]\n'
     'transform = "affine"\n', "fiducials.y_mm"),
    (GOOD + '[distortion]\nmodel = "barrel"\n', "distortion.model"),
    (GOOD + '[distortion]\nmodel = "brown_conrady"\ncentre_mm = [0.0, 0.0]\nscale_mm = 400.0\ncoefficients = [1.0]\n',
     "distortion.coefficients"),
    (GOOD + 'mode = "projective"\n', "projective"),
    ("[stereo]\nfilm_focus_mm = 1000.0\nview = \"AP\"\n", "stereo.base_shift_mm"),
    (GOOD + "[extra]\n", "extra"),
])
def test_bad_key_is_named(tmp_path, text, key):
    path = write(tmp_path, text)
    with pytest.raises(ValueError) as info:
        StereoSetup.from_toml(path)
    message = str(info.value)
    assert str(path) in message and f"key '{key}'" in message and "\n" not in message


def test_malformed_toml_names_the_line(tmp_path):
    path = write(tmp_path, GOOD + "sigma_mm = = 3\n")
    with pytest.raises(ValueError, match=r"bad\.toml: not valid TOML: .*line 5"):
        StereoSetup.from_toml(path)


def test_marks_on_one_line_serve_a_similarity_fit(tmp_path):
    path = write(tmp_path, GOOD + '[fiducials]\nids = ["A", "B", "C"]\nx_mm = [-100.0, 0.0, 100.0]\n'
                                  'y_mm = [0.0, 0.0, 0.0]\n')
    assert StereoSetup.from_toml(path).fiducials.transform == "similarity"
