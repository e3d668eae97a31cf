"""Transitions: validation, selection, concatenation, files, and collection from Gymnasium."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import lstdmu
from lstdmu import DataError, Transitions, collect, concatenate
from lstdmu.data import FIELDS
from lstdmu.policies import TabularPolicy, UniformPolicy
from tests.helpers import assert_same_transitions

GRID_ID = "lstdmu/GridWorld-v0"
PENDULUM_ID = "lstdmu/InvertedPendulum-v0"


def make(n: int = 6, seed: int = 0, obs_dim: int | None = 2, **extra) -> Transitions:
    rng = np.random.default_rng(seed)
    shape = (n,) if obs_dim is None else (n, obs_dim)
    obs = rng.integers(0, 9, size=shape) if obs_dim is None else rng.normal(size=shape)
    nxt = rng.integers(0, 9, size=shape) if obs_dim is None else rng.normal(size=shape)
    flag = rng.integers(0, 3, size=n)
    kw = dict(
        observations=obs,
        actions=rng.integers(0, 3, size=n),
        next_observations=nxt,
        terminations=flag == 1,
        truncations=flag == 2,
    )
    kw.update(extra)
    return Transitions(**kw)


@st.composite
def transitions(draw, min_size: int = 1) -> Transitions:
    n = draw(st.integers(min_size, 30))
    seed = draw(st.integers(0, 2**32 - 1))
    obs_dim = draw(st.sampled_from([None, 1, 2]))
    rng = np.random.default_rng(seed)
    extra = {}
    if draw(st.booleans()):
        extra["rewards"] = rng.normal(size=n)
    if draw(st.booleans()):
        extra["weights"] = rng.uniform(0, 2, size=n)
    if draw(st.booleans()):
        extra["episode_starts"] = rng.random(n) < 0.3
    return make(n, seed, obs_dim, **extra)


# ------------------------------------------------------------------ validation
N = 4
GOOD = dict(
    observations=np.zeros((N, 2)),
    actions=np.zeros(N, dtype=np.int64),
    next_observations=np.zeros((N, 2)),
    terminations=np.zeros(N, dtype=bool),
    truncations=np.zeros(N, dtype=bool),
)
NAN_OBS = np.zeros((N, 2))
NAN_OBS[2, 1] = np.nan

BAD = [
    # (field, value, words the message must contain: field, expected, got)
    ("observations", np.float64(1.0), ["observations", "expected shape (n, *obs_shape)", "scalar"]),
    ("observations", np.zeros((N, 2), dtype=bool), ["observations", "integer or float", "bool"]),
    ("observations", np.array([[0, 1], [2, "x"]] * 2, dtype=object), ["observations", "object"]),
    ("observations", np.zeros((0, 2)), ["at least one transition", "got 0"]),
    ("observations", NAN_OBS, ["observations", "expected finite", "nan", "index 2"]),
    ("next_observations", np.zeros((N, 3)), ["next_observations", f"({N}, 2)", f"({N}, 3)"]),
    ("next_observations", np.zeros((N, 2), dtype=int), ["next_observations", "float64", "int64"]),
    ("next_observations", NAN_OBS, ["next_observations", "finite", "nan", "index 2"]),
    ("next_observations", np.array([["a", "b"]] * N), ["next_observations", "float64", "<U1"]),
    ("next_observations", np.zeros((N, 2), dtype=bool), ["next_observations", "float64", "bool"]),
    ("actions", np.zeros(N + 1, dtype=int), ["actions", f"({N},)", f"({N + 1},)"]),
    ("actions", np.zeros(N), ["actions", "integer", "float64"]),
    ("actions", np.array([0, 1, -2, 0]), ["actions", "non-negative", "-2", "index 2"]),
    ("terminations", np.zeros(N - 1, dtype=bool), ["terminations", f"({N},)", f"({N - 1},)"]),
    ("terminations", np.array([0, 2, 0, 0]), ["terminations", "boolean", "int64"]),
    ("terminations", np.zeros(N), ["terminations", "boolean", "float64"]),
    ("truncations", np.zeros((N, 1), dtype=bool), ["truncations", f"({N},)", f"({N}, 1)"]),
    ("episode_starts", np.full(N, 0.5), ["episode_starts", "boolean", "float64"]),
    ("rewards", np.zeros(N + 2), ["rewards", f"({N},)", f"({N + 2},)"]),
    ("rewards", np.array([0.0, np.nan, 0.0, 0.0]), ["rewards", "finite", "nan", "index 1"]),
    ("rewards", np.array(["a", "b", "c", "d"]), ["rewards", "float", "<U1"]),
    ("weights", np.array([1.0, 1.0, -0.5, 1.0]), ["weights", "non-negative", "-0.5", "index 2"]),
    ("weights", np.array([1.0, np.inf, 1.0, 1.0]), ["weights", "finite", "inf"]),
    ("terminations", None, ["terminations", "expected an array", "None"]),
]


@pytest.mark.parametrize(
    ("field", "value", "words"), BAD, ids=[f"{b[0]}-{i}" for i, b in enumerate(BAD)]
)
def test_each_bad_field_raises_data_error_naming_it(field, value, words):
    kw = dict(GOOD, **{field: value})
    if field == "observations" and np.shape(value)[:1] == (0,):
        kw.update({k: v[:0] for k, v in GOOD.items() if k != "observations"})
    with pytest.raises(DataError) as info:
        Transitions(**kw)
    msg = str(info.value)
    for word in words:
        assert word in msg, (word, msg)
    assert isinstance(info.value, ValueError)  # callers catching ValueError still work


def test_good_input_normalised():
    t = Transitions(**{**GOOD, "actions": np.zeros(N, dtype=np.int32),
                       "terminations": np.array([0, 1, 0, 1])})  # fmt: skip
    assert t.actions.dtype == np.int64
    assert t.terminations.dtype == bool and t.terminations.tolist() == [False, True, False, True]
    assert t.rewards is None and t.weights is None
    np.testing.assert_array_equal(t.sample_weights, np.ones(N))
    assert t.obs_shape == (2,) and len(t) == N


def test_default_episode_starts():
    t = Transitions(
        observations=np.arange(7),
        actions=np.zeros(7, dtype=int),
        next_observations=np.arange(1, 8),
        terminations=np.array([0, 0, 1, 0, 0, 0, 1], dtype=bool),
        truncations=np.array([0, 0, 0, 0, 1, 0, 0], dtype=bool),
    )
    np.testing.assert_array_equal(t.episode_starts, [1, 0, 0, 1, 0, 1, 0])
    assert t.n_episodes == 3
    np.testing.assert_array_equal(t.start_observations, [0, 3, 5])
    # explicit starts are kept as given
    explicit = t.replace(episode_starts=np.zeros(7, dtype=bool))
    assert explicit.n_episodes == 0 and len(explicit.start_observations) == 0


# ---------------------------------------------------------- selection, concatenation
def test_slicing_and_selection():
    t = make(10, rewards=np.arange(10.0), weights=np.linspace(0, 1, 10))
    head = t[:4]
    assert len(head) == 4
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(head, name), getattr(t, name)[:4])
    one = t[3]
    assert len(one) == 1 and one.observations[0].tolist() == t.observations[3].tolist()
    assert t[-1].actions[0] == t.actions[-1]
    mask = t.actions == 1
    assert_same_transitions(t[mask], t[np.flatnonzero(mask)])
    assert_same_transitions(t[[0, 0, 9]], t[np.array([0, 0, 9])])
    assert_same_transitions(t[::3], t[np.arange(0, 10, 3)])
    with pytest.raises(DataError, match="at least one transition"):
        t[np.zeros(10, dtype=bool)]


@settings(max_examples=60, deadline=None)
@given(t=transitions(), data=st.data())
def test_slices_concatenate_back(t, data):
    k = data.draw(st.integers(1, len(t)))
    parts = [t[:k]] + ([t[k:]] if k < len(t) else [])
    assert_same_transitions(concatenate(parts), t)
    # chunks of any size cover the data in order
    size = data.draw(st.integers(1, len(t) + 2))
    chunks = list(t.iter_chunks(size))
    assert [len(c) for c in chunks[:-1]] == [size] * (len(chunks) - 1)
    assert_same_transitions(concatenate(chunks), t)
    assert sum(c.n_episodes for c in chunks) == t.n_episodes


@settings(max_examples=40, deadline=None)
@given(t=transitions(), data=st.data())
def test_selection_invariants(t, data):
    idx = data.draw(st.lists(st.integers(0, len(t) - 1), min_size=1, max_size=40))
    sel = t[np.array(idx)]
    assert len(sel) == len(idx)
    for name in FIELDS:
        v = getattr(t, name)
        if v is not None:
            np.testing.assert_array_equal(getattr(sel, name), v[idx])
    # concatenating a batch with itself doubles the statistics' weights
    double = concatenate([t, t])
    assert len(double) == 2 * len(t) and double.n_episodes == 2 * t.n_episodes


def test_concatenate_fields_and_errors():
    a = make(3, seed=1, weights=np.array([1.0, 2.0, 3.0]))
    b = make(2, seed=2)
    c = concatenate([a, b])
    np.testing.assert_array_equal(c.weights, [1.0, 2.0, 3.0, 1.0, 1.0])  # b weighs 1
    with pytest.raises(DataError, match="rewards is given in some parts but not in others"):
        concatenate([make(2, rewards=np.zeros(2)), make(2)])
    with pytest.raises(DataError, match=r"observations shapes differ across parts"):
        concatenate([make(2, obs_dim=2), make(2, obs_dim=3)])
    with pytest.raises(DataError, match="expected at least one Transitions, got none"):
        concatenate([])


def test_replace_and_check_actions():
    t = make(5)
    with pytest.raises(DataError, match=r"expected fields among .*got \['colour'\]"):
        t.replace(colour=np.zeros(5))
    with pytest.raises(DataError, match=r"weights: expected shape \(5,\), got \(4,\)"):
        t.replace(weights=np.ones(4))
    t.replace(actions=np.array([0, 1, 2, 2, 0])).check_actions(3)
    with pytest.raises(DataError, match=r"expected actions in \[0, 2\), got 2 at index 2"):
        t.replace(actions=np.array([0, 1, 2, 2, 0])).check_actions(2)
    with pytest.raises(DataError, match="chunk_size: expected a positive integer, got 0"):
        list(t.iter_chunks(0))


# --------------------------------------------------------------------- collect
def _episode_lengths(d: Transitions) -> list[int]:
    starts = np.flatnonzero(d.episode_starts).tolist() + [len(d)]
    return [b - a for a, b in zip(starts[:-1], starts[1:], strict=True)]


def test_collect_random_gridworld_records_gymnasium_flags():
    d = collect(GRID_ID, "random", n_episodes=40, seed=0)
    assert d.n_episodes == 40
    ends = d.terminations | d.truncations
    assert ends[-1] and ends.sum() == 40
    # termination exactly when the goal is entered, truncation exactly at the 20th step
    np.testing.assert_array_equal(d.terminations, d.next_observations == 24)
    lengths = _episode_lengths(d)
    last = np.flatnonzero(ends)
    for length, end in zip(lengths, last, strict=True):
        assert length <= 20
        assert d.truncations[end] == (length == 20 and not d.terminations[end])
    assert d.truncations.sum() > 0 and d.terminations.sum() > 0
    np.testing.assert_array_equal(d.start_observations, 0)
    np.testing.assert_array_equal(d.rewards, d.terminations.astype(float))
    # consecutive: s'_t = s_{t+1} inside an episode
    inside = ~ends[:-1]
    np.testing.assert_array_equal(d.next_observations[:-1][inside], d.observations[1:][inside])
    assert d.observations.dtype == np.int64 and d.obs_shape == ()


def test_collect_expert_episodes_terminate(grid):
    d = collect(GRID_ID, grid.expert, n_episodes=30, seed=1)
    np.testing.assert_array_equal(d.actions, grid.pi_star[d.observations])
    assert d.terminations.sum() >= 29  # the expert reaches the goal in about 9 steps
    assert np.mean(_episode_lengths(d)) < 12


def test_collect_same_seed_same_data_and_prefixes(grid):
    a = collect(GRID_ID, UniformPolicy(4), n_transitions=300, seed=9)
    b = collect(gym.make(GRID_ID), UniformPolicy(4), n_transitions=300, seed=9)
    c = collect(GRID_ID, UniformPolicy(4), n_transitions=300, seed=10)
    assert len(a) == 300
    assert_same_transitions(a, b)
    assert not np.array_equal(a.actions, c.actions)
    # a shorter collection with the same seed is a prefix
    assert_same_transitions(collect(GRID_ID, UniformPolicy(4), n_transitions=120, seed=9), a[:120])
    # the cut-short last episode is neither terminated nor truncated (unless it ended there)
    e = collect(GRID_ID, grid.expert, n_transitions=5, seed=0)
    assert not (e.terminations[-1] or e.truncations[-1])


def test_collect_pendulum_float_observations():
    d = collect(PENDULUM_ID, "random", n_episodes=5, seed=0)
    assert d.obs_shape == (2,) and d.observations.dtype == np.float64
    assert d.terminations.sum() == 5 and not d.truncations.any()
    assert np.all(np.abs(d.start_observations) <= 0.1)
    assert np.all(np.abs(d.next_observations[d.terminations, 0]) > np.pi / 2)
    np.testing.assert_array_equal(d.rewards, -d.terminations.astype(float))


@pytest.mark.parametrize(("n_episodes", "n_transitions"), [(3, 10_000), (100, 50), (4, None)])
def test_collect_with_both_counts_stops_at_whichever_comes_first(n_episodes, n_transitions):
    """The episodes and transitions of the same seed, cut where the first count is reached."""
    both = collect(GRID_ID, "random", n_episodes=n_episodes, n_transitions=n_transitions, seed=3)
    long = collect(GRID_ID, "random", n_episodes=n_episodes + 200, seed=3)
    episodes_first = long.episode_starts.nonzero()[0][n_episodes] <= (n_transitions or np.inf)
    if episodes_first:
        assert both.n_episodes == n_episodes
        assert (both.terminations | both.truncations).sum() == n_episodes
    else:
        assert len(both) == n_transitions and both.n_episodes < n_episodes
    np.testing.assert_array_equal(both.observations, long.observations[: len(both)])
    np.testing.assert_array_equal(both.actions, long.actions[: len(both)])


def test_collect_validates_its_arguments():
    with pytest.raises(DataError, match="expected n_transitions or n_episodes"):
        collect(GRID_ID, "random", seed=0)
    with pytest.raises(DataError, match="expected a positive count, got n_transitions=0"):
        collect(GRID_ID, "random", n_transitions=0, seed=0)
    with pytest.raises(DataError, match="expected a positive count, got n_episodes=-1"):
        collect(GRID_ID, "random", n_transitions=3, n_episodes=-1, seed=0)
    with pytest.raises(DataError, match="expected a Discrete action space"):
        collect(gym.make("Pendulum-v1"), "random", n_transitions=3, seed=0)


def test_tabular_policy_in_collect_matches_table(grid):
    table = np.arange(25) % 4
    d = collect(GRID_ID, TabularPolicy(table, 4), n_transitions=100, seed=3)
    np.testing.assert_array_equal(d.actions, table[d.observations])


def test_package_level_names():
    assert lstdmu.Transitions is Transitions and lstdmu.DataError is DataError
