"""Group-force SEs from perturbed-data reconciliations (solve/reconcile_sampling.py)."""

from dataclasses import replace

import numpy as np
import pytest

import solve.reconcile as reconcile_module
from solve.reconcile import ReconcileOptions, reconcile
from solve.reconcile_sampling import measurement_draws, sampled_spread
from tests.reconcile.conftest import isotropic, truth_poses


def test_draws_have_each_landmarks_own_covariance():
    cov = np.array([[[4.0, 1.2, 0.0], [1.2, 1.0, -0.3], [0.0, -0.3, 0.25]], np.eye(3) * 0.01])
    draws = measurement_draws(cov, 40000, np.random.default_rng(0))
    assert draws.shape == (40000, 2, 3)
    for k in range(2):
        sample = np.cov(draws[:, k, :].T)
        # each entry within 4 of its own SEs, sqrt((S_ii S_jj + S_ij^2) / n)
        d = np.diag(cov[k])
        se = np.sqrt((np.outer(d, d) + cov[k] ** 2) / len(draws))
        assert np.all(np.abs(sample - cov[k]) < 4 * se)
    assert abs(np.corrcoef(draws[:, 0, 0], draws[:, 1, 0])[0, 1]) < 0.03      # landmarks independent


def test_unmeasured_and_singular_covariances_give_finite_draws():
    cov = np.stack([np.full((3, 3), np.nan), np.diag([1.0, 0.0, 0.0]), np.diag([1.0, -1e-18, 2.0])])
    draws = measurement_draws(cov, 100, np.random.default_rng(1))
    assert np.isfinite(draws).all()
    assert np.all(draws[:, 0] == 0.0) and np.all(draws[:, 1, 1:] == 0.0)
    with pytest.raises(ValueError, match="covariance: expected"):
        measurement_draws(np.eye(3), 3, np.random.default_rng(0))
    with pytest.raises(ValueError, match="samples"):
        measurement_draws(cov, -1, np.random.default_rng(0))


def test_spread_counts_failed_draws_and_needs_two():
    measured = np.zeros((1, 3))
    draws = np.arange(12.0).reshape(4, 1, 3)
    calls = []

    def forces(y, k):
        calls.append(y.copy())
        assert k == len(calls) - 1                                            # the draw's index
        return None if y[0, 0] == 4.0 else np.array([y.sum(), 0.0])

    spread = sampled_spread(forces, measured + 1.0, draws, 2)
    assert spread.draws == 4 and spread.converged == 3 and spread.forces_N.shape == (3, 2)
    assert np.allclose(calls[1], 1.0 + draws[1])                             # measured + draw
    assert np.isclose(spread.se_N[0], np.std([6.0, 24.0, 33.0], ddof=1)) and spread.se_N[1] == 0.0   # draw 1 failed
    none = sampled_spread(lambda y, k: None, measured, draws, 2)
    assert none.converged == 0 and np.isnan(none.se_N).all() and none.se_N.shape == (2,)


def test_linear_projection_reproduces_the_linearised_posterior():
    """Without active bounds the perturbed-data spread is the posterior P S P' exactly."""
    rng = np.random.default_rng(2)
    basis = np.linalg.qr(rng.standard_normal((6, 2)))[0]
    projection = basis @ basis.T                                   # onto the feasible plane
    weights = np.array([1.0, -2.0, 0.5, 0.0, 3.0, 1.0])
    cov = isotropic(2, 0.3)
    spread = sampled_spread(lambda y, k: np.array([weights @ projection @ y.ravel()]), np.zeros((2, 3)),
                            measurement_draws(cov, 20000, rng), 1)
    exact = np.sqrt(weights @ projection @ (0.09 * np.eye(6)) @ projection.T @ weights)
    assert spread.se_N[0] == pytest.approx(exact, rel=0.02)         # 20000 draws: SE of an SD about 0.5 %


def test_sampled_se_matches_the_spread_of_a_projection_onto_a_cone():
    """The reconciled forces are a projection onto a cone (F >= 0): here the orthant, truth at its
    apex, group = sum. Draws around the *measured* data give a mean SE within 10 % of the estimator's
    Monte Carlo spread (1.03 measured); fixing the active set (the linearisation) gives 1.14 and
    draws around the *fitted* values 1.16. The draws' mean extrapolates the bias."""
    rng = np.random.default_rng(1)
    cov = isotropic(2, 1.0)
    data = rng.standard_normal((400, 2, 3))                        # 400 data sets around the truth 0
    estimate = np.maximum(data, 0.0).sum(axis=(1, 2))
    spreads = [sampled_spread(lambda y, k: np.array([np.maximum(y, 0.0).sum()]), y, measurement_draws(cov, 200, rng), 1)
               for y in data]
    mean_se = np.mean([spread.se_N[0] for spread in spreads])
    assert 0.9 < mean_se / estimate.std(ddof=1) < 1.1
    # the cone is scale-free, so the bias grows in proportion to sigma and the draws (variance 2 S)
    # extrapolate it: (mean of the draws - estimate) / (sqrt 2 - 1) ~ bias = E[estimate] - 0
    extrapolated = np.mean([s.forces_N.mean() - e for s, e in zip(spreads, estimate)]) / (np.sqrt(2) - 1)
    assert extrapolated == pytest.approx(estimate.mean(), rel=0.1)
    fixed_set = np.sqrt((data > 0).sum(axis=(1, 2))).mean()        # the linearised SE on each data set's face
    assert fixed_set / estimate.std(ddof=1) > 1.1
    around_fitted = np.mean([sampled_spread(lambda y, k: np.array([np.maximum(y, 0.0).sum()]), np.maximum(y, 0.0),
                                            measurement_draws(cov, 200, rng), 1).se_N[0] for y in data])
    assert around_fitted / estimate.std(ddof=1) > 1.1


def test_scaled_draws_calibrate_the_variance_of_a_force_active_in_a_thin_wedge():
    """A group force active only in a thin cone of postures about the truth (here a 30 degree wedge,
    active in about 8 % of data sets, as iliocostalis thoracis at small sigma). The draws about the
    measured data carry 1 + s^2 times the noise about the truth; for a cone the sampled variance
    (over s^2) then exceeds the spread's by (1 - rho) / s^2, rho in [0, 1], so the model SE (root
    mean square over the data sets) overstates by up to sqrt 2 at s = 1 and by at most
    sqrt(1 + 1/4) = 1.118 at s = 2 (``se_draw_scale``; docs/reconcile.md, Group-force SEs)."""
    rng = np.random.default_rng(4)
    half = np.radians(15.0)
    edges = np.array([[np.sin(half), np.cos(half)], [np.sin(half), -np.cos(half)]])

    def force(y, k=0):                               # y: (1, 3), the wedge in its first two components
        return np.array([max(0.0, (edges @ y[0, :2]).min())])

    cov = isotropic(1, 1.0)
    data = rng.standard_normal((1500, 1, 3))
    many = rng.standard_normal((200000, 2))                            # the spread itself, to 0.5 %
    spread = np.maximum(0.0, (many @ edges.T).min(axis=1)).std(ddof=1)
    model_se = {}
    for scale in (1.0, 2.0):
        variances = [sampled_spread(force, y, scale * measurement_draws(cov, 20, rng), 1).se_N[0] ** 2 / scale ** 2
                     for y in data]
        model_se[scale] = np.sqrt(np.mean(variances)) / spread
    assert np.mean([force(y)[0] > 0 for y in data]) < 0.12
    assert model_se[1.0] > 1.25                                         # unscaled: outside 25 %
    assert 0.95 < model_se[2.0] < 1.2                                   # 1.118 at most, up to the 1500 sets


@pytest.fixture(scope="module")
def noisy_small(model, subject):
    upright = truth_poses(subject, "consistent_small", 0)
    final = truth_poses(subject, "consistent_small", 1)
    landmarks = model.geometry(*final).landmark_position
    noisy = landmarks + np.random.default_rng(5).normal(0.0, 0.05, landmarks.shape)
    return upright, final, noisy, isotropic(len(landmarks), 0.05)


def test_reconcile_samples_around_the_measured_landmarks_from_the_reconciled_posture(model, noisy_small,
                                                                                      monkeypatch):
    upright, final, noisy, cov = noisy_small
    seen, starts, drawn = {}, [], []
    real_spread, real_reconcile = reconcile_module.sampled_spread, reconcile_module.reconcile

    def spy(group_forces_of, measured, draws, n_groups, progress=None):
        seen.update(measured=measured.copy(), draws=draws.shape, drawn=draws.copy())
        return real_spread(group_forces_of, measured, draws, n_groups, progress)

    def inner(model, upright, start, landmarks, covariance, options, progress=None, **keywords):
        out = real_reconcile(model, upright, start, landmarks, covariance, options, progress, **keywords)
        if options.se_samples == 0:                                   # a draw
            starts.append(start[0].copy())
            drawn.append(out.statistics.group_force_N)
        return out

    monkeypatch.setattr(reconcile_module, "sampled_spread", spy)
    monkeypatch.setattr(reconcile_module, "reconcile", inner)
    ticks = []
    scale = 2.0                                                         # the draws' multiple of the noise
    out = reconcile(model, upright, final, noisy, cov, ReconcileOptions(se_samples=3, se_seed=7, se_draw_scale=scale),
                    progress=lambda done, total: ticks.append((done, total)))
    st = out.statistics
    assert ticks == [(1, 3), (2, 3), (3, 3)]
    assert out.converged and np.array_equal(seen["measured"], noisy) and seen["draws"] == (3,) + noisy.shape
    assert st.se_draws == 3 and st.se_converged == 3 and "3 of 3" in st.se_method
    carrying = st.group_force_N > 10.0                                  # multifidus, semispinalis, longissimus
    assert carrying.sum() >= 2 and np.all(st.group_se_sampled_N[carrying] > 0)
    assert np.array_equal(st.group_se_best_N, st.group_se_sampled_N)
    assert all(np.array_equal(p, out.positions[-1]) for p in starts)          # from the reconciled posture
    assert np.allclose(st.group_sampled_mean_N, np.mean(drawn, axis=0))
    assert st.se_draw_scale == scale and "draws 2 times the measurements' SD" in st.se_method
    assert np.allclose(seen["drawn"], scale * measurement_draws(cov, 3, np.random.default_rng(7)))
    assert np.allclose(st.group_se_sampled_N, np.std(drawn, axis=0, ddof=1) / scale)
    assert np.array_equal(st.group_sampled_active, np.mean(np.array(drawn) > 1e-7, axis=0))
    assert np.all(st.group_sampled_active[carrying] == 1.0)
    assert np.allclose(st.group_bias_estimate_N * (np.sqrt(1 + scale ** 2) - 1),
                       st.group_sampled_mean_N - st.group_force_N)
    again = reconcile(model, upright, final, noisy, cov, ReconcileOptions(se_samples=3, se_seed=7, se_draw_scale=scale))
    assert np.allclose(again.statistics.group_se_sampled_N, st.group_se_sampled_N, rtol=1e-6, atol=1e-9)
    other = reconcile(model, upright, final, noisy, cov, ReconcileOptions(se_samples=3, se_seed=8, se_draw_scale=scale))
    assert not np.allclose(other.statistics.group_se_sampled_N[carrying], st.group_se_sampled_N[carrying])


def test_too_few_converged_draws_fall_back_to_the_linearised_ses(model, noisy_small, monkeypatch):
    upright, final, noisy, cov = noisy_small
    real_reconcile = reconcile_module.reconcile
    calls = []

    def failing(model, upright, start, landmarks, covariance, options, progress=None, **keywords):
        out = real_reconcile(model, upright, start, landmarks, covariance, options, progress, **keywords)
        if options.se_samples == 0:
            calls.append(1)
            if len(calls) > 1:                                         # only the first draw converges
                return replace(out, status="stalled", message="test", statistics=None)
        return out

    monkeypatch.setattr(reconcile_module, "reconcile", failing)
    st = reconcile(model, upright, final, noisy, cov, ReconcileOptions(se_samples=3)).statistics
    assert st.se_draws == 3 and st.se_converged == 1 and not st.sampled
    assert np.array_equal(st.group_se_best_N, st.group_se_N) and np.isnan(st.group_se_sampled_N).all()
    assert st.group_sampled_mean_N is None and st.group_bias_estimate_N is None
    assert st.group_sampled_active is None
    assert "linearised" in st.se_method and "only 1 of 3" in st.se_method


def test_without_samples_the_linearised_ses_are_reported(model, noisy_small):
    upright, final, noisy, cov = noisy_small
    st = reconcile(model, upright, final, noisy, cov).statistics
    assert st.group_se_sampled_N is None and st.se_draws == 0 and "linearised" in st.se_method
    assert st.group_sampled_mean_N is None and st.group_bias_estimate_N is None
    assert st.group_sampled_active is None
    assert np.array_equal(st.group_se_best_N, st.group_se_N)
    for bad in (-1, 1, 1.5):
        with pytest.raises(ValueError, match="se_samples"):
            ReconcileOptions(se_samples=bad)
    for bad in (0.0, 0.05, -1.0, 11.0, float("nan"), float("inf"), True):
        with pytest.raises(ValueError, match="se_draw_scale"):
            ReconcileOptions(se_draw_scale=bad)
