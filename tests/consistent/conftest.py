"""Fixtures shared by the self-consistent posture tests: the sample subject and its complete model."""

from pathlib import Path

import pytest

from solve.chain import CompleteModel
from spinal.subject import load_subject

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data" / "boy11"


@pytest.fixture(scope="module")
def subject():
    return load_subject(SAMPLE)


@pytest.fixture(scope="module")
def model(subject):
    return CompleteModel.from_subject(subject)
