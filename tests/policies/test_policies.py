"""Policies on one observation or a batch, the Actor that adapts any policy, check_fits."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from lstdmu import DataError
from lstdmu.features import RBF, Fourier, StateAction, Tabular, as_feature_map
from lstdmu.policies import (
    Actor,
    ConstantPolicy,
    GreedyBank,
    GreedyPolicy,
    MixturePolicy,
    TabularPolicy,
    UniformPolicy,
    check_fits,
    split_batch,
)

FLOATS = st.floats(-3.0, 3.0, width=64)


@st.composite
def observation_policies(draw):
    """A deterministic policy, its observation shape and a batch of observations."""
    kind = draw(st.sampled_from(["tabular", "greedy-tabular", "rbf", "fourier", "constant"]))
    n = draw(st.integers(1, 6))
    n_a = draw(st.integers(1, 5))
    if kind in ("tabular", "greedy-tabular"):
        n_s = draw(st.integers(1, 12))
        batch = draw(hnp.arrays(np.int64, n, elements=st.integers(0, n_s - 1)))
        if kind == "tabular":
            table = draw(hnp.arrays(np.int64, n_s, elements=st.integers(0, n_a - 1)))
            return TabularPolicy(table, n_a), batch
        psi = StateAction(Tabular(n_s), n_a)
    else:
        d = draw(st.integers(1, 3))
        batch = draw(hnp.arrays(np.float64, (n, d), elements=FLOATS))
        if kind == "constant":
            return ConstantPolicy(draw(st.integers(0, n_a - 1)), n_a, observation_shape=(d,)), batch
        if kind == "rbf":
            centers = draw(hnp.arrays(np.float64, (draw(st.integers(1, 4)), d), elements=FLOATS))
            base = RBF(centers, draw(st.floats(0.3, 2.0)))
        else:
            base = Fourier(-np.ones(d), np.ones(d), draw(st.integers(0, 2)))
        psi = StateAction(base, n_a)
    w = draw(hnp.arrays(np.float64, psi.n_features, elements=FLOATS))
    return GreedyPolicy(w, psi), batch


@settings(max_examples=150, deadline=None)
@given(observation_policies())
def test_one_observation_gives_the_action_of_the_one_row_batch(case):
    policy, batch = case
    out = policy(batch)
    assert out.shape == (len(batch),) and out.dtype == np.int64
    for row in batch:
        one = policy(row)
        assert type(one) is int
        assert one == policy(row[None])[0]
    if isinstance(policy, GreedyPolicy):
        q1 = policy.q_values(batch[0])
        assert q1.shape == (policy.n_actions,)
        np.testing.assert_array_equal(q1, policy.q_values(batch[:1])[0])
        # each row of a larger batch too, where no two actions are near a tie
        q = policy.q_values(batch)
        top = np.sort(q, axis=1)
        assume(q.shape[1] == 1 or np.all(top[:, -1] - top[:, -2] > 1e-6 * (1 + np.abs(top[:, -1]))))
        assert [policy(row) for row in batch] == out.tolist()
    else:
        assert [policy(row) for row in batch] == out.tolist()


@settings(max_examples=60, deadline=None)
@given(n_a=st.integers(1, 6), obs=st.integers(0, 9), seed=st.integers(0, 2**31))
def test_uniform_policy_one_observation_samples_the_one_row_batch(n_a, obs, seed):
    u = UniformPolicy(n_a, observation_shape=())
    one = u.sample(obs, np.random.default_rng(seed))
    assert type(one) is int and 0 <= one < n_a
    assert one == u.sample(np.array([obs]), np.random.default_rng(seed))[0]
    np.testing.assert_array_equal(u.probabilities(obs), np.full(n_a, 1 / n_a))
    assert u.probabilities(np.array([obs, obs])).shape == (2, n_a)


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_mixture_components_and_bank_act_on_one_observation(data):
    n_a, d = data.draw(st.integers(2, 4)), 2
    psi = StateAction(RBF(np.array([[0.0, 0.0], [1.0, -1.0]]), 1.0), n_a)
    ws = data.draw(st.lists(hnp.arrays(np.float64, psi.n_features, elements=FLOATS), min_size=1,
                            max_size=3))  # fmt: skip
    greedy = [GreedyPolicy(w, psi) for w in ws]
    obs = data.draw(hnp.arrays(np.float64, d, elements=FLOATS))
    mix = MixturePolicy([*greedy, ConstantPolicy(1, observation_shape=(d,))],
                        np.full(len(greedy) + 1, 1 / (len(greedy) + 1)))  # fmt: skip
    assert mix.observation_shape == (d,)
    for c in mix.components:
        assert type(c(obs)) is int and c(obs) == c(obs[None])[0]
    bank = GreedyBank(greedy)
    for g in range(len(greedy)):
        one = bank.act_grouped(obs, g)
        assert type(one) is int
        assert one == bank.act_grouped(obs[None], np.array([g]))[0] == greedy[g](obs)


# ------------------------------------------------------------------ the shape rule
@pytest.mark.parametrize(
    ("shape", "obs_shape", "single", "batch_shape"),
    [
        ((), (), True, (1,)),  # Discrete: an int
        ((), (5,), False, (5,)),
        ((), (5, 1), False, (5,)),  # the (n, 1) form Tabular accepts
        ((2,), (2,), True, (1, 2)),  # Box (2,)
        ((2,), (7, 2), False, (7, 2)),
        ((1,), (1,), True, (1, 1)),  # 1-d Box: (1,) is one observation
        ((1,), (1, 1), False, (1, 1)),
        ((1,), (6,), False, (6, 1)),  # and (n,) a batch
        ((3, 2), (3, 2), True, (1, 3, 2)),
        ((3, 2), (4, 3, 2), False, (4, 3, 2)),
        (None, (), True, (1,)),  # unknown: 0-d is one observation
        (None, (4,), False, (4,)),
        (None, (4, 3), False, (4, 3)),
    ],
)
def test_split_batch_rule(shape, obs_shape, single, batch_shape):
    x, one = split_batch(np.zeros(obs_shape), shape)
    assert one is single and x.shape == batch_shape


@pytest.mark.parametrize(("shape", "obs_shape"), [((), (3, 2)), ((2,), (3,)), ((2,), (3, 4)),
                                                  ((2,), ()), ((1,), (2, 2))])  # fmt: skip
def test_split_batch_refuses_other_shapes(shape, obs_shape):
    with pytest.raises(DataError, match=r"expected one observation of shape .* or a batch"):
        split_batch(np.zeros(obs_shape), shape, "P")


def test_gymnasium_observations_as_given():
    env = gym.make("CartPole-v1")
    obs, _ = env.reset(seed=0)
    psi = StateAction(RBF(np.zeros((1, 4))), 2)
    p = GreedyPolicy(np.array([0.0, 0.0, 1.0, 2.0]), psi)
    assert p(obs) == 1 and p(np.stack([obs, obs])).tolist() == [1, 1]
    grid = gym.make("lstdmu/GridWorld-v0")
    s, _ = grid.reset(seed=0)  # np.int64
    t = TabularPolicy(np.arange(25) % 4, 4)
    assert t(s) == 0 and t(int(s)) == 0 and t(np.int64(7)) == 3
    # a callable feature map cannot tell its observation shape unless told
    fmap = as_feature_map(lambda o: o[:, :2])
    fmap(np.zeros((1, 4)))  # a callable's feature count is known once it has run
    user = GreedyPolicy(np.arange(4.0), StateAction(fmap, 2), observation_shape=(4,))
    assert user.observation_shape == (4,) and user(obs) == int(user(obs[None])[0])


# ------------------------------------------------------------------ Actor
def lean(obs):
    """CartPole, written for one observation."""
    return int(obs[2] > 0)


def lean_batch(obs):
    return (obs[:, 2] > 0).astype(np.int64)


class Named:
    def __call__(self, obs):
        return 0.5

    def __repr__(self):
        return "Named()"


def test_actor_probes_a_plain_callable_once():
    obs = np.random.default_rng(0).normal(size=(5, 4))
    calls = []

    def single(o):
        calls.append(np.shape(o))
        return int(o[2] > 0)

    a = Actor(single, 2)
    np.testing.assert_array_equal(a(obs), lean_batch(obs))
    assert a.kind == "single"
    # the batch call (raised: o[2] is a row of a (5, 4) array), then one per row
    assert calls == [(5, 4)] + [(4,)] * 5
    b = Actor(lean_batch, 2)
    np.testing.assert_array_equal(b(obs), lean_batch(obs))
    assert b.kind == "batch"
    grid = Actor(lambda s: 2 if s % 5 < 4 else 0, 4)  # a truthy 1-element array on a batch
    np.testing.assert_array_equal(grid(np.array([3])), [2])
    np.testing.assert_array_equal(grid(np.array([4, 1])), [0, 2])


def bad_float(obs):
    return 1.5


@pytest.mark.parametrize(
    ("policy", "message"),
    [
        (bad_float, r"bad_float: policy: expected .* one integer; .*returned float 1\.5"),
        (lambda o: "left", r"<lambda>: policy: expected .*returned str 'left'"),
        (lambda o: 7, r"<lambda>: policy: expected actions in \[0, 2\), got 7"),
        (lambda o: np.zeros(3, dtype=int), r"returned a int64 array of shape \(3,\)"),
        (lambda o: o[2] > 0, r"on one observation it returned bool"),
        (lambda o: 1 / 0, r"on one observation it raised ZeroDivisionError"),
        (
            lambda o: np.full(len(o), 0.0),
            r"expected 2 integer actions of shape \(2,\), got float64",
        ),
        (Named(), r"Named\(\): policy: expected .* returned float 0\.5"),
    ],
)
def test_actor_wrong_outputs_name_the_policy(policy, message):
    obs = np.random.default_rng(0).normal(size=(2, 4))
    with pytest.raises(DataError, match=message):
        Actor(policy, 2)(obs)


def test_actor_kinds_and_refusals():
    obs = np.zeros((3, 2))
    rng = np.random.default_rng(0)
    assert Actor("random", 3)(obs, rng).shape == (3,)
    with pytest.raises(DataError, match="'random'"):
        Actor("rnadom", 3)
    with pytest.raises(DataError, match="expected a callable"):
        Actor(42, 3)
    with pytest.raises(DataError, match="Generator"):
        Actor(UniformPolicy(3), 3)(obs)
    mix = MixturePolicy([ConstantPolicy(0), ConstantPolicy(2)], [0.5, 0.5])
    a = Actor(mix, 3)
    np.testing.assert_array_equal(a(obs, rng, np.array([1, 0, 1])), [2, 0, 2])
    with pytest.raises(DataError, match="one drawn per episode"):
        a(obs, rng)


# ------------------------------------------------------------------ check_fits
GRID = gym.make("lstdmu/GridWorld-v0")
CART = gym.make("CartPole-v1")
PEND = gym.make("lstdmu/InvertedPendulum-v0")


def greedy(base, n_a):
    psi = StateAction(base, n_a)
    return GreedyPolicy(np.zeros(psi.n_features), psi)


@pytest.mark.parametrize(
    ("policy", "env", "message"),
    [
        (TabularPolicy(np.zeros(25, dtype=int), 4), CART, "4 actions, got action space Discrete"),
        (TabularPolicy(np.zeros(25, dtype=int), 2), CART, r"observations of shape \(\)"),
        (TabularPolicy(np.zeros(16, dtype=int), 4), GRID, r"Discrete\(16\) observation space"),
        (TabularPolicy(np.zeros(25, dtype=int), 3), GRID, "3 actions"),
        (greedy(Tabular(30), 4), GRID, r"Discrete\(30\)"),
        (greedy(RBF(np.zeros((2, 2))), 3), CART, "3 actions"),
        (greedy(RBF(np.zeros((2, 2))), 2), CART, r"shape \(2,\), got observation space Box"),
        (greedy(Fourier([0, 0, 0], [1, 1, 1], 1), 3), PEND, r"shape \(3,\)"),
        (ConstantPolicy(5), GRID, "more than 5 actions"),
        (MixturePolicy([ConstantPolicy(0), greedy(Tabular(25), 3)], [0.5, 0.5]), GRID,
         "component 1: .*3 actions"),
    ],
)  # fmt: skip
def test_check_fits_refuses_misfits(policy, env, message):
    with pytest.raises(DataError, match=message):
        check_fits(policy, env.observation_space, env.action_space)


@pytest.mark.parametrize(
    ("policy", "env"),
    [
        (TabularPolicy(np.zeros(25, dtype=int), 4), GRID),
        (greedy(Tabular(25), 4), GRID),
        (greedy(RBF(np.zeros((2, 4))), 2), CART),
        (greedy(Fourier([0, 0], [1, 1], 2), 3), PEND),
        (ConstantPolicy(1), CART),
        (UniformPolicy(2), CART),
        (lean, CART),
        ("random", PEND),
    ],
)
def test_check_fits_accepts_fits(policy, env):
    check_fits(policy, env.observation_space, env.action_space)
