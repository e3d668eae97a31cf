"""Gymnasium's classic control tasks: CartPole-v1, MountainCar-v0 and Acrobot-v1.

Per seed and number of scripted expert episodes (1 / 5 / 10): ``D_E`` = the first
episodes of the scripted expert, and a batch of random-action episodes; the
learners see ``D_E`` + the random episodes, never the simulator (the MC variant
aside, which is labelled). Every policy is then run with :func:`lstdmu.evaluate`
on the same episode seeds (``eval_episodes`` episodes, 10 environments at once):
``return`` is the mean undiscounted return, ``success`` the share of episodes that
reach the goal (MountainCar, Acrobot) or the 500-step limit (CartPole).

The scripted experts (:func:`cartpole_expert`, :func:`mountaincar_expert`,
:func:`acrobot_expert`) are written here; the CartPole and MountainCar ones are
``examples/``'s.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

import lstdmu
from lstdmu.experiments.configs import derive_seed
from lstdmu.features import RBF, FeatureMap, StateAction
from lstdmu.irl import BatchProblem, trajectory_mu

from .methods import (
    DEFAULT_METHOD,
    FINAL_AGREEMENT,
    FINAL_ALWAYS,
    FINAL_METHOD,
    TRUE_FQI,
    TRUE_REWARD,
    Evaluator,
    behaviour_cloning,
    learn_all,
    rows_for,
    single,
)


# ----------------------------------------------------------------------------- experts
def cartpole_expert(obs: np.ndarray) -> np.ndarray:
    """Push towards where the pole falls, with a little cart centring (500 steps)."""
    x, x_dot, theta, theta_dot = np.atleast_2d(np.asarray(obs, dtype=np.float64)).T
    return (theta + 0.5 * theta_dot + 0.05 * x + 0.1 * x_dot > 0).astype(np.int64)


def mountaincar_expert(obs: np.ndarray) -> np.ndarray:
    """Push in the direction of the velocity (action 2 right, 0 left; never 1)."""
    o = np.atleast_2d(np.asarray(obs, dtype=np.float64))
    return np.where(o[:, 1] >= 0, 2, 0).astype(np.int64)


def acrobot_expert(obs: np.ndarray) -> np.ndarray:
    """Energy pumping: torque in the direction of the second joint's angular velocity.

    (Torque along the *first* link's velocity never swings up: -500 on every seed we
    tried; this one reaches the line in about 85 steps.)
    """
    o = np.atleast_2d(np.asarray(obs, dtype=np.float64))
    return np.where(o[:, 5] >= 0, 2, 0).astype(np.int64)


class AcrobotAngles(FeatureMap):
    """A Gaussian grid over Acrobot's angles and velocities ``(theta1, theta2, dtheta1,
    dtheta2)`` (the angles from their cosines and sines): ``n^4 + 1`` features, where a
    grid over the six raw observations would need ``n^6``."""

    def __init__(self, n_per_dim: int) -> None:
        lo = np.array([-np.pi, -np.pi, -4 * np.pi, -9 * np.pi])
        self.rbf = RBF.from_bounds(lo, -lo, n_per_dim)
        self.n_features = self.rbf.n_features
        self.observation_shape = (6,)

    def _dense(self, observations: np.ndarray) -> np.ndarray:
        o = np.atleast_2d(np.asarray(observations, dtype=np.float64))
        x = np.column_stack([np.arctan2(o[:, 1], o[:, 0]), np.arctan2(o[:, 3], o[:, 2]),
                             o[:, 4], o[:, 5]])  # fmt: skip
        return self.rbf(x)

    def __repr__(self) -> str:
        return f"AcrobotAngles({self.rbf!r})"


# ----------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class ControlSettings:
    """A classic-control task (one instance per environment below).

    Attributes
    ----------
    env_id : the Gymnasium id
    expert : the scripted expert's name (a function of this module)
    expert_episodes : numbers of expert episodes in ``D_E`` (the x axis)
    random_episodes : random-action episodes in the batch
    random_max_steps : their length cap (None: the environment's)
    random_reset : ``reset_options`` of the random episodes (MountainCar: starts along
        the whole track, as ``docs/tutorial.md``)
    features : ``rbf:K`` (a K-per-dimension Gaussian grid: over the data's range, or the
        observation space's bounds where finite) or ``acrobot:K`` (:class:`AcrobotAngles`)
    gamma, ridge : discount and ridge
    irl_eps, irl_max_iter : the projection loop
    lspi_eps, lspi_max_iter : LSPI
    mwal_iter : MWAL's iterations (each an LSPI solve)
    eval_episodes : evaluation episodes per policy (the same seeds for all)
    success : how an episode succeeds: ``"terminated"`` (reached the goal) or
        ``"truncated"`` (survived to the time limit)
    mc_rollouts, mc_horizon : the MC variant's rollouts per ``mu`` (0: no MC variant)
    """

    env_id: str
    expert: str
    expert_episodes: tuple[int, ...] = (1, 5, 10)
    random_episodes: int = 300
    random_max_steps: int | None = None
    random_reset: dict[str, float] | None = None
    features: str = "rbf:4"
    gamma: float = 0.9
    ridge: float = 0.1
    irl_eps: float = 0.01
    irl_max_iter: int = 12
    lspi_eps: float = 0.01
    lspi_max_iter: int = 30
    mwal_iter: int = 10
    eval_episodes: int = 10
    success: str = "truncated"
    mc_rollouts: int = 20
    mc_horizon: int = 50
    extra: dict[str, Any] = field(default_factory=dict)

    def quick(self) -> ControlSettings:
        return replace(self, expert_episodes=self.expert_episodes[:1],
                       random_episodes=max(2, self.random_episodes // 10),
                       irl_max_iter=2, eval_episodes=10, mwal_iter=2, mc_rollouts=0)  # fmt: skip


@dataclass(frozen=True)
class CartPoleSettings(ControlSettings):
    """CartPole-v1 as ``examples/cartpole_apprenticeship.py``: 300 random episodes, a
    4^4 Gaussian grid over the data's range, gamma 0.9, at most 12 policies."""

    env_id: str = "CartPole-v1"
    expert: str = "cartpole_expert"
    features: str = "rbf:3"
    mc_rollouts: int = 10
    mc_horizon: int = 30


@dataclass(frozen=True)
class MountainCarSettings(ControlSettings):
    """MountainCar-v0 as ``docs/tutorial.md``: 300 random episodes of at most 30 steps
    started all along the track, ``rbf:7`` (7 x 7 Gaussians + a constant), gamma 0.99,
    at most 10 policies, LSPI as ``lstdmu learn``'s defaults (threshold 0.1, 20
    iterations)."""

    env_id: str = "MountainCar-v0"
    expert: str = "mountaincar_expert"
    random_max_steps: int | None = 30
    random_reset: dict[str, float] | None = field(
        default_factory=lambda: {"low": -1.2, "high": 0.5}
    )
    features: str = "rbf:7"
    gamma: float = 0.99
    irl_max_iter: int = 10
    lspi_eps: float = 0.1
    lspi_max_iter: int = 20
    success: str = "terminated"
    mc_rollouts: int = 10
    mc_horizon: int = 200


@dataclass(frozen=True)
class AcrobotSettings(ControlSettings):
    """Acrobot-v1: 10 random episodes (500 steps each: random torques rarely swing up),
    a 3^4 Gaussian grid over the two angles and velocities, gamma 0.99, at most 10
    policies."""

    env_id: str = "Acrobot-v1"
    expert: str = "acrobot_expert"
    random_episodes: int = 10
    features: str = "acrobot:3"
    gamma: float = 0.99
    irl_max_iter: int = 10
    success: str = "terminated"
    mc_rollouts: int = 0  # 500-step episodes: too slow for the budget


# ----------------------------------------------------------------------------- running
def ReversedActions(env: Any) -> Any:  # noqa: N802 - a wrapper class, made lazily
    """``env`` with its discrete actions reversed (``a -> n - 1 - a``: CartPole's two
    pushes swapped, MountainCar's left and right): a change that breaks the expert's
    action mapping while the dynamics stay the same."""
    import gymnasium as gym

    class _Reversed(gym.ActionWrapper):
        def action(self, action: Any) -> Any:
            return int(self.action_space.n) - 1 - int(action)

    return _Reversed(env)


def reversed_policy(policy: Any, n_actions: int) -> Any:
    """``policy`` acting through :func:`ReversedActions` (what it did, in the new names)."""

    def reversed_(obs: np.ndarray) -> np.ndarray:
        return n_actions - 1 - np.asarray(policy(obs))

    return reversed_


def make_env(settings: ControlSettings, max_steps: int | None = None, **attrs: Any) -> Any:
    """The environment, with ``attrs`` set on the unwrapped one (changed dynamics) but
    ``reversed_actions=True``, which wraps it in :func:`ReversedActions`; ``max_steps``:
    a time limit instead of the registered one."""
    import gymnasium as gym

    reverse = bool(attrs.pop("reversed_actions", False))
    env = gym.make(settings.env_id)
    for k, v in attrs.items():
        setattr(env.unwrapped, k, v)
    if max_steps is not None:
        env = gym.wrappers.TimeLimit(env.unwrapped, max_steps)
    return ReversedActions(env) if reverse else env


def vector_env(settings: ControlSettings, n: int = 10, **attrs: float) -> Any:
    import gymnasium as gym

    return gym.vector.SyncVectorEnv([lambda: make_env(settings, **attrs)] * n)


def features(settings: ControlSettings, observations: np.ndarray, env: Any) -> FeatureMap:
    from lstdmu.features.spec import parse_features

    kind, _, k = settings.features.partition(":")
    if kind == "acrobot":
        return AcrobotAngles(int(k))
    if settings.env_id == "CartPole-v1":  # infinite velocity bounds: the data's range
        return RBF.from_data(observations, int(k))
    return parse_features(settings.features, observations, observation_space=env.observation_space)


def random_batch(settings: ControlSettings, seed: int, **attrs: float) -> lstdmu.Transitions:
    """The random-action episodes of one seed (on dynamics changed by ``attrs``)."""
    env = make_env(settings, settings.random_max_steps, **attrs)
    return lstdmu.collect(env, "random", n_episodes=settings.random_episodes, seed=seed,
                          reset_options=settings.random_reset)  # fmt: skip


def episode_evaluator(settings: ControlSettings, seed: int, **attrs: float) -> Evaluator:
    """``{return, success}`` of a policy by :func:`lstdmu.evaluate` (seeded episodes)."""
    envs = vector_env(settings, **attrs)

    def fn(policy: Any) -> dict[str, float]:
        ev = lstdmu.evaluate(policy, envs, settings.eval_episodes, seed)
        ok = ev.terminated if settings.success == "terminated" else ~ev.terminated
        return {"return": ev.mean, "success": float(np.mean(ok))}

    return Evaluator(fn)


@dataclass(eq=False)
class GymMonteCarlo:
    """Abbeel & Ng's Monte-Carlo ``mu`` in a Gymnasium environment (needs the simulator):
    ``n_rollouts`` episodes cut at ``horizon`` steps (``gamma^horizon`` is negligible),
    ``mu = mean_h sum_t gamma^t phi(s_t)``; the expert's from its trajectories."""

    settings: ControlSettings
    phi: FeatureMap
    seed: int

    def expert(self, expert_data: Any, expert_policy: Any = None) -> np.ndarray:
        return trajectory_mu(expert_data, self.phi, self.settings.gamma)

    def policy(self, policy: Any) -> np.ndarray:
        import gymnasium as gym

        s = self.settings
        envs = gym.vector.SyncVectorEnv(
            [lambda: gym.wrappers.TimeLimit(make_env(s).unwrapped, s.mc_horizon)] * 10
        )
        self.seed += 1
        data = lstdmu.collect(envs, policy, n_episodes=s.mc_rollouts, seed=self.seed)
        return trajectory_mu(data, self.phi, s.gamma)


def expert_policy(settings: ControlSettings) -> Any:
    return globals()[settings.expert]


def seeded_batches(s: ControlSettings, seed: int, task: str) -> tuple[Any, ...]:
    """``(env, experts, randoms, n_actions, evaluator)`` of one task and seed: the
    expert's episodes (the most any size uses), the random batch and the evaluation."""
    env = make_env(s)
    experts = lstdmu.collect(env, expert_policy(s), n_episodes=max(s.expert_episodes),
                             seed=derive_seed(seed, task, "expert"))  # fmt: skip
    randoms = random_batch(s, derive_seed(seed, task, "random"))
    ev = episode_evaluator(s, derive_seed(seed, task, "evaluation"))
    return env, experts, randoms, int(env.action_space.n), ev


def run(settings: ControlSettings, seed: int, task: str) -> list[dict[str, Any]]:
    s = settings
    env, experts, randoms, n_actions, ev = seeded_batches(s, seed, task)
    rows = []
    starts = np.flatnonzero(experts.episode_starts)
    for n_ep in s.expert_episodes:
        d_e = experts[: starts[n_ep] if n_ep < len(starts) else len(experts)]
        data = lstdmu.concatenate([d_e, randoms])
        phi = features(s, np.concatenate([data.observations, data.next_observations]), env)
        problem = BatchProblem(
            expert=d_e, data=data, phi=phi, psi_sa=StateAction(phi, n_actions), gamma=s.gamma,
            ridge=s.ridge, lspi_eps=s.lspi_eps, lspi_max_iter=s.lspi_max_iter,
        )  # fmt: skip
        mc = GymMonteCarlo(s, phi, derive_seed(seed, task, "mc", n_ep)) if s.mc_rollouts else None
        learnt = learn_all(
            problem, n_actions=n_actions, irl_eps=s.irl_eps, irl_max_iter=s.irl_max_iter,
            mc_estimator=mc, algorithm_options={"mwal": {"n_iter": s.mwal_iter}},
        )  # fmt: skip
        choices = {"expert": single(expert_policy(s)), "random": single("random"),
                   **learnt.choices}  # fmt: skip
        choices.update(solver_choices(problem, learnt, derive_seed(seed, task, "fqi", n_ep)))
        rows += rows_for(task, f"expert_episodes={n_ep}", seed, choices, ev,
                         failures=learnt.failures, seconds=learnt.seconds)  # fmt: skip
    return rows


def solver_choices(problem: BatchProblem, learnt: Any, seed: int) -> dict[str, Any]:
    """The solver / reward decomposition of issue 21 on one batch: the true (recorded)
    rewards solved by the loop's LSPI (``reward:true``) and by fitted Q-iteration
    (``reward:true:fqi``), each the ceiling of its solver with these data, and the
    default's reward re-solved by FQI, kept as ``lstdmu learn --final-solver fqi`` keeps
    it (``...+fqi``: the learner's ``DEFAULT_FINAL_RULE``, the loop's estimate of ``mu``),
    handed over unguarded (``...+fqi:always``) or kept if it agrees with ``D_E`` at least
    as often as the default's pick (``...+fqi:agreement``)."""
    from lstdmu.irl import resolve_estimator
    from lstdmu.irl.final import DEFAULT_FINAL_RULE, keep_final, make_final_solver
    from lstdmu.policies.rewards import LinearReward

    fqi = make_final_solver(problem, "fqi", {"rng": seed})
    out = {TRUE_REWARD: single(problem.lspi_solver(problem.prepared()).solve(None)),
           TRUE_FQI: single(fqi.solve(None))}  # fmt: skip
    name, rule = DEFAULT_METHOD.split(":")[1:]
    res = learnt.results.get(name)
    if res is not None and rule in res.picks:
        rec = res.records[res.picks[rule]]
        # the reward ApprenticeshipLearner hands over: the pick's, else the first one
        theta = next((r.theta for r in [rec, *res.records] if r.theta is not None), None)
        if theta is None:
            return out
        final = fqi.solve(LinearReward(theta, problem.phi, gamma=problem.gamma))
        est = resolve_estimator(learnt.estimators[name], problem.expert)
        kept = keep_final(rec.policy, final, problem.expert, DEFAULT_FINAL_RULE, estimator=est,
                          mu_expert=est.expert(problem.expert))  # fmt: skip
        out[FINAL_METHOD] = single(final if kept["kept"] == "final" else rec.policy)
        out[FINAL_ALWAYS] = single(final)
        kept = keep_final(rec.policy, final, problem.expert, "agreement")
        out[FINAL_AGREEMENT] = single(final if kept["kept"] == "final" else rec.policy)
    return out


__all__ = [
    "AcrobotSettings",
    "CartPoleSettings",
    "ControlSettings",
    "MountainCarSettings",
    "behaviour_cloning",
    "run",
]
