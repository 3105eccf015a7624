"""Pixel <-> film mm conversion and the [scan] section (issue 9, item 1)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stereo.scans import ORIENTATIONS, ScanGeometry, orientation_matrix, scan_from_table, scan_toml_lines

SHAPE = (1125, 438)


def test_upright_orientation_maps_right_to_x_and_up_to_y():
    scan = ScanGeometry(0.8, "+x+y", (350.0, 900.0))
    centre = scan.origin(SHAPE)
    np.testing.assert_allclose(centre, [218.5, 562.0])
    film = scan.pixels_to_film(centre + np.array([[10.0, 0.0], [0.0, -10.0], [0.0, 0.0]]), SHAPE)
    np.testing.assert_allclose(film, [[8.0, 0.0], [0.0, 8.0], [0.0, 0.0]], atol=1e-12)


@pytest.mark.parametrize("orientation, right, up", [("-x+y", (-1, 0), (0, 1)), ("+y-x", (0, 1), (-1, 0)),
                                                    ("-y-x", (0, -1), (-1, 0)), ("+x-y", (1, 0), (0, -1))])
def test_other_orientations(orientation, right, up):
    scan = ScanGeometry(0.5, orientation, (350.0, 900.0), origin_px=(100.0, 200.0))
    film = scan.pixels_to_film([[102.0, 200.0], [100.0, 198.0]], SHAPE)  # 2 px right, 2 px up
    np.testing.assert_allclose(film, [np.array(right) * 1.0, np.array(up) * 1.0], atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(ORIENTATIONS), st.floats(0.05, 2.0),
       st.lists(st.tuples(st.floats(-2000, 2000), st.floats(-2000, 2000)), min_size=1, max_size=20))
def test_round_trip(orientation, mm_per_pixel, pixels):
    scan = ScanGeometry(mm_per_pixel, orientation, (350.0, 900.0))
    pixels = np.array(pixels)
    back = scan.film_to_pixels(scan.pixels_to_film(pixels, SHAPE), SHAPE)
    np.testing.assert_allclose(back, pixels, atol=1e-9)
    assert abs(np.linalg.det(orientation_matrix(orientation))) == 1.0


def test_dpi_and_expected_shape():
    scan = scan_from_table({"dpi": 254, "orientation": "+y+x", "film_size_mm": [350, 900]}, "s.toml")
    assert scan.mm_per_pixel == pytest.approx(0.1)
    assert scan.expected_shape() == (3500, 9000)  # turned a quarter: film x runs down the image
    sample = ScanGeometry(0.8, "+x+y", (350.0, 900.0))
    assert sample.expected_shape() == SHAPE and sample.size_problem(SHAPE) is None
    message = sample.size_problem((1125, 300))
    assert "expected 438 x 1125 px" in message and "found 300 x 1125 px" in message


def test_toml_lines_read_back():
    import tomllib

    scan = ScanGeometry(0.8, "-x+y", (350.0, 900.0), (10.0, 20.0), 3.0)
    table = tomllib.loads("\n".join(scan_toml_lines(scan)))["scan"]
    assert scan_from_table(table, "x.toml") == scan


GOOD = {"mm_per_pixel": 0.8, "orientation": "+x+y", "film_size_mm": [350.0, 900.0]}
BAD = [
    ({"dpi": 32}, "scan.mm_per_pixel", "both"),
    ({"mm_per_pixel": None}, "scan.mm_per_pixel", "neither"),
    ({"mm_per_pixel": -0.8}, "scan.mm_per_pixel", "-0.8"),
    ({"mm_per_pixel": "0.8"}, "scan.mm_per_pixel", "'0.8'"),
    ({"orientation": "+x+x"}, "scan.orientation", "'+x+x'"),
    ({"film_size_mm": [350.0]}, "scan.film_size_mm", "[350.0]"),
    ({"film_size_mm": None}, "scan.film_size_mm", "missing"),
    ({"origin_px": [1.0, "a"]}, "scan.origin_px", "'a'"),
    ({"size_tolerance_mm": -1}, "scan.size_tolerance_mm", "-1"),
    ({"pixel_mm": 1}, "scan.pixel_mm", "'pixel_mm'"),
]


@pytest.mark.parametrize("change, key, found", BAD)
def test_malformed_scan_tables(change, key, found):
    table = {k: v for k, v in (GOOD | change).items() if v is not None}
    with pytest.raises(ValueError) as info:
        scan_from_table(table, "setup.toml")
    message = str(info.value)
    assert message.startswith("setup.toml: key '") and key in message and found in message
    assert "\n" not in message
