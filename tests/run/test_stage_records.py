"""Every stage command takes --record FILE.rrd and logs its own stage with the run's entity tree."""

from pathlib import Path

import pytest

from spinal.cli import main
from spinal.review import read_recording

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data" / "boy11"
STEREO = SAMPLE / "stereo"


@pytest.fixture(scope="module")
def stages(tmp_path_factory):
    d = tmp_path_factory.mktemp("stages")
    assert main(["reconstruct", str(STEREO / "readings.csv"), "--setup", str(STEREO / "setup.toml"), "--fiducials",
                 str(STEREO / "fiducials.csv"), "-o", str(d / "landmarks.csv"), "--record", str(d / "rec.rrd")]) == 0
    assert main(["nodes", str(d / "landmarks.csv"), "--subject", str(SAMPLE), "--upright", "flexion.0", "--final",
                 "flexion.1", "-o", str(d / "nodes"), "--record", str(d / "nodes.rrd")]) == 0
    assert main(["structural", str(d / "nodes"), "--subject", str(SAMPLE), "-o", str(d / "st"),
                 "--record", str(d / "st.rrd")]) == 0
    assert main(["equilibrium", str(d / "nodes"), "--subject", str(SAMPLE), "--step", "0", "-o", str(d / "eq"),
                 "--record", str(d / "eq.rrd")]) == 0
    return d


def test_reconstruct_records_films_and_landmarks(stages):
    steps = read_recording(stages / "rec.rrd").steps
    assert steps["/world/landmarks"] == [0, 1, 2, 3, 4] and "/films/flexion.2/film2/corrected" in steps


def test_structural_records_elements_applied_and_reactions(stages):
    steps = read_recording(stages / "st.rrd").steps
    assert steps["/world/elements"] == [1] and steps["/world/applied"] == [1] and steps["/world/reactions"] == [1]


def test_equilibrium_records_strands_and_lp(stages):
    contents = read_recording(stages / "eq.rrd")
    assert contents.steps["/world/strands"] == [0] and contents.numbers["status"] == "optimal"


def test_nodes_records(stages):
    assert any(e.startswith("/world/vertebrae/") for e in read_recording(stages / "nodes.rrd").steps)


def test_calibrate_records_the_phantom(tmp_path):
    setup = tmp_path / "setup.toml"
    args = ["calibrate", str(STEREO / "phantom_readings.csv"), "--phantom", str(STEREO / "phantom.csv"),
            "-o", str(setup), "--record", str(tmp_path / "cal.rrd")]
    start = STEREO / "setup_start.toml"
    assert main(args + (["--setup", str(start)] if start.exists() else [])) == 0
    steps = read_recording(tmp_path / "cal.rrd").steps
    assert steps["/world/landmarks"] == [0] and "/films/phantom/film1/readings" in steps
