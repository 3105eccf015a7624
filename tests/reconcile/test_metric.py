"""The upright's error in the reconciliation's metric (solve.reconcile_metric)."""

from types import SimpleNamespace

import numpy as np
import pytest

import solve.reconcile as reconcile_module
from geometry.rotations import rotvec_to_matrix
from solve.consistent import ConsistencyProblem
from solve.reconcile import ReconcileOptions, moved_poses, reconcile
from solve.reconcile_metric import effective_metric, upright_transfer, whitening
from solve.reconcile_sampling import SampledSpread, measurement_draws
from tests.reconcile.conftest import isotropic, truth_poses


def transported(upright, final, xi):
    """Upright poses moved by the world-tangent error xi (B, 6), and the final poses moved with them
    (F' = F U^-1 E U: each body keeps its motion relative to its upright pose)."""
    (_, r_u), (p_f, r_f) = upright, final
    moved = moved_poses(upright, xi)
    relative = r_f @ np.swapaxes(r_u, 1, 2)
    return moved, (p_f + np.einsum("bij,bj->bi", relative, xi[:, :3]), relative @ moved[1])


def small_errors(model, scale_mm: float, seed: int = 1) -> np.ndarray:
    """(B, 6) pose errors: scale_mm on the translations, scale_mm / 100 rad on the rotations, zero on the
    ground bodies."""
    xi = np.random.default_rng(seed).normal(0.0, scale_mm, (len(model.body_names), 6))
    xi[:, 3:] *= 0.01
    movable = set(model.lp.layout.movable)
    xi[[b not in movable for b in range(len(model.body_names))]] = 0.0
    return xi


def test_transfer_is_the_landmarks_motion_with_the_upright(model, subject):
    upright, final = truth_poses(subject, "consistent_small", 0), truth_poses(subject, "consistent_small", 1)
    xi = small_errors(model, 1e-4)
    _, moved = transported(upright, final, xi)
    before = model.geometry(*final).landmark_position
    after = model.geometry(*moved).landmark_position
    transfer = upright_transfer(upright[1], final[1], model.landmark_body, model.local)
    predicted = np.einsum("lij,lj->li", transfer, xi[model.landmark_body])
    assert np.abs(after - before - predicted).max() < 1e-3 * np.abs(predicted).max()


def test_the_equilibrium_follows_the_upright(model, subject):
    """The basis of the metric: the final posture moved with an upright error nearly balances as the
    truth did (the discs and bars see each body's motion relative to its upright pose), while the
    upright error alone breaks the equilibrium; 2.5-4.2 % of it remains over these errors (the muscles'
    lines and the upright reactions see the absolute posture). Moving the final poses by the same world
    motion instead (F' = E F, right only for R_F = R_U) leaves more."""
    upright, final = truth_poses(subject, "consistent_small", 0), truth_poses(subject, "consistent_small", 1)
    problem = ConsistencyProblem(model, 1, upright)
    forces = model.run(*problem.path(*final), tables=False).deformed.strand_force_N
    base = problem.missing(*final, forces)
    left, world = [], []
    for seed in (1, 2, 3):
        xi = small_errors(model, 1e-3, seed)
        new_upright, moved = transported(upright, final, xi)
        shifted = ConsistencyProblem(model, 1, new_upright)
        alone = np.abs(shifted.missing(*final, forces) - base).max()
        same_world = (final[0] + xi[:, :3], rotvec_to_matrix(xi[:, 3:]) @ final[1])
        left.append(np.abs(shifted.missing(*moved, forces) - base).max() / alone)
        world.append(np.abs(shifted.missing(*same_world, forces) - base).max() / alone)
        assert alone > 1.0
    assert max(left) < 0.05 and np.mean(left) < 0.8 * np.mean(world), (left, world)


def test_effective_metric_inverts_the_covariance_with_the_upright_share():
    rng = np.random.default_rng(3)
    n, bodies = 7, 3
    body = np.array([0, 0, 1, 2, 2, 2, 1])
    own = isotropic(n, 0.1) + np.einsum("ni,nj->nij", *(2 * [rng.normal(0, 0.05, (n, 3))]))
    transfer = rng.normal(0, 1, (n, 3, 6))
    roots = rng.normal(0, 0.03, (bodies, 6, 6))
    pose = roots @ np.swapaxes(roots, 1, 2)
    weight, marginal = effective_metric(own, body, transfer, pose)
    full = np.zeros((3 * n, 3 * n))
    for i in range(n):
        for j in range(n):
            block = transfer[i] @ pose[body[i]] @ transfer[j].T if body[i] == body[j] else np.zeros((3, 3))
            full[3 * i:3 * i + 3, 3 * j:3 * j + 3] = block + (own[i] if i == j else 0.0)
    assert np.allclose(weight.toarray() @ full, np.eye(3 * n), atol=1e-9)
    assert np.allclose(marginal, [full[3 * i:3 * i + 3, 3 * i:3 * i + 3] for i in range(n)])
    plain, same = effective_metric(own, body)                       # an exact upright: S alone
    assert np.allclose(plain.toarray(), whitening(own).toarray()) and np.array_equal(same, own)


@pytest.mark.parametrize("bad, words", [(np.zeros((3, 6, 6)), "expected (20, 6, 6), found (3, 6, 6)"),
                                        (np.full((20, 6, 6), np.nan), "finite"),
                                        (np.triu(np.ones((20, 6, 6))), "symmetric 6x6 blocks, found body 0"),
                                        (np.tile(-np.eye(6), (20, 1, 1)), "positive semi-definite")])
def test_upright_covariance_is_checked(model, subject, bad, words):
    upright, final = truth_poses(subject, "consistent_small", 0), truth_poses(subject, "consistent_small", 1)
    exact = model.geometry(*final).landmark_position
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)")):
        reconcile(model, upright, final, exact, isotropic(len(exact), 0.1), upright_covariance=bad)


def test_upright_share_changes_the_metric_and_the_draws(model, subject, monkeypatch):
    """The truth's exact final landmarks from a perturbed upright: with its covariance in the metric the
    chi-square is smaller; the SE draws keep the landmarks' own draws and start each reconciliation from
    the upright moved by a draw from its covariance (same seed)."""
    upright, final = truth_poses(subject, "consistent_small", 0), truth_poses(subject, "consistent_small", 1)
    exact = model.geometry(*final).landmark_position
    cov = isotropic(len(exact), 0.1 ** 2)
    xi = small_errors(model, 0.03)
    pose_cov = np.where(np.abs(xi[:, :, None]) > 0, np.eye(6) * np.r_[np.full(3, 0.03 ** 2), np.full(3, 3e-4 ** 2)],
                        0.0)
    new_upright, _ = transported(upright, final, xi)
    seen, uprights = [], []
    real_reconcile = reconcile_module.reconcile

    def inner(model, upright, start, landmarks, covariance, options, progress=None, **keywords):
        if options.se_samples == 0:                                      # a draw: record its upright only
            uprights.append(upright)
            assert keywords.get("upright_covariance") is (pose_cov if len(uprights) == 2 else None)
            return SimpleNamespace(statistics=None)
        return real_reconcile(model, upright, start, landmarks, covariance, options, progress, **keywords)

    def spy(group_forces_of, measured, draws, n_groups, progress=None):
        seen.append(draws)
        group_forces_of(measured + draws[1], 1)
        return SampledSpread(np.ones(n_groups), np.zeros(n_groups), np.zeros((2, n_groups)), len(draws), len(draws))

    monkeypatch.setattr(reconcile_module, "sampled_spread", spy)
    monkeypatch.setattr(reconcile_module, "reconcile", inner)
    options = ReconcileOptions(se_samples=2, se_seed=5, se_draw_scale=2.0)
    held = real_reconcile(model, new_upright, final, exact, cov, options)
    shared = real_reconcile(model, new_upright, final, exact, cov, options, upright_covariance=pose_cov)
    assert held.converged and shared.converged
    assert shared.statistics.chi2 < 0.5 * held.statistics.chi2
    final_rotations = ConsistencyProblem(model, 1, new_upright).path(*final)[1][-1]     # the head rides
    transfer = upright_transfer(new_upright[1], final_rotations, model.landmark_body, model.local)[shared.landmarks]
    share = transfer @ pose_cov[model.landmark_body[shared.landmarks]] @ np.swapaxes(transfer, 1, 2)
    assert np.allclose(shared.covariance, cov[shared.landmarks] + share)       # S_eff's blocks, reported
    assert np.array_equal(held.covariance, cov[held.landmarks])
    assert np.all(shared.statistics.adjustment_sd_mm ** 2 <= np.diagonal(shared.covariance, axis1=1, axis2=2) + 1e-15)
    assert np.any(shared.statistics.adjustment_sd_mm ** 2 > np.diagonal(cov[shared.landmarks], axis1=1, axis2=2))
    rng = np.random.default_rng(5)
    scale = options.se_draw_scale                                         # every draw, x 2 here
    assert np.allclose(seen[1], scale * measurement_draws(cov, 2, rng), rtol=0, atol=1e-15)   # the landmarks' first
    xi_drawn = scale * measurement_draws(pose_cov, 2, rng)[1]
    assert len(uprights) == 2 and np.array_equal(seen[0], seen[1])        # one draw recorded per run
    assert np.array_equal(uprights[0][0], new_upright[0])                 # held: the upright as given
    assert np.allclose(uprights[-1][0], new_upright[0] + xi_drawn[:, :3], rtol=0, atol=1e-12)
    assert np.allclose(uprights[-1][1], rotvec_to_matrix(xi_drawn[:, 3:]) @ new_upright[1], rtol=0, atol=1e-12)
    assert np.abs(xi_drawn).max() > 0
