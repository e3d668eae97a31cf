"""``export`` and ``lstdmu``: the quality benchmark's control batches as npz files, and
lstdmu's BC and default method run on those files (the project's env).

The batches are :func:`benchmarks.quality.control.run`'s: the same scripted expert,
random batch, seeds (``derive_seed(seed, task, ...)``) and expert-episode counts;
the evaluation is its :func:`~benchmarks.quality.control.episode_evaluator`
(``lstdmu.evaluate`` with the same seed, hence the same reset seeds).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from . import convert

CONTROL_TASKS = ("cartpole", "acrobot", "mountaincar")


def settings_of(task: str) -> Any:
    from benchmarks.quality import TASKS

    return TASKS[task].settings


def batches(task: str, seed: int, expert_episodes: tuple[int, ...] | None = None) -> list[dict]:
    """One exported batch per expert-episode count, as ``control.run`` builds them."""
    import lstdmu
    from benchmarks.quality import control
    from lstdmu.experiments.configs import derive_seed
    from lstdmu.interaction.evaluation import episode_seeds

    s = settings_of(task)
    counts = s.expert_episodes if expert_episodes is None else expert_episodes
    env = control.make_env(s)
    experts = lstdmu.collect(env, control.expert_policy(s), n_episodes=max(counts),
                             seed=derive_seed(seed, task, "expert"))  # fmt: skip
    randoms = control.random_batch(s, derive_seed(seed, task, "random"))
    eval_seed = derive_seed(seed, task, "evaluation")
    seeds = episode_seeds(eval_seed, s.eval_episodes)
    starts_obs = np.stack([env.reset(seed=int(k))[0] for k in seeds])
    starts = np.flatnonzero(experts.episode_starts)
    out = []
    for n_ep in counts:
        d_e = experts[: starts[n_ep] if n_ep < len(starts) else len(experts)]
        data = lstdmu.concatenate([d_e, randoms])
        out.append({
            "observations": data.observations, "actions": data.actions.astype(np.int64),
            "next_observations": data.next_observations, "terminals": data.terminations,
            "truncations": data.truncations, "rewards": np.asarray(data.rewards, np.float64),
            "episode_starts": data.episode_starts,
            "is_expert": np.arange(len(data)) < len(d_e),
            "eval_seeds": seeds, "eval_start_observations": starts_obs,
            "task": task, "env_id": s.env_id, "success": s.success, "seed": seed,
            "expert_episodes": n_ep, "eval_seed": eval_seed,
        })  # fmt: skip
    return out


def export(
    tasks: list[str], seeds: int, out: Path, counts: dict[str, tuple[int, ...]]
) -> list[Path]:
    """Every (task, seed, expert-episode count)'s batch as ``out/<task>-seed<S>-expert<N>.npz``
    (``counts``: per task, the counts instead of the quality benchmark's)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for task in tasks:
        for seed in range(seeds):
            for b in batches(task, seed, counts.get(task)):
                p = out / convert.file_name(task, seed, b["expert_episodes"])
                convert.save_batch(p, b)
                paths.append(p)
    return paths


def transitions(batch: dict[str, Any], expert_only: bool) -> Any:
    """An exported batch (or its ``D_E``) as :class:`lstdmu.Transitions`."""
    import lstdmu

    rows = batch["is_expert"] if expert_only else slice(None)
    return lstdmu.Transitions(
        observations=batch["observations"][rows], actions=batch["actions"][rows],
        next_observations=batch["next_observations"][rows],
        terminations=batch["terminals"][rows], truncations=batch["truncations"][rows],
        episode_starts=batch["episode_starts"][rows], rewards=batch["rewards"][rows],
    )  # fmt: skip


def lstdmu_rows(path: Path) -> list[dict[str, Any]]:
    """lstdmu's BC and its default method (``DEFAULT_METHOD``) on one exported file,
    with ``control.run``'s problem (features, gamma, ridge, LSPI, projection loop) and
    evaluation; rows in the quality benchmark's long form."""
    import time

    from benchmarks.quality import control
    from benchmarks.quality.methods import (
        _ESTIMATOR_DEFAULTS,
        DEFAULT_METHOD,
        behaviour_cloning,
        rows_for,
        rule_choices,
        run_loop,
        single,
    )
    from lstdmu.features import StateAction
    from lstdmu.irl import DEFAULT_ESTIMATOR, BatchProblem, make_estimator

    b = convert.load_batch(path)
    s = settings_of(b["task"])
    env = control.make_env(s)
    n_actions = int(env.action_space.n)
    d_e, data = transitions(b, True), transitions(b, False)
    phi = control.features(s, np.concatenate([data.observations, data.next_observations]), env)
    problem = BatchProblem(
        expert=d_e, data=data, phi=phi, psi_sa=StateAction(phi, n_actions), gamma=s.gamma,
        ridge=s.ridge, lspi_eps=s.lspi_eps, lspi_max_iter=s.lspi_max_iter,
    )  # fmt: skip
    choices, seconds = {}, {}
    t0 = time.perf_counter()
    choices["bc"] = single(behaviour_cloning(phi, d_e, n_actions))
    seconds["bc"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    est = make_estimator(
        DEFAULT_ESTIMATOR, phi=phi, psi_sa=problem.psi_sa, gamma=s.gamma, data=data,
        ridge=s.ridge, truncation_as_terminal=problem.truncation_as_terminal,
        **_ESTIMATOR_DEFAULTS.get(DEFAULT_ESTIMATOR, {}),
    )  # fmt: skip
    res = run_loop(problem, est, irl_eps=s.irl_eps, irl_max_iter=s.irl_max_iter)
    choices[DEFAULT_METHOD] = rule_choices(res, DEFAULT_ESTIMATOR)[DEFAULT_METHOD]
    seconds[DEFAULT_METHOD.rsplit(":", 1)[0]] = time.perf_counter() - t0
    ev = control.episode_evaluator(s, b["eval_seed"])
    return rows_for(b["task"], f"expert_episodes={b['expert_episodes']}", b["seed"], choices,
                    ev, seconds=seconds)  # fmt: skip
