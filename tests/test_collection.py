"""Collection from Gymnasium vector environments: autoreset steps are not transitions."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AsyncVectorEnv, AutoresetMode, SyncVectorEnv

import lstdmu
from lstdmu import DataError, Transitions
from lstdmu.interaction.collection import collect_vector
from lstdmu.policies import ConstantPolicy, MixturePolicy, TabularPolicy, UniformPolicy
from tests.helpers import assert_same_transitions

MODES = [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, AutoresetMode.DISABLED]
CARTPOLE_LIMITS = np.array([2.4, np.inf, 0.2095, np.inf])  # termination thresholds (x, theta)


def cartpoles(k: int, mode: AutoresetMode = AutoresetMode.NEXT_STEP) -> SyncVectorEnv:
    return SyncVectorEnv([lambda: gym.make("CartPole-v1")] * k, autoreset_mode=mode)


def check_episodes(t: Transitions) -> None:
    """Each episode: starts from a reset state, is contiguous, ends once."""
    inner = ~t.episode_starts[1:]
    np.testing.assert_array_equal(t.next_observations[:-1][inner], t.observations[1:][inner])
    # CartPole resets to |s_i| <= 0.05; a recorded reset step would start from a fallen pole.
    assert np.all(np.abs(t.start_observations) <= 0.05)
    assert np.all(np.abs(t.observations) <= CARTPOLE_LIMITS)  # no terminal state is acted in
    ends = t.terminations | t.truncations
    assert not np.any(ends[:-1] & inner)  # nothing ends inside an episode


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.name)
def test_autoreset_steps_are_not_transitions(mode):
    t = lstdmu.collect(cartpoles(3, mode), "random", n_episodes=25, seed=0)
    assert t.n_episodes == 25 and int(t.terminations.sum()) == 25
    check_episodes(t)
    # Every terminated transition lands beyond a threshold: the true final observation,
    # also in SAME_STEP mode where it comes from infos["final_obs"].
    fallen = np.any(np.abs(t.next_observations[t.terminations]) > CARTPOLE_LIMITS, axis=1)
    assert fallen.all()


def test_all_autoreset_modes_record_the_same_transitions():
    # One sub-environment: the modes differ only in how the reset is reported.
    runs = [lstdmu.collect(cartpoles(1, m), "random", n_transitions=500, seed=3) for m in MODES]
    assert runs[0].n_episodes > 10
    for other in runs[1:]:
        assert_same_transitions(runs[0], other)


def test_one_sub_environment_matches_sequential_collect():
    a = lstdmu.collect(gym.make("CartPole-v1"), "random", n_transitions=400, seed=5)
    b = lstdmu.collect(cartpoles(1), "random", n_transitions=400, seed=5)
    assert_same_transitions(a, b)


def test_gridworld_truncation_and_counts():
    envs = SyncVectorEnv([lambda: gym.make("lstdmu/GridWorld-v0")] * 2)
    t = collect_vector(envs, "random", n_transitions=333, seed=1)
    assert len(t) == 333
    lengths = np.diff(np.append(np.flatnonzero(t.episode_starts), len(t)))
    assert lengths.max() <= 20
    ends = np.append(np.flatnonzero(t.episode_starts)[1:], len(t)) - 1
    truncated = t.truncations[ends]
    np.testing.assert_array_equal(truncated[:-1], (lengths[:-1] == 20) & ~t.terminations[ends[:-1]])
    assert np.all(t.start_observations == 0)
    assert not np.any(t.observations == 24)  # the goal is terminal: never acted in


def test_async_vector_env_matches_sync():
    async_envs = AsyncVectorEnv([lambda: gym.make("CartPole-v1")] * 2)
    try:
        a = lstdmu.collect(async_envs, "random", n_episodes=6, seed=2)
    finally:
        async_envs.close()
    assert_same_transitions(a, lstdmu.collect(cartpoles(2), "random", n_episodes=6, seed=2))


def test_policies_see_only_acting_sub_environments():
    shapes = []

    def lean(obs):
        shapes.append(obs.shape)
        return (obs[:, 2] > 0).astype(np.int64)  # push towards the lean

    t = lstdmu.collect(cartpoles(3), lean, n_episodes=5, seed=4)
    check_episodes(t)
    assert any(s[0] < 3 for s in shapes)  # after an episode end only the others act
    np.testing.assert_array_equal(t.actions, (t.observations[:, 2] > 0).astype(int))
    s = lstdmu.collect(cartpoles(2), UniformPolicy(2), n_transitions=50, seed=4)
    assert set(np.unique(s.actions)) <= {0, 1}


def test_same_seed_same_data_other_seed_other_data():
    a = lstdmu.collect(cartpoles(2), "random", n_transitions=200, seed=9)
    assert_same_transitions(a, lstdmu.collect(cartpoles(2), "random", n_transitions=200, seed=9))
    b = lstdmu.collect(cartpoles(2), "random", n_transitions=200, seed=10)
    assert not np.array_equal(a.observations, b.observations)


def test_refusals():
    with pytest.raises(DataError, match="exactly one of n_transitions and n_episodes"):
        collect_vector(cartpoles(2), n_transitions=5, n_episodes=5, seed=0)
    with pytest.raises(DataError, match="expected a positive count"):
        collect_vector(cartpoles(2), n_episodes=0, seed=0)
    with pytest.raises(DataError, match="expected a Discrete action space"):
        collect_vector(gym.make_vec("Pendulum-v1", num_envs=2), n_episodes=1, seed=0)
    with pytest.raises(DataError, match=r"expected actions in \[0, 2\)"):
        collect_vector(cartpoles(2), lambda o: np.full(len(o), 5), n_episodes=1, seed=0)
    with pytest.raises(DataError, match="expected a gymnasium VectorEnv"):
        collect_vector(gym.make("CartPole-v1"), n_episodes=1, seed=0)


def lean(obs):
    return (obs[:, 2] > 0).astype(np.int64)  # falls after a varying number of steps


def test_n_episodes_keeps_the_first_episodes_started_not_the_first_finished():
    seed, k, n = 2, 3, 7  # a seed where the first started and first finished differ
    # DISABLED: no reset steps, so an episode starts at the step its predecessor ended.
    t = lstdmu.collect(cartpoles(k, AutoresetMode.DISABLED), lean, n_episodes=n, seed=seed)
    assert t.n_episodes == n
    # Each sub-environment's own episode sequence, replayed alone (lean is deterministic).
    s0 = int(np.random.default_rng(seed).integers(2**31))
    sequences = []
    for i in range(k):
        env = gym.make("CartPole-v1")
        obs, _ = env.reset(seed=s0 + i)
        episodes = []
        for _ in range(n):
            steps = []
            while True:
                steps.append(obs)
                obs, _, term, trunc, _ = env.step(int(lean(obs[None])[0]))
                if term or trunc:
                    break
            episodes.append(np.array(steps))
            obs, _ = env.reset()
        sequences.append(episodes)
    starts = np.append(np.flatnonzero(t.episode_starts), len(t))
    recorded = [t.observations[a:b] for a, b in zip(starts[:-1], starts[1:], strict=True)]
    used = [0] * k
    for ep in recorded:  # episodes of one sub-environment come in its own order
        matches = [i for i in range(k) if np.array_equal(ep, sequences[i][used[i]])]
        assert matches, "an episode that its sub-environment did not produce next"
        used[matches[0]] += 1
    # They are the n episodes that started first (start step, then sub-environment index).
    begin = [(sum(len(e) for e in sequences[i][:j]), i) for i in range(k) for j in range(n)]
    finish = [(sum(len(e) for e in sequences[i][: j + 1]), i) for i in range(k) for j in range(n)]

    def counts(pairs):
        return [sum(1 for _, i in sorted(pairs)[:n] if i == env) for env in range(k)]

    assert counts(begin) != counts(finish)  # so the check below can fail
    assert used == counts(begin)
    assert len(set(np.diff(starts).tolist())) > 1  # episodes of different lengths: a real check


# --------------------------------------------- policies written for one observation
def lean_one(obs):
    """CartPole, as a Gymnasium user writes it: one observation in, one int out."""
    return int(obs[2] > 0)


@pytest.mark.parametrize("k", [1, 3])
def test_collect_with_a_one_observation_callable_on_cartpole(k):
    env = gym.make("CartPole-v1") if k == 1 else cartpoles(k)
    t = lstdmu.collect(env, lean_one, n_episodes=6, seed=11)
    assert t.n_episodes == 6
    np.testing.assert_array_equal(t.actions, (t.observations[:, 2] > 0).astype(int))
    # the same transitions as the batch version of the policy
    env = gym.make("CartPole-v1") if k == 1 else cartpoles(k)
    assert_same_transitions(t, lstdmu.collect(env, lean, n_episodes=6, seed=11))


def test_collect_with_a_one_observation_callable_on_the_gridworld(grid):
    table = grid.pi_star

    def expert(state):
        assert np.ndim(state) == 0  # called on one Gymnasium observation, after the probe
        return int(table[state])

    calls = []

    def counted(state):
        calls.append(np.shape(state))
        return expert(state)

    t = lstdmu.collect(GRID_ID, counted, n_episodes=20, seed=3)
    assert calls[0] == (1,) and set(calls[1:]) == {()}  # probed on the batch once
    assert len(calls) == len(t) + 1
    np.testing.assert_array_equal(t.actions, table[t.observations])
    assert_same_transitions(t, lstdmu.collect(GRID_ID, grid.expert, n_episodes=20, seed=3))


GRID_ID = "lstdmu/GridWorld-v0"


def float_action(obs):
    return 0.0


class Stubborn:
    def __call__(self, obs):
        return np.array([0, 1, 0])

    def __repr__(self):
        return "Stubborn()"


@pytest.mark.parametrize(
    ("policy", "message"),
    [
        (float_action, r"float_action: policy: expected .*returned float 0\.0"),
        (lambda s: "north", r"<lambda>: policy: expected .*returned str 'north'"),
        (lambda s: 9, r"<lambda>: policy: expected actions in \[0, 4\), got 9"),
        (Stubborn(), r"Stubborn\(\): policy: expected .*returned a int64 array of shape \(3,\)"),
        (lambda s: [0, 1][s + 5], r"on one observation it raised IndexError"),
    ],
)
@pytest.mark.parametrize("k", [1, 2])
def test_collect_wrong_policy_outputs_are_data_errors_naming_the_policy(policy, message, k):
    env = gym.make(GRID_ID) if k == 1 else SyncVectorEnv([lambda: gym.make(GRID_ID)] * k)
    with pytest.raises(DataError, match=message):
        lstdmu.collect(env, policy, n_episodes=2, seed=0)


def test_collect_refuses_a_policy_that_does_not_fit_before_any_step():
    steps = []

    class Watched(gym.Wrapper):
        def step(self, action):
            steps.append(action)
            return super().step(action)

    policy = TabularPolicy(np.zeros(25, dtype=np.int64), 4)
    with pytest.raises(DataError, match=r"TabularPolicy.*expected an environment with 4 actions"):
        lstdmu.collect(Watched(gym.make("CartPole-v1")), policy, n_episodes=1, seed=0)
    assert steps == []


@pytest.mark.parametrize("k", [1, 3])
def test_collect_draws_a_mixture_component_per_episode(k):
    mix = MixturePolicy([ConstantPolicy(0), ConstantPolicy(2)], [0.5, 0.5])
    env = gym.make(GRID_ID) if k == 1 else SyncVectorEnv([lambda: gym.make(GRID_ID)] * k)
    t = lstdmu.collect(env, mix, n_episodes=30, seed=5)
    starts = np.append(np.flatnonzero(t.episode_starts), len(t))
    firsts = []
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        assert len(set(t.actions[a:b].tolist())) == 1  # one component the whole episode
        firsts.append(int(t.actions[a]))
    assert set(firsts) == {0, 2}
