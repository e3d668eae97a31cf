"""The objects behind ``tests/data/v1/``: one of every kind lstdmu saved before the
registry (format version 2, flat descriptions), built from public constructors only.

``python -m tests.data.v1.objects`` (run on the code of that version) rewrote the files;
``tests/policies/test_serialize.py`` loads them with today's code and compares each with the
object built here again, and with the outputs recorded in ``expected.json``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
PROBE_STATES = np.arange(6)  # integer states (tabular maps)
PROBE_BOX = np.random.default_rng(7).uniform(-1.0, 1.0, size=(8, 2))  # 2-d observations


def _rng() -> np.random.Generator:
    return np.random.default_rng(2026)


def feature_maps() -> dict:
    from lstdmu.features import RBF, Fourier, ScaledFeatures, StateAction, Tabular, grid

    rbf = RBF(grid([-0.5, 0.5], [-1.0, 0.0, 1.0]), sigma=[0.5, 1.0])
    return {
        "tabular": Tabular(6),
        "rbf": rbf,
        "rbf_nobias": RBF(np.array([[0.0, 0.0], [1.0, 1.0]]), 0.7, bias=False),
        "fourier": Fourier([-1.0, -1.0], [1.0, 1.0], 2),
        "scaled": ScaledFeatures(rbf, np.zeros(7), np.full(7, 2.0)),
        "state_action": StateAction(Fourier([-1.0, -1.0], [1.0, 1.0], 1), 3),
    }


def policies() -> dict:
    from lstdmu.features import StateAction, Tabular
    from lstdmu.policies import (
        ConstantPolicy,
        GreedyPolicy,
        MixturePolicy,
        TabularPolicy,
        TabularStochasticPolicy,
        UniformPolicy,
    )
    from lstdmu.policies.cloned import ClonedPolicy, LogisticModel
    from lstdmu.policies.nonparametric import KernelQPolicy, TreeQPolicy

    rng = _rng()
    maps = feature_maps()
    psi_rbf = StateAction(maps["rbf"], 3)
    psi_tab = StateAction(Tabular(6), 2)
    greedy_tab = GreedyPolicy(rng.normal(size=12), psi_tab)
    # two trees per action (per_action) on 2-d states: node 0 splits, 1 and 2 are leaves
    feature = np.array([0, -2, -2] * 4)
    threshold = np.array([0.0, -2.0, -2.0] * 4)
    left = np.array([1, -1, -1, 4, -1, -1, 7, -1, -1, 10, -1, -1])
    right = np.array([2, -1, -1, 5, -1, -1, 8, -1, -1, 11, -1, -1])
    value = rng.normal(size=12)
    x = rng.uniform(-1, 1, size=(10, 2))
    k = 3
    model = LogisticModel(
        rng.normal(size=k), rng.uniform(0.5, 2, k), rng.normal(size=(3, k)), rng.normal(size=3)
    )
    return {
        "greedy_rbf": GreedyPolicy(rng.normal(size=psi_rbf.n_features), psi_rbf),
        "greedy_fourier": GreedyPolicy(rng.normal(size=12), maps["state_action"]),
        "greedy_tabular": greedy_tab,
        "tabular": TabularPolicy(rng.integers(0, 3, 6), n_actions=3),
        "tabular_stochastic": TabularStochasticPolicy(rng.dirichlet(np.ones(3), size=6)),
        "constant": ConstantPolicy(1, n_actions=3, observation_shape=(2,)),
        "constant_bare": ConstantPolicy(0),
        "uniform": UniformPolicy(3, observation_shape=(2,)),
        "mixture": MixturePolicy(
            [ConstantPolicy(0, 2), greedy_tab, TabularPolicy(np.arange(6) % 2, 2)],
            np.array([0.25, 0.5, 0.25]),
        ),
        "tree_q": TreeQPolicy(
            feature, threshold, left, right, value, np.array([0, 3, 6, 9]),
            np.array([0, 0, 1, 1]), n_actions=2, n_inputs=2, mode="per_action",
        ),  # fmt: skip
        "kernel_q": KernelQPolicy(
            x, rng.integers(0, 2, 10), rng.normal(size=10), np.zeros(2), np.ones(2),
            n_actions=2, k=3, bandwidth=0.5,
        ),  # fmt: skip
        "kernel_q_weighted": KernelQPolicy(
            x, rng.integers(0, 2, 10), rng.normal(size=10), np.zeros(2), np.ones(2),
            n_actions=2, k=2, bandwidth=float("inf"), weights=rng.uniform(0.5, 1.5, 10),
        ),  # fmt: skip
        "cloned": ClonedPolicy(model, maps["rbf_nobias"].__class__(
            np.array([[0.0, 0.0], [1.0, 1.0], [-1.0, 0.5]]), 0.7, bias=False
        ), np.array([0, 1, 3]), 4),
    }


def rewards() -> dict:
    from lstdmu.policies.rewards import LinearReward, LinearStateActionReward

    rng = _rng()
    maps = feature_maps()
    out = {}
    for name in ("tabular", "rbf", "rbf_nobias", "fourier", "scaled"):
        phi = maps[name]
        out[f"reward_{name}"] = LinearReward(rng.normal(size=phi.n_features), phi)
    out["reward_self_loop"] = LinearReward(
        rng.normal(size=6), maps["tabular"], terminal="self_loop", gamma=0.9
    )
    sa = maps["state_action"]
    out["reward_state_action"] = LinearStateActionReward(
        rng.normal(size=sa.n_features), sa, gamma=0.95
    )
    return out


def probe(obj) -> np.ndarray:
    """What a loaded object must compute as the saved one did."""
    from lstdmu.policies import UniformPolicy
    from lstdmu.policies.rewards import LinearStateActionReward

    tabular = _is_tabular(obj)
    x = PROBE_STATES if tabular else PROBE_BOX
    if isinstance(obj, LinearStateActionReward):
        return obj.all_actions(x)
    if hasattr(obj, "theta"):
        return obj(x)
    if isinstance(obj, UniformPolicy) or hasattr(obj, "probabilities"):
        return np.asarray(obj.sample(x, np.random.default_rng(5)))
    if hasattr(obj, "draw"):  # a mixture: its draws and each component
        parts = [np.asarray(c(x)) for c in obj.components]
        return np.concatenate([obj.draw(20, np.random.default_rng(5)), *parts])
    return np.asarray(obj(x))


def _is_tabular(obj) -> bool:
    from lstdmu.features import StateAction, Tabular
    from lstdmu.policies import MixturePolicy, TabularPolicy, TabularStochasticPolicy

    if isinstance(obj, TabularPolicy | TabularStochasticPolicy | MixturePolicy):
        return True
    for name in ("phi", "psi_sa"):
        fmap = getattr(obj, name, None)
        if isinstance(fmap, StateAction):
            fmap = fmap.base
        if fmap is not None:
            return isinstance(fmap, Tabular)
    psi = getattr(obj, "psi_sa", None)
    return psi is not None and isinstance(psi.base, Tabular)


def write(folder: Path = HERE) -> None:
    from lstdmu.policies.serialize import save_policy, save_reward

    expected = {}
    for name, policy in policies().items():
        save_policy(policy, folder / name)
        expected[name] = probe(policy).tolist()
    for name, reward in rewards().items():
        save_reward(reward, folder / name)
        expected[name] = probe(reward).tolist()
    (folder / "expected.json").write_text(json.dumps(expected, indent=1) + "\n")


if __name__ == "__main__":
    write(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE)
