"""The registrations' common error in the reconciliation (solve.reconcile_metric, solve.reconcile)."""

from types import SimpleNamespace

import numpy as np
import pytest
import scipy.sparse as sp

import solve.reconcile as reconcile_module
from geometry.nodes import registration_point_jacobian
from solve.reconcile import ReconcileOptions, moved_poses, reconcile
from solve.reconcile_metric import LowRankMetric, SharedError, effective_metric, shared_landmark_error
from solve.reconcile_sampling import SampledSpread, measurement_draws
from tests.reconcile.conftest import isotropic, truth_poses


def _random_psd(rng, n: int, scale: float, rank: int | None = None) -> np.ndarray:
    root = rng.normal(0.0, scale, (n, rank or n))
    return root @ root.T


def _dense_covariance(own, body, transfer, pose, shared):
    """S + A Sigma_U A' + M C M' assembled densely (the reference)."""
    n = len(own)
    full = np.zeros((3 * n, 3 * n))
    for i in range(n):
        for j in range(n):
            block = transfer[i] @ pose[body[i]] @ transfer[j].T if body[i] == body[j] else np.zeros((3, 3))
            full[3 * i:3 * i + 3, 3 * j:3 * j + 3] = block + (own[i] if i == j else 0.0)
    m = shared.jacobian.reshape(3 * n, -1)
    return full + m @ shared.covariance @ m.T


def test_low_rank_metric_inverts_the_full_covariance():
    """The Woodbury metric against the dense inverse of S + A Sigma_U A' + M C M', applied to a vector, a
    dense and a sparse matrix, with a singular C (a registration that fixes some directions exactly)."""
    rng = np.random.default_rng(4)
    n, body = 6, np.array([0, 0, 1, 2, 2, 1])
    own = isotropic(n, 0.1) + np.einsum("ni,nj->nij", *(2 * [rng.normal(0, 0.05, (n, 3))]))
    transfer = rng.normal(0, 1, (n, 3, 6))
    pose = np.stack([_random_psd(rng, 6, 0.03) for _ in range(3)])
    shared = SharedError(rng.normal(0, 1, (n, 3, 12)), _random_psd(rng, 12, 0.05, rank=9))
    weight, marginal = effective_metric(own, body, transfer, pose, shared)
    full = _dense_covariance(own, body, transfer, pose, shared)
    assert isinstance(weight, LowRankMetric)
    inverse = np.linalg.inv(full)
    vector, matrix = rng.normal(size=3 * n), rng.normal(size=(3 * n, 4))
    sparse = sp.random(3 * n, 5, density=0.3, random_state=1, format="csr")
    assert np.allclose(weight @ vector, inverse @ vector, rtol=1e-9, atol=1e-9 * np.abs(inverse @ vector).max())
    assert np.allclose(weight @ matrix, inverse @ matrix, rtol=1e-9, atol=1e-9 * np.abs(inverse).max())
    assert np.allclose(weight @ sparse, inverse @ sparse.toarray(), rtol=1e-9, atol=1e-9 * np.abs(inverse).max())
    assert np.allclose(marginal, [full[3 * i:3 * i + 3, 3 * i:3 * i + 3] for i in range(n)])
    same, _ = effective_metric(own, body, transfer, pose, SharedError(np.zeros((n, 3, 0)), np.zeros((0, 0))))
    assert sp.issparse(same)                                      # no common parameters: the block metric


def test_shared_error_carries_the_upright_registration_to_the_final_landmarks():
    rng = np.random.default_rng(5)
    n, body = 4, np.array([1, 0, 1, 2])
    transfer = rng.normal(0, 1, (n, 3, 6))
    upright = SharedError(rng.normal(0, 1, (3, 6, 6)), _random_psd(rng, 6, 0.1))
    final = SharedError(rng.normal(0, 1, (n, 3, 6)), _random_psd(rng, 6, 0.2))
    both = shared_landmark_error(transfer, body, upright, final)
    assert both.jacobian.shape == (n, 3, 12) and both.covariance.shape == (12, 12)
    assert np.allclose(both.jacobian[:, :, :6], transfer @ upright.jacobian[body])
    assert np.array_equal(both.jacobian[:, :, 6:], final.jacobian)
    assert np.array_equal(both.covariance[:6, :6], upright.covariance) and not both.covariance[:6, 6:].any()
    assert shared_landmark_error(transfer, body, None, None) is None
    only = shared_landmark_error(None, body, None, final)
    assert np.array_equal(only.jacobian, final.jacobian)


@pytest.fixture(scope="module")
def small(model, subject):
    upright, final = truth_poses(subject, "consistent_small", 0), truth_poses(subject, "consistent_small", 1)
    return upright, final, model.geometry(*final).landmark_position


def _final_registration(points, sd_mm=0.05, sd_rad=1e-4):
    return SharedError(registration_point_jacobian(np.eye(3), points),
                       np.diag(np.r_[np.full(3, sd_mm ** 2), np.full(3, sd_rad ** 2)]))


@pytest.mark.parametrize("keyword, bad, words", [
    ("final_registration", lambda s, n_l, n_b: s._replace(jacobian=s.jacobian[:5]), "expected a jacobian"),
    ("final_registration", lambda s, n_l, n_b: s._replace(covariance=-s.covariance), "positive semi-definite"),
    ("final_registration", lambda s, n_l, n_b: s._replace(covariance=s.covariance[:5, :5]), r"expected \(1, 6, 6\)"),
    ("final_registration", lambda s, n_l, n_b: s._replace(jacobian=np.where(np.arange(n_l)[:, None, None] == 30,
                                                                            np.nan, s.jacobian)), "finite jacobian"),
    ("upright_registration", lambda s, n_l, n_b: SharedError(np.zeros((n_b, 3, 6)), s.covariance),
     "expected a jacobian"),
], ids=["rows", "not_psd", "covariance_shape", "nan_on_a_measured_landmark", "upright_rows"])
def test_registration_errors_are_checked(model, small, keyword, bad, words):
    upright, final, exact = small
    shared = bad(_final_registration(exact), len(exact), len(model.body_names))
    with pytest.raises(ValueError, match=f"{keyword}.*{words}"):
        reconcile(model, upright, final, exact, isotropic(len(exact), 0.1), **{keyword: shared})


def test_common_shift_of_the_final_readings_is_explained_by_its_registration(model, small):
    """The truth's final landmarks all moved by one registration error of 3 SD: counted per landmark the
    shift is a gross misfit; with the registration's common error in the metric it is not, and the
    chi-square is r' S_full^-1 r of the dense covariance. A
    registration error of a landmark that was not read (NaN in its jacobian) is ignored."""
    upright, final, exact = small
    registration = _final_registration(exact)
    delta = 3.0 * np.sqrt(np.diagonal(registration.covariance)) * np.array([1, -1, 1, 1, -1, 1])
    measured = exact + registration.jacobian @ delta
    measured[30] = np.nan
    jacobian = registration.jacobian.copy()
    jacobian[30] = np.nan
    cov = isotropic(len(exact), 0.02)
    options = ReconcileOptions()
    alone = reconcile(model, upright, final, measured, cov, options)
    shared = reconcile(model, upright, final, measured, cov, options,
                       final_registration=registration._replace(jacobian=jacobian))
    assert alone.converged and shared.converged
    assert alone.statistics.p_value < 1e-6 and shared.statistics.p_value > 0.05
    m = registration.jacobian[shared.landmarks].reshape(-1, 6)
    full = sp.block_diag(cov[shared.landmarks]).toarray() + m @ registration.covariance @ m.T
    residual = (measured[shared.landmarks] - shared.reconciled).reshape(-1)
    assert np.isclose(shared.statistics.chi2, residual @ np.linalg.solve(full, residual), rtol=1e-6)
    assert np.allclose(shared.covariance, [full[3 * i:3 * i + 3, 3 * i:3 * i + 3] for i in range(len(m) // 3)])


@pytest.mark.parametrize("own_upright", [True, False], ids=["own_and_common", "common_only"])
def test_draws_share_one_registration_error(model, small, monkeypatch, own_upright):
    """The SE draws: the landmarks' own draws, then the upright poses' own (if given), then one common
    draw per reconciliation of each registration (upright, final), in that order of the generator; the
    upright moves by its registration's draw also where its own covariance is not given."""
    upright, final, exact = small
    n_b = len(model.body_names)
    cov = isotropic(len(exact), 0.01)
    pose_cov = np.zeros((n_b, 6, 6))
    pose_cov[3:8] = np.eye(6) * np.r_[np.full(3, 1e-4), np.full(3, 1e-8)]
    upright_reg = SharedError(np.where(np.arange(n_b)[:, None, None] >= 3, -np.eye(6), 0.0),
                              np.eye(6) * np.r_[np.full(3, 4e-4), np.full(3, 4e-8)])
    final_reg = _final_registration(exact)
    seen, uprights, keywords_seen = [], [], []
    real_reconcile = reconcile_module.reconcile

    def inner(model, upright, start, landmarks, covariance, options, progress=None, **keywords):
        if options.se_samples == 0:
            uprights.append(upright)
            keywords_seen.append(keywords)
            return SimpleNamespace(statistics=None)
        return real_reconcile(model, upright, start, landmarks, covariance, options, progress, **keywords)

    def spy(group_forces_of, measured, draws, n_groups, progress=None):
        seen.append(draws.copy())
        group_forces_of(measured + draws[1], 1)
        return SampledSpread(np.ones(n_groups), np.zeros(n_groups), np.zeros((2, n_groups)), len(draws), len(draws))

    monkeypatch.setattr(reconcile_module, "sampled_spread", spy)
    monkeypatch.setattr(reconcile_module, "reconcile", inner)
    scale = 2.0                                                        # every draw, own and common, x 2
    options = ReconcileOptions(se_samples=2, se_seed=9, se_draw_scale=scale)
    out = real_reconcile(model, upright, final, exact, cov, options,
                         upright_covariance=pose_cov if own_upright else None, upright_registration=upright_reg,
                         final_registration=final_reg)
    assert out.converged
    rng = np.random.default_rng(9)
    own = measurement_draws(cov, 2, rng)
    xi = measurement_draws(pose_cov, 2, rng) if own_upright else np.zeros((2, n_b, 6))
    delta_u = measurement_draws(upright_reg.covariance[None], 2, rng)[:, 0]
    delta_f = measurement_draws(final_reg.covariance[None], 2, rng)[:, 0]
    expected = scale * (own + np.einsum("nkm,bm->bnk", final_reg.jacobian, delta_f))
    assert np.allclose(seen[0], expected, rtol=0, atol=1e-12) and np.abs(delta_f).max() > 0
    moved = scale * (xi[1] + np.einsum("nkm,m->nk", upright_reg.jacobian, delta_u[1]))
    want = moved_poses(upright, moved)
    assert np.allclose(uprights[0][0], want[0], rtol=0, atol=1e-12)
    assert np.allclose(uprights[0][1], want[1], rtol=0, atol=1e-12)
    assert keywords_seen[0]["upright_registration"] is not None and keywords_seen[0]["final_registration"] is not None
