"""Tension-only bars at their kink: alternation found, bars pinned at zero force, the iteration ends."""

import numpy as np
import pytest

from solve.consistent import ConsistencyProblem
from solve.reconcile import ReconcileOptions, _Fit, _iterate, reconcile
from solve.reconcile_bars import alternating_bars, nearest_kink, pin
from tests.reconcile.conftest import isotropic, truth_poses


def test_alternating_bars_are_those_that_change_within_the_cycle():
    a = np.array([[[True, False, True, True]]])
    b = np.array([[[True, True, False, True]]])
    c = np.array([[[False, True, False, True]]])
    assert alternating_bars([a], b) is None                       # no repeat yet
    assert np.array_equal(alternating_bars([a, b], a), [[[False, True, True, False]]])
    assert np.array_equal(alternating_bars([c, a, b], a), [[[False, True, True, False]]])  # cycle from a on


def test_the_bar_pinned_is_the_alternating_one_nearest_its_kink(model, subject):
    problem = ConsistencyProblem(model, 1, truth_poses(subject, "consistent_small", 0))
    final = truth_poses(subject, "consistent_small", 1)
    force = np.abs(problem.equations(*final, np.ones_like(problem.equations(*final).structural.bar_active))
                   .structural.bar_force)
    order = np.argsort(force, axis=None)
    small, large = np.unravel_index(order[5], force.shape), np.unravel_index(order[-5], force.shape)
    alternating = np.zeros_like(force, dtype=bool)
    alternating[small] = alternating[large] = True
    chosen = nearest_kink(problem, *final, alternating)
    assert chosen.sum() == 1 and chosen[small] and force[large] > force[small]


def test_pinned_columns_are_the_unknowns_of_the_bars_level(model, subject):
    problem = ConsistencyProblem(model, 1, truth_poses(subject, "consistent_small", 0))
    bars = problem.equations(*truth_poses(subject, "consistent_small", 1)).structural.bar_active
    mask = np.zeros_like(bars)
    mask[0, 5, 0] = True
    pins = pin(problem, mask)
    structure = model.structure
    bodies = model.chain_index[[structure.superior[5], structure.inferior[5]]]
    expected = [6 * k + j for k, body in enumerate(problem.free) if body in bodies for j in range(6)]
    assert sorted(pins.columns.tolist()) == expected and len(expected) in (6, 12)


def test_a_pinned_bar_ends_at_zero_force_with_the_equilibrium_holding(model, subject):
    upright = truth_poses(subject, "consistent_small", 0)
    final = truth_poses(subject, "consistent_small", 1)
    problem = ConsistencyProblem(model, 1, upright)
    landmarks = model.geometry(*final).landmark_position
    fit = _Fit(problem, landmarks, isotropic(len(landmarks), 0.1), ReconcileOptions())
    eq = problem.equations(*final)
    carrying = np.argwhere(eq.structural.bar_active & (np.abs(eq.structural.bar_force) > 1.0))
    mask = np.zeros_like(eq.structural.bar_active)
    mask[tuple(carrying[0])] = True                                # a bar of the truth that carries > 1 N
    chain = model.run(*problem.path(*final), tables=False)
    forces, scale = chain.deformed.strand_force_N, chain.largest_load_N
    history = []
    positions, rotations, forces, status, _ = _iterate(fit, *final, forces, scale, history,
                                                       eq.structural.bar_active, 200, pin(problem, mask))
    assert status == "converged"
    after = problem.equations(positions, rotations, eq.structural.bar_active)
    assert abs(after.structural.bar_force[mask][0]) < 1e-6 * scale        # at zero force now
    assert np.abs(problem.missing(positions, rotations, forces, eq.structural.bar_active)).max() < 1e-6 * scale
    assert fit.chi2(positions, rotations) > 1e-6                         # the posture had to move for it


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_film_accuracy_noise_converges_with_the_rule_holding(model, subject, seed):
    """0.1 mm noise: the iteration ends converged (round-off and alternating bars no longer stall
    it), in a few SQP steps (whole active-set changes per step and the second-order correction; the
    one-bound-at-a-time iteration this replaced took 36-53 on these seeds), and the equilibrium with
    the tension-only rule applied at the result holds to 1e-6."""
    upright = truth_poses(subject, "consistent_small", 0)
    final = truth_poses(subject, "consistent_small", 1)
    landmarks = model.geometry(*final).landmark_position
    noisy = landmarks + np.random.default_rng(seed).normal(0.0, 0.1, landmarks.shape)
    out = reconcile(model, upright, final, noisy, isotropic(len(landmarks), 0.1))
    assert out.status == "converged", out.message
    assert len(out.history) <= 25
    assert out.residual < 1e-6
    assert out.result.largest_slack <= 1e-6 * out.result.largest_load_N
    assert 0.001 < out.statistics.p_value                                 # clean data pass the global test


def test_first_steps_with_the_rule_save_a_round_and_reach_the_same_posture(model, subject, monkeypatch):
    """The first steps, each with the bars of the tension-only rule at its start (_first_steps), end at
    the posture the rounds alone reach (chi-square to 1e-6, group forces to 1e-3 N), in fewer steps
    (a round converged with the bars of the noisy measured posture has to be repeated)."""
    import solve.reconcile as module
    upright = truth_poses(subject, "consistent_small", 0)
    final = truth_poses(subject, "consistent_small", 1)
    landmarks = model.geometry(*final).landmark_position
    steps, default = {}, module.RULE_STEPS
    for rule_steps in (default, 0):
        monkeypatch.setattr(module, "RULE_STEPS", rule_steps)
        outs = [reconcile(model, upright, final, landmarks + np.random.default_rng(seed).normal(0.0, 0.1,
                          landmarks.shape), isotropic(len(landmarks), 0.1)) for seed in (1, 2)]
        assert all(out.converged for out in outs)
        steps[rule_steps] = (sum(len(out.history) for out in outs), outs)
    (few, ours), (many, rounds_only) = steps[default], steps[0]
    assert default == 2 and few <= many // 2 + 2, (few, many)      # 6 against 12 on these seeds
    for a, b in zip(ours, rounds_only):
        assert abs(a.statistics.chi2 - b.statistics.chi2) < 1e-6 * b.statistics.chi2
        assert np.abs(a.statistics.group_force_N - b.statistics.group_force_N).max() < 1e-3


def test_a_rejected_first_step_is_tried_again_with_more_damping_not_repeated(model, subject, monkeypatch):
    """1 mm noise, seed 1: the first trial step is rejected; the next one is 10 times as damped (the first
    steps carry their damping), and the whole reconciliation takes no more steps than the rounds alone."""
    import solve.reconcile as module
    upright = truth_poses(subject, "consistent_small", 0)
    final = truth_poses(subject, "consistent_small", 1)
    landmarks = model.geometry(*final).landmark_position
    noisy = landmarks + np.random.default_rng(1).normal(0.0, 1.0, landmarks.shape)
    out = reconcile(model, upright, final, noisy, isotropic(len(landmarks), 1.0))
    assert out.converged and not out.history[0].accepted
    assert out.history[1].damping == pytest.approx(10.0 * out.history[0].damping)
    monkeypatch.setattr(module, "RULE_STEPS", 0)
    rounds_only = reconcile(model, upright, final, noisy, isotropic(len(landmarks), 1.0))
    assert len(out.history) <= len(rounds_only.history)
    assert abs(out.statistics.chi2 - rounds_only.statistics.chi2) < 1e-6 * rounds_only.statistics.chi2


@pytest.mark.parametrize("budget", [1, 2, 3])
def test_the_first_steps_keep_to_the_step_budget(model, subject, budget):
    """0.1 mm noise, seed 1, needs 3 steps: with a budget of 1 to 3 no more are taken, and the
    reconciliation ends on the budget."""
    upright = truth_poses(subject, "consistent_small", 0)
    final = truth_poses(subject, "consistent_small", 1)
    landmarks = model.geometry(*final).landmark_position
    noisy = landmarks + np.random.default_rng(1).normal(0.0, 0.1, landmarks.shape)
    options = ReconcileOptions(max_iterations=budget)
    out = reconcile(model, upright, final, noisy, isotropic(len(landmarks), 0.1), options)
    assert len(out.history) == budget
    assert out.status == "max_iterations" and out.message == f"{budget} steps in all"
