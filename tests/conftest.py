"""Shared fixtures: the GridWorld's exact model, random finite MDPs, small policy helpers.

Hypothesis profiles: ``ci`` (selected when ``CI`` is set; ``.ci/run`` sets it) is
derandomised (the examples are a function of the test, so a CI run is never red by
chance) with a fixed number of examples and no example database; ``dev`` (the default
elsewhere) draws fresh random examples, and more of them. ``HYPOTHESIS_PROFILE=name``
picks one explicitly. A test's own ``@settings(max_examples=...)`` keeps its number in
both; derandomisation applies to every test.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import lstdmu
from lstdmu.policies import TabularPolicy
from lstdmu.td import exact

settings.register_profile(
    "ci", derandomize=True, max_examples=100, deadline=None, database=None, print_blob=True
)
settings.register_profile("dev", max_examples=300, deadline=None, print_blob=True)
settings.load_profile(
    os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") else "dev")
)

lstdmu.register_envs()

GRID_ID = "lstdmu/GridWorld-v0"


@dataclass(frozen=True)
class FiniteMDP:
    """A finite MDP with state features and a target policy (deterministic or stochastic)."""

    p: np.ndarray  # (S, A, S)
    terminal: np.ndarray  # (S,) bool
    phi: np.ndarray  # (S, k)
    gamma: float
    policy: np.ndarray  # (S,) int or (S, A) probabilities
    state_weights: np.ndarray  # (S,) > 0
    behaviour: np.ndarray  # (S, A) probabilities, full support

    @property
    def n_states(self) -> int:
        return self.p.shape[0]

    @property
    def n_actions(self) -> int:
        return self.p.shape[1]

    @property
    def probs(self) -> np.ndarray:
        return exact.policy_probabilities(self.policy, self.n_states, self.n_actions)


def _probability_rows(draw, n_rows: int, n_cols: int, low: float) -> np.ndarray:
    raw = draw(hnp.arrays(np.float64, (n_rows, n_cols), elements=st.floats(low, 1.0, width=64)))
    raw[raw.sum(axis=1) < 1e-3] = 1.0  # a row of (near) zeros: uniform instead
    return raw / raw.sum(axis=1, keepdims=True)


@st.composite
def _finite_mdps(draw, deterministic: bool | None = None) -> FiniteMDP:
    n_s = draw(st.integers(2, 6))
    n_a = draw(st.integers(2, 3))
    p = _probability_rows(draw, n_s * n_a, n_s, 0.01).reshape(n_s, n_a, n_s)
    terminal = draw(hnp.arrays(np.bool_, n_s))
    if terminal.all():
        terminal[draw(st.integers(0, n_s - 1))] = False
    k = draw(st.integers(1, 3))
    phi = draw(hnp.arrays(np.float64, (n_s, k), elements=st.floats(-1.0, 1.0, width=64)))
    gamma = draw(st.floats(0.5, 0.95))
    if deterministic is None:
        deterministic = draw(st.booleans())
    if deterministic:
        policy = draw(hnp.arrays(np.int64, n_s, elements=st.integers(0, n_a - 1)))
    else:
        policy = _probability_rows(draw, n_s, n_a, 0.0)  # zeros allowed: partial support
    weights = draw(hnp.arrays(np.float64, n_s, elements=st.floats(0.2, 1.0, width=64)))
    behaviour = _probability_rows(draw, n_s, n_a, 0.2)
    return FiniteMDP(p, terminal, phi, gamma, policy, weights, behaviour)


def finite_mdps(deterministic: bool | None = None) -> st.SearchStrategy[FiniteMDP]:
    return _finite_mdps(deterministic)


@dataclass(frozen=True)
class Grid:
    env: gym.Env  # the unwrapped GridWorldEnv
    p: np.ndarray
    terminal: np.ndarray
    rewards: np.ndarray
    gamma: float
    v_star: np.ndarray
    q_star: np.ndarray
    pi_star: np.ndarray

    @property
    def expert(self) -> TabularPolicy:
        return TabularPolicy(self.pi_star, 4)

    def reward(self, obs: np.ndarray) -> np.ndarray:
        return self.rewards[np.asarray(obs)]


@pytest.fixture(scope="session")
def grid() -> Grid:
    env = gym.make(GRID_ID).unwrapped
    p, term, r = env.transition_matrix(), env.terminal_states(), env.state_rewards()
    v, q, pi = exact.value_iteration(p, r, 0.9, term)
    return Grid(env, p, term, r, 0.9, v, q, pi)


@pytest.fixture(scope="session")
def draw_mdp():
    """``draw_mdp(data, deterministic=None)`` draws a FiniteMDP inside a ``@given(st.data())``."""

    def draw(data: st.DataObject, deterministic: bool | None = None) -> FiniteMDP:
        return data.draw(finite_mdps(deterministic), label="mdp")

    return draw


@pytest.fixture(scope="session")
def doc_pages(tmp_path_factory):
    """The README's and docs/'s steps, each run once per session (``tests/doc_runs.py``)."""
    from tests.doc_runs import Pages

    return Pages(tmp_path_factory)


# ------------------------------------------------------------------ pytest-xdist
# `make test` runs the suite on every core (the Makefile's XDIST: `-n auto --dist loadgroup
# --no-loadscope-reorder`). A worker that runs
# one test of a file would compute the file's module fixtures again, and a documentation
# page's steps depend on each other (and run once per session), so: one group per file, and
# one per page for the documentation's steps (a page with the page it continues).
# The longest groups go first, so that no long one starts last (measured: benchmarks/RESULTS.md,
# "The test suite on two cores").
LONGEST_FIRST = [  # groups over 20 s in a serial run (load 5), longest first
    "tests/experiments/test_experiments.py",
    "docs/tutorial.md",  # with docs/reward.md, which continues it
    "tests/test_plugins.py",
    "tests/experiments/test_sweep.py",
    "docs/algorithms.md",
    "tests/cli/test_learn_advice.py",
    "docs/README.md",
    "tests/interaction/test_evaluation.py",
    "tests/td/test_distributed.py",
    "docs/cli.md",
    "tests/cli/test_learn.py",
    "tests/io/test_limits.py",
    "tests/cli/test_show.py",
    "tests/irl/test_solve.py",
    "docs/reproduction.md",
]


def _xdist_group(item: pytest.Item) -> str:
    from tests.doc_runs import CONTINUES, Step

    step = getattr(item, "callspec", None) and item.callspec.params.get("step")
    if isinstance(step, Step):
        page = step.page
        while page in CONTINUES:
            page = CONTINUES[page]
        return "docs/" + page if page == "README.md" else page
    path = item.nodeid.split("::", 1)[0]
    if path == "tests/docs/test_tutorial.py":
        return "docs/tutorial.md"
    return path


def pytest_collection_modifyitems(config, items):
    if not hasattr(config, "workerinput"):  # not an xdist worker: nothing to group
        return
    groups = {id(item): _xdist_group(item) for item in items}
    for item in items:
        item.add_marker(pytest.mark.xdist_group(groups[id(item)]))
    rank = {g: i for i, g in enumerate(LONGEST_FIRST)}
    # a stable sort: the order within a group and among the other groups is kept
    items.sort(key=lambda item: rank.get(groups[id(item)], len(rank)))
