"""Abbeel & Ng's stopping rules: the relative default is scale-free, SPEC 2's absolute rule
is in the units of mu (issue 20)."""

import gymnasium as gym
import numpy as np
import pytest

from lstdmu.errors import DataError
from lstdmu.features import Tabular
from lstdmu.irl import (
    ApprenticeshipLearner,
    ExactEstimator,
    ValueIterationSolver,
    run_apprenticeship,
    run_apprenticeship_batch,
)
from lstdmu.irl.abbeel_ng import stop_threshold
from lstdmu.policies import ConstantPolicy, TabularPolicy
from lstdmu.td import exact

# a scale of mu: the features' scale c over 1 - gamma (mu's size grows as 1 / (1 - gamma))
SCALES = [c / (1 - g) for c in (1e-2, 1.0, 1e2) for g in (0.5, 0.9, 0.99)]


def _loop(scale: float, stop: str, eps: float):
    """The projection loop on a model whose policies' mu are ``scale`` times fixed points:
    the greedy policy for theta is the point of largest theta . v (a scale-free choice)."""
    angles = np.linspace(0, 2 * np.pi, 17)[:-1]
    points = np.stack([np.cos(angles), np.sin(angles) + 0.3 * np.cos(3 * angles)], axis=1)
    mu_e = scale * np.array([0.31, 0.17])
    chosen = []

    def estimate(policy):
        return scale * points[0 if isinstance(policy, ConstantPolicy) else policy]

    def solve(reward):
        chosen.append(int(np.argmax(points @ reward.theta)))
        return chosen[-1]

    res = run_apprenticeship(mu_e, estimate, solve, Tabular(2), eps=eps, max_iter=40, stop=stop)
    return res, chosen


def test_relative_stop_takes_the_same_iterations_at_every_scale():
    runs = [_loop(s, "relative", 0.05) for s in SCALES]
    n_iter = {len(res.records) for res, _ in runs}
    assert len(n_iter) == 1
    (n,) = n_iter
    assert 2 < n < 41  # stopped by the rule, after a few iterations
    assert all(chosen == runs[0][1] for _, chosen in runs)
    for (res, _), s in zip(runs, SCALES, strict=True):
        assert res.converged and res.final_t <= 0.05 * np.linalg.norm(res.mu_expert)
        assert res.threshold == pytest.approx(0.05 * np.linalg.norm(res.mu_expert))
        assert res.final_t / s == pytest.approx(runs[0][0].final_t / SCALES[0], rel=1e-6)


def test_absolute_stop_depends_on_the_scale():
    """SPEC 2's rule (what the experiments pass): the same eps stops at once on small mu
    (before any policy) and later on large ones."""
    n_iter = [len(_loop(s, "absolute", 0.05)[0].records) for s in SCALES]
    assert n_iter[0] == 1 < n_iter[-1]


def test_absolute_stop_is_t_below_eps():
    res, _ = _loop(1.0, "absolute", 0.05)
    assert res.threshold == 0.05
    ts = [r.t for r in res.records[1:]]
    assert all(t > 0.05 for t in ts)  # every policy was made because t was above eps
    assert res.converged == (res.final_t <= 0.05)


def test_stop_threshold_and_bad_rule():
    mu = np.array([3.0, 4.0])
    assert stop_threshold("relative", 0.1, mu) == pytest.approx(0.5)
    assert stop_threshold("absolute", 0.1, mu) == 0.1
    with pytest.raises(DataError, match="stop: expected one of"):
        run_apprenticeship(mu, lambda p: mu, lambda r: 0, Tabular(2), stop="percent")
    with pytest.raises(DataError, match="eps: expected >= 0"):
        run_apprenticeship_batch([mu], lambda ps: [mu] * len(ps), [lambda r: 0], Tabular(2), eps=-1)


@pytest.fixture(scope="module")
def grid():
    u = gym.make("lstdmu/GridWorld-v0").unwrapped
    p, term, r = u.transition_matrix(), u.terminal_states(), u.state_rewards()
    _, _, best = exact.value_iteration(p, r, 0.9, term)
    return p, term, u.start_distribution(), TabularPolicy(best, n_actions=4)


@pytest.mark.parametrize("gamma", [0.5, 0.9])
def test_relative_stop_on_the_grid_is_the_same_at_every_feature_scale(grid, gamma):
    """Exact mu and exact solver on the grid, the features scaled by 1e-2, 1, 1e2: with the
    relative rule (eps 0.01: 12 iterations at gamma 0.5, 34 at 0.9) the same iterations and
    the same policies at every scale."""
    p, term, d0, expert = grid
    out = []
    for c in (1e-2, 1.0, 1e2):
        phi = c * np.eye(25)
        est = ExactEstimator(p, term, phi, gamma=gamma, start_distribution=d0)
        solver = ValueIterationSolver(p, term, phi, gamma=gamma)
        res = (
            ApprenticeshipLearner(est, solver, Tabular(25), eps=0.01, max_iter=40)
            .fit(None, expert_policy=expert)
            .result_
        )
        out.append(res)
    assert len({len(r.records) for r in out}) == 1
    assert 2 < len(out[0].records) < 41 and all(r.converged for r in out)
    for r in out[1:]:
        for a, b in zip(r.records[1:], out[0].records[1:], strict=True):
            states = np.arange(25)
            np.testing.assert_array_equal(a.policy(states), b.policy(states))
