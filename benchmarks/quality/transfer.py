"""Transfer tasks (issues 9 and 18): a learnt reward transfers, a cloned policy may not.

Learn from the expert's data on the *source* dynamics (with the source batch), then
on changed *target* dynamics re-solve every learnt reward by LSPI
(:func:`lstdmu.solve`; ``solver`` in each task's settings names another solver of
:data:`lstdmu.irl.solving.SOLVERS`) on a batch of target random transitions, with no new
expert data: ``reward:<estimator>:<rule>`` (the reward ``theta . phi`` of that rule's
pick of Abbeel & Ng's loop; the ``mixture`` rule has no single reward, so none) and
``reward:<algorithm>`` (SCIRL's, CSI's, MWAL's, LPAL's on a finite MDP, each fitted on
the source batch, re-solved in its own terminal convention). They are compared with
the policies carried over unchanged (``bc carried over``, ``<method> carried over``,
``expert (source) carried over``), with the target's own expert (``expert``) and
with ``random``; ``reward:true`` (the same solver on the same target batch with its
recorded, true rewards, same features) is the ceiling of any reward transfer. Every
policy of a seed meets the same evaluation seeds, on the target.

Two kinds of change. Those that **break the expert's action mapping** (the old actions
now do the wrong thing):

- pendulum, the motor reversed (``force_magnitude`` 50 -> -50: forces -50, 0, +50 N
  become +50, 0, -50 N);
- a 7 x 7 GridWorld with 10% slip and a wall down the middle column whose gap moves
  from the top row to the bottom (:func:`lstdmu.envs.gridworld.wall_with_gap`);
- MountainCar-v0 with its push actions swapped (:class:`benchmarks.quality.control.
  ReversedActions`: 0 <-> 2).

Those where **the old actions still work**:

- pendulum: a weaker motor, ``force_magnitude`` 50 N -> 25 N (the source expert
  balances in 10% of 20 test episodes there; a shorter pole was tried first: at
  0.35 m the source expert still balances everywhere, and at 0.25 m not even the true
  reward solved by LSPI on 10^4 target transitions does, with the paper's basis);
- CartPole-v1: the pole shortened (``env.unwrapped.length`` 0.5 -> 0.1);
- MountainCar-v0: a weaker engine (``env.unwrapped.force`` 0.001 -> 0.0008);

and, on the source pendulum, an expert outside BC's model class: the expert's
recorded actions replaced by uniformly random ones 30% of the time (a noisy
controller; the data's actions are not a function of the state).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

import lstdmu
from lstdmu import exact
from lstdmu.data import Transitions, concatenate
from lstdmu.envs.gridworld import GridWorldEnv, wall_with_gap
from lstdmu.envs.pendulum import InvertedPendulumEnv
from lstdmu.errors import DataError
from lstdmu.experiments.configs import derive_seed
from lstdmu.experiments.pendulum import pendulum_expert, pendulum_features, run_data
from lstdmu.features import StateAction, Tabular
from lstdmu.interaction.rollouts import rollout, simulate
from lstdmu.irl import ALGORITHMS, BatchProblem, ExactEstimator, make_estimator
from lstdmu.policies import TabularPolicy, UniformPolicy
from lstdmu.policies.rewards import LinearReward
from lstdmu.td.lspi import lspi

from . import control
from .methods import (
    DEFAULT_METHOD,
    ESTIMATOR_NAMES,
    RULES,
    Choice,
    Evaluator,
    _quiet,
    abbeel_ng,
    behaviour_cloning,
    learn_all,
    rows_for,
    run_loop,
    single,
)
from .pendulum import PendulumSettings, balancing

CARRIED = " carried over"
TRUE_REWARD = "reward:true"  # LSPI on the target batch's own rewards: knows the reward


def reward_name(estimator: str, rule: str) -> str:
    return f"reward:{estimator}:{rule}"


def _theta(result: Any, iteration: int) -> np.ndarray:
    """The reward weights behind a record (``pi^(0)``: the loop's first ``theta``)."""
    theta = result.records[iteration].theta
    if theta is None:
        theta = next((r.theta for r in result.records if r.theta is not None), None)
    return np.zeros_like(result.mu_expert) if theta is None else theta


def resolve(reward: Any, target: BatchProblem, solver: str = "lspi") -> Any:
    """``reward``'s policy on the target batch by :func:`lstdmu.solve` (``solver``: the
    hook for the solvers of :data:`lstdmu.irl.solving.SOLVERS`)."""
    return _quiet(lambda: lstdmu.solve(
        reward, target.data, psi_sa=target.psi_sa, gamma=target.gamma, ridge=target.ridge,
        eps=target.lspi_eps, max_iter=target.lspi_max_iter, solver=solver,
        truncation_as_terminal=target.truncation_as_terminal,
    ).policy)  # fmt: skip


def true_reward_policy(target: BatchProblem, solver: str = "lspi") -> Any:
    """The ceiling: the solver on the target batch with its recorded (true) rewards."""
    if solver != "lspi":
        raise DataError(f"solver: expected 'lspi' for the true reward's ceiling, got {solver!r}")
    return _quiet(lambda: lspi(
        target.data, None, target.psi_sa, gamma=target.gamma, ridge=target.ridge,
        eps=target.lspi_eps, max_iter=target.lspi_max_iter,
        truncation_as_terminal=target.truncation_as_terminal,
    ).policy)  # fmt: skip


def transferred(
    source: BatchProblem, target: BatchProblem, *, n_actions: int, irl_eps: float,
    irl_max_iter: int, start_observations: np.ndarray | None = None, solver: str = "lspi",
    algorithms: tuple[str, ...] = ("scirl", "csi", "mwal"),
    algorithm_options: dict[str, dict[str, Any]] | None = None,
) -> tuple[dict[str, Choice], dict[str, str], dict[str, float]]:  # fmt: skip
    """Every method of the module docstring: ``(choices, failures, seconds)``."""
    import time

    choices: dict[str, Choice] = {}
    failures: dict[str, str] = {}
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    try:
        choices["bc" + CARRIED] = single(behaviour_cloning(source.phi, source.expert, n_actions))
    except DataError as exc:
        failures["bc" + CARRIED] = str(exc)
    seconds["bc" + CARRIED] = time.perf_counter() - t0
    for name in ESTIMATOR_NAMES:
        t0 = time.perf_counter()
        try:
            est = make_estimator(name, phi=source.phi, psi_sa=source.psi_sa, gamma=source.gamma,
                                 data=source.data, ridge=source.ridge,
                                 start_observations=start_observations,
                                 **({"solver": "lu"} if name == "averager" else {}))  # fmt: skip
            res = run_loop(source, est, irl_eps=irl_eps, irl_max_iter=irl_max_iter)
        except (DataError, np.linalg.LinAlgError) as exc:  # reported, as learn_all does
            for rule in RULES:
                if rule != "mixture":
                    failures[reward_name(name, rule)] = f"{type(exc).__name__}: {exc}"
            continue
        solved: dict[int, Any] = {}
        for rule in RULES:
            if rule == "mixture":  # a mixture of policies, no single reward to re-solve
                continue
            if rule not in res.picks:
                failures[reward_name(name, rule)] = res.pick_errors.get(rule, "no pick")
                continue
            j = res.picks[rule]
            if j not in solved:
                reward = LinearReward(_theta(res, j), source.phi, gamma=source.gamma)
                solved[j] = resolve(reward, target, solver)
            choices[reward_name(name, rule)] = single(solved[j])
            if abbeel_ng(name, rule) == DEFAULT_METHOD:
                choices[DEFAULT_METHOD + CARRIED] = single(res.records[j].policy)
        seconds[f"reward:{name}"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    choices[TRUE_REWARD] = single(true_reward_policy(target, solver))
    seconds[TRUE_REWARD] = time.perf_counter() - t0
    for name in algorithms:  # fitted on the source, the reward re-solved on the target
        t0 = time.perf_counter()
        key = "reward:" + name
        try:
            algo = ALGORITHMS[name].from_problem(source, **(algorithm_options or {}).get(name, {}))
            fitted = _quiet(lambda a=algo: a.fit(source.expert))
            choices[key] = single(resolve(fitted.reward_, target, solver))
            choices[name + CARRIED] = single(fitted.policy_)
        except Exception as exc:  # noqa: BLE001 - reported with its message
            failures[key] = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
        seconds[key] = seconds[name + CARRIED] = time.perf_counter() - t0
    return choices, failures, seconds


# ----------------------------------------------------------------------------- pendulum
@dataclass(frozen=True)
class PendulumTransferSettings:
    """Pendulum transfer: source = the paper's pendulum (``D_E`` = the expert's 100 steps,
    ``N`` = 3000 random-walk transitions), target = ``target`` parameters of
    :class:`lstdmu.envs.pendulum.InvertedPendulumEnv` with ``target_n`` random-walk
    transitions; the target expert by LSPI on the true reward (as the source's).

    Attributes
    ----------
    base : the pendulum settings (loop, LSPI, evaluation)
    n : source random transitions
    target : the changed parameters
    target_n : target random transitions (episodes of random actions from the start
        distribution)
    expert_transitions : random-walk transitions for the target expert's LSPI
    solver : the re-solver of every reward (:func:`lstdmu.solve`'s ``solver``)
    """

    base: PendulumSettings = field(default_factory=PendulumSettings)
    n: int = 3000
    target: dict[str, float] = field(default_factory=lambda: {"force_magnitude": 25.0})
    target_n: int = 10000
    expert_transitions: int = 20000
    solver: str = "lspi"

    def quick(self) -> PendulumTransferSettings:
        return replace(self, base=self.base.quick(), n=500, target_n=500, expert_transitions=2000)


def _target_expert(env: Any, settings: PendulumTransferSettings) -> Any:
    """LSPI on the true reward with ``expert_transitions`` random-walk transitions of the
    target (gamma and ridge of the loop: at the source expert's 0.95 and 1e-6 LSPI fails
    on the weak motor); the first of five seeds that balances 20 test episodes, else the
    longest-balancing."""
    _, sa = pendulum_features()
    b = settings.base
    best, best_len = None, -1.0
    for attempt in range(5):
        rng = np.random.default_rng(derive_seed(0, "quality-transfer-expert", attempt))
        data = _walks(env, settings.expert_transitions, b.max_steps, rng)
        pol = lspi(data, env.state_rewards, sa, gamma=b.gamma, ridge=b.ridge, eps=b.lspi_eps,
                   max_iter=b.lspi_max_iter).policy  # fmt: skip
        lengths = rollout(env, pol, n_rollouts=20, horizon=b.max_steps, seed=rng).lengths
        if lengths.mean() > best_len:
            best, best_len = pol, float(lengths.mean())
        if np.all(lengths >= b.max_steps):
            break
    return best


_TARGET_EXPERTS: dict[str, Any] = {}


def _walks(env: Any, n: int, horizon: int, rng: np.random.Generator) -> Transitions:
    parts, total = [], 0
    while total < n:
        parts.append(simulate(env, UniformPolicy(3), n_episodes=max(1, n // 4), horizon=horizon,
                              seed=rng))  # fmt: skip
        total += len(parts[-1])
    return concatenate(parts)[:n]


def run_pendulum(
    settings: PendulumTransferSettings, seed: int, task: str = "transfer-pendulum"
) -> list[dict[str, Any]]:
    s, b = settings, settings.base
    cfg = replace(b, sizes=(s.n,), expert_steps=(), scarce_n=s.n).experiment()
    src_env, src_expert, _ = pendulum_expert(cfg, 0)
    phi, sa = pendulum_features()
    d_e, walks, starts = run_data(cfg, 0, seed)
    tgt_env = InvertedPendulumEnv(**s.target)
    key = repr(sorted(s.target.items())) + str(s.expert_transitions)
    if key not in _TARGET_EXPERTS:
        _TARGET_EXPERTS[key] = _target_expert(tgt_env, s)
    rng = np.random.default_rng(derive_seed(seed, "quality-transfer-pendulum-target"))
    source = BatchProblem(expert=d_e, data=concatenate([d_e, walks[: s.n]]), phi=phi, psi_sa=sa,
                          gamma=b.gamma, ridge=b.ridge, lspi_eps=b.lspi_eps,
                          lspi_max_iter=b.lspi_max_iter)  # fmt: skip
    target = replace(source, data=_walks(tgt_env, s.target_n, b.max_steps, rng))
    choices, failures, seconds = transferred(
        source, target, n_actions=3, irl_eps=b.irl_eps, irl_max_iter=b.irl_max_iter,
        start_observations=starts, solver=s.solver,
        algorithm_options={"mwal": {"n_iter": b.mwal_iter}},
    )  # fmt: skip
    choices = {"expert": single(_TARGET_EXPERTS[key]),
               "expert (source)" + CARRIED: single(src_expert),
               "random": single(UniformPolicy(3)), **choices}  # fmt: skip
    ev = balancing(tgt_env, b, derive_seed(seed, "quality-transfer-pendulum-eval"))
    setting = ",".join(f"{k}={v}" for k, v in s.target.items())
    return rows_for(task, setting, seed, choices, ev, failures=failures,
                    seconds=seconds)  # fmt: skip


# ----------------------------------------------------------------------------- gym
@dataclass(frozen=True)
class CartPoleTransferSettings:
    """CartPole transfer: source = :class:`control.CartPoleSettings` with ``expert_episodes``
    expert episodes; target = the pole's half-length ``env.unwrapped.length`` set to
    ``target_length`` (300 random episodes there). The target's expert is the same
    scripted controller (a feedback law: it adapts by itself)."""

    base: control.ControlSettings = field(default_factory=control.CartPoleSettings)
    expert_episodes: int = 10
    target: dict[str, Any] = field(default_factory=lambda: {"length": 0.1})
    solver: str = "lspi"

    def quick(self) -> CartPoleTransferSettings:
        return replace(self, base=self.base.quick(), expert_episodes=1)


@dataclass(frozen=True)
class MountainCarTransferSettings:
    """MountainCar transfer: source = :class:`control.MountainCarSettings` with
    ``expert_episodes`` expert episodes; target = ``target``: the engine's force
    ``env.unwrapped.force`` (the tutorial's random batch there), or
    ``{"reversed_actions": True}``, the pushes swapped (:class:`control.ReversedActions`).
    The target's expert is the same scripted controller (through the reversal)."""

    base: control.ControlSettings = field(default_factory=control.MountainCarSettings)
    expert_episodes: int = 10
    target: dict[str, Any] = field(default_factory=lambda: {"force": 0.0008})
    solver: str = "lspi"

    def quick(self) -> MountainCarTransferSettings:
        return replace(self, base=self.base.quick(), expert_episodes=1)


def run_gym(settings: Any, seed: int, task: str) -> list[dict[str, Any]]:
    s, b = settings, settings.base
    env = control.make_env(b)
    expert = control.expert_policy(b)
    d_e = lstdmu.collect(env, expert, n_episodes=s.expert_episodes,
                         seed=derive_seed(seed, task, "expert"))  # fmt: skip
    src = lstdmu.concatenate([d_e, control.random_batch(b, derive_seed(seed, task, "random"))])
    tgt = control.random_batch(b, derive_seed(seed, task, "target-random"), **s.target)
    obs = np.concatenate([src.observations, src.next_observations, tgt.observations])
    phi = control.features(b, obs, env)
    n_actions = int(env.action_space.n)
    source = BatchProblem(expert=d_e, data=src, phi=phi, psi_sa=StateAction(phi, n_actions),
                          gamma=b.gamma, ridge=b.ridge, lspi_eps=b.lspi_eps,
                          lspi_max_iter=b.lspi_max_iter)  # fmt: skip
    target = replace(source, data=tgt)
    choices, failures, seconds = transferred(
        source, target, n_actions=n_actions, irl_eps=b.irl_eps, irl_max_iter=b.irl_max_iter,
        solver=s.solver, algorithm_options={"mwal": {"n_iter": b.mwal_iter}},
    )  # fmt: skip
    # the scripted experts are feedback laws on the true dynamics; with the actions
    # reversed, the target's expert is the same law through the reversal
    tgt_expert = control.reversed_policy(expert, n_actions) if s.target.get(
        "reversed_actions") else expert  # fmt: skip
    choices = {"expert": single(tgt_expert), "random": single("random"), **choices}
    if tgt_expert is not expert:
        choices["expert (source)" + CARRIED] = single(expert)
    ev = control.episode_evaluator(b, derive_seed(seed, task, "evaluation"), **s.target)
    setting = ",".join(f"{k}={v}" for k, v in s.target.items())
    return rows_for(task, setting, seed, choices, ev, failures=failures, seconds=seconds)


# ----------------------------------------------------------------------------- grid
@dataclass(frozen=True)
class GridTransferSettings:
    """GridWorld transfer: a ``size x size`` grid with ``slip`` and a wall down column
    ``column`` whose one gap is at row ``source_gap`` (the source) or ``target_gap``
    (the target; 0 = the bottom row, the start's). ``D_E`` = ``expert_episodes``
    episodes of the source's optimal policy (value iteration on the exact model); the
    batches = ``random_walks`` uniform random walks of ``walk_length`` steps from
    uniformly random free cells, of the source (with ``D_E``) and of the target. The
    metric is the exact value ``V(s0)`` of the true reward (1 on entering the goal) in
    the ``horizon``-step episodic task of the target (:class:`lstdmu.irl.ExactEstimator`).

    Attributes beyond those: gamma, ridge, irl_eps, irl_max_iter, lspi_eps,
    lspi_max_iter (as :class:`benchmarks.quality.gridworld.GridWorldSettings`),
    mwal_iter, solver (the re-solver, :func:`lstdmu.solve`'s ``solver``).
    """

    size: int = 7
    slip: float = 0.1
    column: int = 3
    source_gap: int = 6
    target_gap: int = 0
    expert_episodes: int = 10
    random_walks: int = 400
    walk_length: int = 10
    horizon: int = 30
    gamma: float = 0.9
    ridge: float = 0.1
    irl_eps: float = 0.01
    irl_max_iter: int = 10
    lspi_eps: float = 0.01
    lspi_max_iter: int = 20
    mwal_iter: int = 20
    solver: str = "lspi"

    def quick(self) -> GridTransferSettings:
        return replace(self, expert_episodes=2, random_walks=100, irl_max_iter=3, mwal_iter=3)

    def env(self, gap: int) -> Any:
        return GridWorldEnv(size=self.size, slip=self.slip,
                            walls=wall_with_gap(self.size, self.column, gap))  # fmt: skip


def _grid_model(env: Any, gamma: float) -> dict[str, Any]:
    p, term, r = env.transition_matrix(), env.terminal_states(), env.state_rewards()
    _, _, best = exact.value_iteration(p, r, gamma, term)
    return dict(P=p, terminal=term, reward=r, d0=env.start_distribution(),
                expert=TabularPolicy(best, n_actions=4))  # fmt: skip


def _grid_walks(env: Any, s: GridTransferSettings, rng: np.random.Generator) -> Transitions:
    free = np.setdiff1d(np.flatnonzero(~env.terminal_states()), env.walls)
    return simulate(env, UniformPolicy(4), n_episodes=s.random_walks, horizon=s.walk_length,
                    seed=rng, start_observations=free)  # fmt: skip


def run_grid(settings: GridTransferSettings, seed: int) -> list[dict[str, Any]]:
    s = settings
    src_env, tgt_env = s.env(s.source_gap), s.env(s.target_gap)
    src, tgt = _grid_model(src_env, s.gamma), _grid_model(tgt_env, s.gamma)
    n = s.size * s.size
    phi = Tabular(n)
    sa = StateAction(phi, 4)
    truth = ExactEstimator(tgt["P"], tgt["terminal"], np.eye(n), gamma=s.gamma,
                           start_distribution=tgt["d0"], horizon=s.horizon)  # fmt: skip

    def value(policy: Any) -> dict[str, float]:
        return {"value": float(tgt["reward"] @ truth.policy(policy))}

    rng = np.random.default_rng(derive_seed(seed, "quality-transfer-grid-data"))
    d_e = simulate(src_env, src["expert"], n_episodes=s.expert_episodes, horizon=s.horizon,
                   seed=rng)  # fmt: skip
    source = BatchProblem(expert=d_e, data=concatenate([d_e, _grid_walks(src_env, s, rng)]),
                          phi=phi, psi_sa=sa, gamma=s.gamma, ridge=s.ridge,
                          lspi_eps=s.lspi_eps, lspi_max_iter=s.lspi_max_iter)  # fmt: skip
    target = replace(source, data=_grid_walks(tgt_env, s, rng))
    choices, failures, seconds = transferred(
        source, target, n_actions=4, irl_eps=s.irl_eps, irl_max_iter=s.irl_max_iter,
        solver=s.solver, algorithms=("scirl", "csi", "mwal", "lpal"),
        algorithm_options={"mwal": {"n_iter": s.mwal_iter}},
    )  # fmt: skip
    choices = {"expert": single(tgt["expert"]), "expert (source)" + CARRIED: single(src["expert"]),
               "random": single(UniformPolicy(4)), **choices}  # fmt: skip
    setting = f"size={s.size},slip={s.slip},gap_row={s.source_gap}->{s.target_gap}"
    return rows_for("transfer-grid", setting, seed, choices, Evaluator(value),
                    failures=failures, seconds=seconds)  # fmt: skip


# ----------------------------------------------------------------------------- noisy expert
@dataclass(frozen=True)
class NoisyExpertSettings:
    """An expert outside BC's model class: the pendulum expert's 100 recorded actions, each
    replaced by a uniformly random one with probability ``noise`` (its data are not a
    deterministic function of the state), with ``n`` random-walk transitions."""

    base: PendulumSettings = field(default_factory=PendulumSettings)
    noise: float = 0.3
    n: int = 3000

    def quick(self) -> NoisyExpertSettings:
        return replace(self, base=self.base.quick(), n=500)


def noisy_expert(expert: Any, noise: float, seed: int):
    """The expert acting uniformly at random with probability ``noise`` at each step."""

    class _Noisy:
        n_actions = 3

        def __init__(self) -> None:
            self.rng = np.random.default_rng(seed)

        def __call__(self, obs: np.ndarray) -> np.ndarray:
            a = np.asarray(expert(obs))
            flip = self.rng.random(a.shape) < noise
            return np.where(flip, self.rng.integers(0, 3, a.shape), a)

    return _Noisy()


def run_noisy(settings: NoisyExpertSettings, seed: int) -> list[dict[str, Any]]:
    s, b = settings, settings.base
    cfg = replace(b, sizes=(s.n,), expert_steps=(), scarce_n=s.n).experiment()
    env, expert, _ = pendulum_expert(cfg, 0)
    phi, sa = pendulum_features()
    _, walks, starts = run_data(cfg, 0, seed)
    rng = np.random.default_rng(derive_seed(seed, "quality-noisy-expert"))
    d_e = simulate(env, noisy_expert(expert, s.noise, derive_seed(seed, "noise")), n_episodes=1,
                   horizon=b.full_expert_steps, seed=rng)  # fmt: skip
    problem = BatchProblem(expert=d_e, data=concatenate([d_e, walks[: s.n]]), phi=phi,
                           psi_sa=sa, gamma=b.gamma, ridge=b.ridge, lspi_eps=b.lspi_eps,
                           lspi_max_iter=b.lspi_max_iter)  # fmt: skip
    learnt = learn_all(problem, n_actions=3, irl_eps=b.irl_eps, irl_max_iter=b.irl_max_iter,
                       start_observations=starts, algorithms=("scirl", "csi"))  # fmt: skip
    choices = {"expert": single(expert), "random": single(UniformPolicy(3)), **learnt.choices}
    ev = balancing(env, b, derive_seed(seed, "quality-noisy-eval"))
    return rows_for("noisy-expert", f"noise={s.noise},N={s.n}", seed, choices, ev,
                    failures=learnt.failures, seconds=learnt.seconds)  # fmt: skip
