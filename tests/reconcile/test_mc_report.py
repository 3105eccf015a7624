"""The Monte Carlo report's helpers (benchmarks/mc_reconcile.py): the pairing of a run's SE trials
with a larger run's spread, the bootstrap intervals and the active-fraction line."""

import numpy as np
import pytest
from scipy.stats import norm

from benchmarks.mc_reconcile import active_line, ratio_interval, spread_values


def rows_of(groups, converged=None, names=("a", "b")):
    converged = [True] * len(groups) if converged is None else converged
    return [{"converged": c, "groups": list(g), "names": list(names)} for g, c in zip(groups, converged)]


def test_the_spread_run_starts_with_the_reported_trials():
    rng = np.random.default_rng(0)
    big = rng.normal(size=(50, 2))
    reported = rows_of(big[:10], converged=[True] * 9 + [False])
    spread_rows = rows_of(big, converged=[True] * 5 + [False] + [True] * 44)
    values, paired = spread_values(reported, spread_rows)
    shared = [0, 1, 2, 3, 4, 6, 7, 8]                  # converged in both (trial 5 not in the spread run, 9 not here)
    assert paired == shared                              # their places among the reported run's converged trials
    assert np.array_equal(values[:8], big[shared])
    assert len(values) == 49 and np.array_equal(values[8:], big[9:])     # then the spread run's others
    own, own_paired = spread_values(reported)
    assert np.array_equal(own, big[:9]) and own_paired == list(range(9))
    with pytest.raises(SystemExit, match="same seeds"):
        spread_values(reported, rows_of(big + 1.0))
    with pytest.raises(SystemExit, match="groups"):
        spread_values(reported, rows_of(big, names=("a", "c")))


def test_ratio_intervals_hold_one_for_calibrated_ses():
    rng = np.random.default_rng(1)
    values = rng.normal(0.0, 2.0, 2000)
    (lo, hi), (rms_lo, rms_hi) = ratio_interval(values, np.full(300, 2.0))
    assert lo < 1.0 < hi and rms_lo < 1.0 < rms_hi and hi - lo < 0.15
    (lo, hi), _ = ratio_interval(values, np.full(300, 3.0))          # overstated by half
    assert lo > 1.35
    # a mostly-zero SE: the mean's interval lies below the model SE's
    se = np.where(rng.random(300) < 0.2, 2.0 * np.sqrt(5.0), 0.0)
    (lo, hi), (rms_lo, rms_hi) = ratio_interval(values, se)
    assert hi < rms_lo and rms_lo < 1.0 < rms_hi


def test_active_line_predicts_a_hinge_for_the_draws_scale():
    forces = np.r_[np.zeros(95), np.ones(5)]
    for scale in (1.0, 2.0):
        line = active_line(forces, np.full(100, 0.08), scale)
        predicted = norm.sf(norm.isf(0.05) / np.sqrt(1.0 + scale ** 2))
        assert f"above zero in 0.05 of the trials, in 0.08 of their draws (a hinge: {predicted:.2f})" in line
    assert active_line(forces, np.full(100, np.nan)) == "; above zero in 0.05 of the trials"
