"""The 5 x 5 GridWorld (``lstdmu/GridWorld-v0``; paper 4.1): every method, exact values.

Per seed and number of expert episodes: ``D_E`` = that many episodes of the optimal
policy (value iteration on the exact model, gamma 0.9), and a batch of random walks
from uniformly random non-goal cells (the MC variant's covering data of the
reproduction). The metric is each policy's **exact** value ``V(s0)`` of the true
reward in the 20-step episodic task (:class:`lstdmu.irl.ExactEstimator`, linear
algebra, no rollouts): so every difference in the table is the methods', not the
evaluation's noise.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from lstdmu import exact
from lstdmu.data import concatenate
from lstdmu.envs.gridworld import GridWorldEnv
from lstdmu.experiments.configs import derive_seed
from lstdmu.features import StateAction, Tabular
from lstdmu.interaction.rollouts import simulate
from lstdmu.irl import BatchProblem, ExactEstimator, MonteCarloEstimator
from lstdmu.policies import TabularPolicy, UniformPolicy

from .methods import Evaluator, learn_all, oracle_choices, rows_for, single

TASK = "gridworld"


@dataclass(frozen=True)
class GridWorldSettings:
    """GridWorld task.

    Attributes
    ----------
    expert_episodes : numbers of expert episodes in ``D_E`` (the x axis)
    random_walks, walk_length : the random covering batch (uniform actions from uniformly
        random non-goal cells)
    gamma, ridge : discount and ridge of every LSTD system (the paper's 0.9 and 0.1)
    horizon : the episodic task of the exact values (20 steps, the environment's limit)
    irl_eps, irl_max_iter : the projection loop's threshold and cap
    lspi_eps, lspi_max_iter : LSPI's threshold and cap
    mc_rollouts : rollouts per feature expectation of the MC variant
    mwal_iter : MWAL's iterations (each one LSPI solve)
    """

    expert_episodes: tuple[int, ...] = (1, 5, 10)
    random_walks: int = 200
    walk_length: int = 10
    gamma: float = 0.9
    ridge: float = 0.1
    horizon: int = 20
    irl_eps: float = 0.01
    irl_max_iter: int = 10
    lspi_eps: float = 0.01
    lspi_max_iter: int = 20
    mc_rollouts: int = 200
    mwal_iter: int = 20

    def quick(self) -> GridWorldSettings:
        """The smallest setting (for the smoke test)."""
        from dataclasses import replace

        return replace(self, expert_episodes=self.expert_episodes[:1], irl_max_iter=3)


@lru_cache(maxsize=1)
def _model() -> dict[str, Any]:
    env = GridWorldEnv()
    p, term, r = env.transition_matrix(), env.terminal_states(), env.state_rewards()
    _, _, best = exact.value_iteration(p, r, 0.9, term)
    return dict(env=env, P=p, terminal=term, reward=r, d0=env.start_distribution(),
                expert=TabularPolicy(best, n_actions=4))  # fmt: skip


def run(settings: GridWorldSettings, seed: int) -> list[dict[str, Any]]:
    """Every method at every number of expert episodes, for one seed."""
    g = _model()
    s = settings
    phi = Tabular(25)
    sa = StateAction(phi, 4)
    truth = ExactEstimator(
        g["P"], g["terminal"], np.eye(25), gamma=s.gamma, start_distribution=g["d0"],
        horizon=s.horizon,
    )

    def value(policy: Any) -> dict[str, float]:
        return {"value": float(g["reward"] @ truth.policy(policy))}

    rng = np.random.default_rng(derive_seed(seed, "quality-gridworld-data"))
    experts = simulate(g["env"], g["expert"], n_episodes=max(s.expert_episodes), horizon=s.horizon,
                       seed=rng)  # fmt: skip
    walks = simulate(g["env"], UniformPolicy(4), n_episodes=s.random_walks, horizon=s.walk_length,
                     seed=rng, start_observations=np.flatnonzero(~g["terminal"]))  # fmt: skip
    rows = []
    for n_ep in s.expert_episodes:
        starts = np.flatnonzero(experts.episode_starts)
        d_e = experts[: starts[n_ep] if n_ep < len(starts) else len(experts)]
        problem = BatchProblem(
            expert=d_e, data=concatenate([d_e, walks]), phi=phi, psi_sa=sa, gamma=s.gamma,
            ridge=s.ridge, lspi_eps=s.lspi_eps, lspi_max_iter=s.lspi_max_iter,
        )  # fmt: skip
        mc = MonteCarloEstimator(
            g["env"], phi, gamma=s.gamma, n_rollouts=s.mc_rollouts, horizon=s.horizon,
            seed=np.random.default_rng(derive_seed(seed, "quality-gridworld-mc", n_ep)),
            expert_source="trajectories",
        )  # fmt: skip
        learnt = learn_all(
            problem, n_actions=4, irl_eps=s.irl_eps, irl_max_iter=s.irl_max_iter,
            algorithms=("scirl", "csi", "mwal", "lpal"), mc_estimator=mc,
            algorithm_options={"mwal": {"n_iter": s.mwal_iter}},
        )  # fmt: skip
        ev = Evaluator(value)
        choices = {"expert": single(g["expert"]), "random": single(UniformPolicy(4)),
                   **learnt.choices, **oracle_choices(learnt, ev, ("value",))}  # fmt: skip
        rows += rows_for(TASK, f"expert_episodes={n_ep}", seed, choices, ev,
                         failures=learnt.failures, seconds=learnt.seconds)  # fmt: skip
    return rows
