"""Rigid-body consistency: distance changes between postures, flags at a tolerance from the reading noise."""

import numpy as np
import pytest

from geometry import consistency as cons
from geometry import rotations as rot
from tests.geometry.synthetic import body_points, random_poses

N_VERTEBRAE = 17
NOISE_MM = 0.1
TRIALS = 300


def spine_postures(rng, trials):
    """17 vertebrae x 14 landmarks in two postures, 0.1 mm isotropic noise, ``trials`` repetitions."""
    body = body_points()
    n_pts = len(body)
    index = np.repeat(np.arange(N_VERTEBRAE), n_pts)
    positions = []
    for _ in range(2):
        r, t = random_poses(rng, (N_VERTEBRAE,))
        positions.append((np.einsum("bij,pj->bpi", r, body) + t[:, None]).reshape(-1, 3))
    noise = lambda: rng.normal(scale=NOISE_MM, size=(trials,) + positions[0].shape)  # noqa: E731
    return index, positions[0] + noise(), positions[1] + noise(), np.eye(3) * NOISE_MM ** 2


def test_clean_data_flags_nothing_in_99_percent_of_trials():
    rng = np.random.default_rng(11)
    index, ref, cur, cov = spine_postures(rng, TRIALS)
    result = cons.rigid_consistency(index, N_VERTEBRAE, ref, cur, cov, cov)
    flagged_trials = np.sum(result.flagged.any(axis=-1) | result.body_flagged.any(axis=-1))
    assert flagged_trials <= 0.01 * TRIALS, flagged_trials
    # the distance changes estimate the reading error: rms(dd)/2 ~ 0.1 mm
    assert np.nanmean(result.body_error_estimate_mm) == pytest.approx(NOISE_MM, rel=0.1)


def test_injected_2mm_misreading_is_found():
    rng = np.random.default_rng(12)
    index, ref, cur, cov = spine_postures(rng, TRIALS)
    bad = rng.integers(0, ref.shape[1], size=TRIALS)
    direction = rng.normal(size=(TRIALS, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    cur[np.arange(TRIALS), bad] += 2.0 * direction
    result = cons.rigid_consistency(index, N_VERTEBRAE, ref, cur, cov, cov)
    found = result.flagged[np.arange(TRIALS), bad]
    wrongly = result.flagged.sum(axis=-1) - found
    assert found.all()
    assert np.mean(wrongly > 0) <= 0.01
    assert np.all(result.body_flagged[np.arange(TRIALS), index[bad]])


def test_lateral_shift_of_spinous_tip_is_flagged():
    """A shift across the directions to the other points barely changes distances, the superposition sees it."""
    body = body_points()
    index = np.zeros(len(body), dtype=int)
    r = rot.rotvec_to_matrix([0.2, 0.1, -0.3])
    cur = body @ r.T + [5.0, 1.0, 2.0]
    cur[0] += [2.0, 0.0, 0.0]  # SP_tip moved laterally by 2 mm
    cov = np.eye(3) * NOISE_MM ** 2
    result = cons.rigid_consistency(index, 1, body, cur, cov, cov)
    assert result.flagged[0] and result.flagged.sum() == 1
    assert result.distance_change_mm[0] < 1.0  # the distance summary alone would not have caught it


def test_distance_change_values():
    ref = np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]])
    cur = ref.copy()
    cur[1, 0] = 11.0  # pair (0,1) longer by 1; pairs (1,2), (1,3) by sqrt(221) - sqrt(200)
    members = cons.group_members(np.zeros(4, dtype=int), 1)
    change = cons.pair_distance_changes(ref, cur, members)
    assert change[0, 0, 1] == pytest.approx(1.0)
    assert change[0, 1, 2] == pytest.approx(np.sqrt(221) - np.sqrt(200))
    assert change[0, 2, 3] == 0.0 and np.isnan(change[0, 0, 0])


def test_missing_landmark_is_not_tested():
    rng = np.random.default_rng(13)
    index, ref, cur, cov = spine_postures(rng, 1)
    cur[0, 5] = np.nan
    result = cons.rigid_consistency(index, N_VERTEBRAE, ref, cur, cov, cov)
    assert np.isnan(result.distance_change_mm[0, 5]) and not result.flagged[0, 5]
    assert np.isfinite(result.distance_change_mm[0, 6])


def test_bad_false_alarm_rejected():
    with pytest.raises(ValueError, match="probability"):
        cons.rigid_consistency(np.zeros(3, int), 1, np.zeros((3, 3)), np.zeros((3, 3)), np.eye(3), np.eye(3), 0.0)
