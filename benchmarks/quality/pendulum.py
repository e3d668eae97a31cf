"""The paper's inverted pendulum (Lagoudakis & Parr's; paper 4.2): every method.

Per seed (= the reproduction's run index): the expert (LSPI on the true reward,
:func:`lstdmu.experiments.pendulum.pendulum_expert`), its one trajectory ``D_E``
and the random walks of :func:`lstdmu.experiments.pendulum.run_data`. Settings:
``N`` random transitions in {500, 1000, 3000} with the expert's 100 steps, and the
first 10 / 20 / 50 / 100 expert steps with ``N = 3000`` (the scarce-expert case of
issue 9). The batch is ``D_E`` + the first ``N`` walk transitions. A policy
**succeeds** when it balances 3000 steps in every one of ``test_episodes`` episodes
(the same start states and seed for every method); ``steps`` is its mean number of
balancing steps. The solver / reward decomposition of issue 21
(:func:`benchmarks.quality.control.solver_choices`): the batch's recorded rewards
re-solved by the loop's LSPI (``reward:true``) and by fitted Q-iteration
(``reward:true:fqi``), and the default's reward re-solved by FQI.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from lstdmu.data import concatenate
from lstdmu.errors import DataError
from lstdmu.experiments.configs import PendulumExperiment, derive_seed
from lstdmu.experiments.pendulum import pendulum_expert, pendulum_features, run_data
from lstdmu.interaction.rollouts import rollout
from lstdmu.irl import BatchProblem, MonteCarloEstimator
from lstdmu.policies import GreedyBank, GreedyPolicy, UniformPolicy

from .control import solver_choices
from .methods import Evaluator, behaviour_cloning, learn_all, oracle_choices, rows_for, single

TASK = "pendulum"


@dataclass(frozen=True)
class PendulumSettings:
    """Pendulum task.

    Attributes
    ----------
    sizes : random-walk transitions N (with ``full_expert_steps`` expert steps)
    expert_steps : expert steps in ``D_E`` at ``N = scarce_n``
    full_expert_steps, scarce_n : see above (100 and 3000)
    gamma, ridge : the paper's 0.9 and 0.1
    irl_eps, irl_max_iter : the projection loop (the paper's 2 policies after pi^(0))
    lspi_eps, lspi_max_iter : LSPI's threshold and cap (the reproduction's)
    n_start_states : start states averaged in ``mu_hat(s0)``
    mc_rollouts, mc_horizon : the MC variant's rollouts per ``mu``
    mwal_iter : MWAL's iterations
    test_episodes, max_steps : the success test (every episode balances ``max_steps``)
    """

    sizes: tuple[int, ...] = (500, 1000, 3000)
    expert_steps: tuple[int, ...] = (10, 20, 50, 100)
    full_expert_steps: int = 100
    scarce_n: int = 3000
    gamma: float = 0.9
    ridge: float = 0.1
    irl_eps: float = 0.01
    irl_max_iter: int = 2
    lspi_eps: float = 0.01
    lspi_max_iter: int = 50
    n_start_states: int = 100
    mc_rollouts: int = 300
    mc_horizon: int = 60
    mwal_iter: int = 10
    test_episodes: int = 10
    max_steps: int = 3000

    def cells(self) -> list[tuple[int, int]]:
        """The distinct ``(N, expert steps)`` settings, in report order."""
        out = [(n, self.full_expert_steps) for n in self.sizes]
        out += [(self.scarce_n, k) for k in self.expert_steps if (self.scarce_n, k) not in out]
        return out

    def experiment(self) -> PendulumExperiment:
        """The reproduction's config with these sizes (its expert and data generator)."""
        return PendulumExperiment(
            suboptimal_samples=tuple(sorted({*self.sizes, self.scarce_n})),
            expert_steps=max((self.full_expert_steps, *self.expert_steps)),
            n_start_states=self.n_start_states,
        )

    def quick(self) -> PendulumSettings:
        return replace(self, sizes=(500,), expert_steps=(), scarce_n=500, test_episodes=2,
                       max_steps=500, mc_rollouts=50)  # fmt: skip


def setting_name(n: int, steps: int) -> str:
    return f"N={n},expert_steps={steps}"


class FixedStarts:
    """The pendulum simulator with every batch of rollouts started from the same states:
    ``reset_batch(n)`` tiles ``starts`` (``n`` a multiple of their number), so that every
    policy of a batched evaluation meets the same start states."""

    def __init__(self, env: Any, starts: np.ndarray) -> None:
        self.env, self.starts = env, np.asarray(starts, dtype=np.float64)
        self.action_space, self.observation_space = env.action_space, env.observation_space

    def reset_batch(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return np.tile(self.starts, (int(n) // len(self.starts), 1))

    def step_batch(self, obs, actions, rng):
        return self.env.step_batch(obs, actions, rng)


def balancing(env: Any, settings: PendulumSettings, seed: int) -> Evaluator:
    """An evaluator of ``{success, steps}``: ``test_episodes`` rollouts of every policy from
    the same start states; greedy policies on the paper's basis in one batched rollout."""
    rng = np.random.default_rng(derive_seed(seed, "quality-pendulum-starts"))
    sim = FixedStarts(env, env.reset_batch(settings.test_episodes, rng))
    t, horizon = settings.test_episodes, settings.max_steps

    def summary(lengths: np.ndarray) -> dict[str, float]:
        return {"success": float(np.all(lengths >= horizon)), "steps": float(lengths.mean())}

    def one(policy: Any) -> dict[str, float]:
        return summary(rollout(sim, policy, n_rollouts=t, horizon=horizon, seed=seed).lengths)

    def many(policies: list[Any]) -> list[dict[str, float]]:
        _, sa = pendulum_features()
        bank = [i for i, p in enumerate(policies) if isinstance(p, GreedyPolicy)
                and p.psi_sa is sa]  # fmt: skip
        out: list[dict[str, float] | None] = [None] * len(policies)
        if bank:
            groups = np.repeat(np.arange(len(bank)), t)
            lengths = rollout(sim, GreedyBank([policies[i] for i in bank]), n_rollouts=len(groups),
                              horizon=horizon, seed=seed, groups=groups).lengths  # fmt: skip
            for j, i in enumerate(bank):
                out[i] = summary(lengths[j * t : (j + 1) * t])
        return [one(p) if v is None else v for p, v in zip(policies, out, strict=True)]

    return Evaluator(one, many)


def run(settings: PendulumSettings, seed: int) -> list[dict[str, Any]]:
    s = settings
    cfg = s.experiment()
    env, expert, _ = pendulum_expert(cfg, 0)
    phi, sa = pendulum_features()
    d_full, walks, starts = run_data(cfg, 0, seed)
    ev = balancing(env, s, derive_seed(seed, "quality-pendulum-eval"))
    rows, bcs = [], {}
    for n, k in s.cells():
        d_e = d_full[:k]
        if k not in bcs:  # BC sees D_E only: one fit per number of expert steps
            try:
                bcs[k] = behaviour_cloning(phi, d_e, 3)
            except DataError as exc:
                bcs[k] = exc
        problem = BatchProblem(
            expert=d_e, data=concatenate([d_e, walks[:n]]), phi=phi, psi_sa=sa, gamma=s.gamma,
            ridge=s.ridge, lspi_eps=s.lspi_eps, lspi_max_iter=s.lspi_max_iter,
        )  # fmt: skip
        mc = MonteCarloEstimator(
            env, phi, gamma=s.gamma, n_rollouts=s.mc_rollouts, horizon=s.mc_horizon,
            seed=np.random.default_rng(derive_seed(seed, "quality-pendulum-mc", n, k)),
            expert_source="trajectories",
        )  # fmt: skip
        learnt = learn_all(
            problem, n_actions=3, irl_eps=s.irl_eps, irl_max_iter=s.irl_max_iter,
            start_observations=starts, mc_estimator=mc, bc=bcs[k],
            algorithm_options={"mwal": {"n_iter": s.mwal_iter}},
        )  # fmt: skip
        oracle = oracle_choices(learnt, ev, ("success", "steps"))
        choices = {"expert": single(expert), "random": single(UniformPolicy(3)),
                   **learnt.choices, **oracle}  # fmt: skip
        choices.update(solver_choices(problem, learnt, derive_seed(seed, "quality-pendulum-fqi",
                                                                   n, k)))  # fmt: skip
        rows += rows_for(TASK, setting_name(n, k), seed, choices, ev, failures=learnt.failures,
                         seconds=learnt.seconds)  # fmt: skip
    return rows
