"""Running a policy in a Gymnasium environment: :func:`evaluate` and :func:`compare`.

Episode ``i`` of an evaluation is reset with a seed derived from ``(seed, i)``
alone (:func:`episode_seeds`), and a stochastic policy (or a mixture's draw of
its component) acts on a generator derived from ``(seed, i)`` too. So every
policy evaluated with one ``seed`` meets the same start states and the same
environment noise streams, an evaluation on a vector environment gives the same
episodes as on one environment, and the same call gives the same result.

The result, :class:`Evaluation`, keeps every episode's return, length and how it
ended; its summaries (mean, standard deviation, a seeded 95% bootstrap
confidence interval of the mean, min, max, shares of terminated and truncated
episodes) are properties. :func:`save_results` writes evaluations as JSON plus a
CSV of episodes beside it; :func:`load_results` reads the JSON back.
"""

from __future__ import annotations

import csv
import functools
import json
import operator
import os
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._json import read_json
from ..errors import DataError
from ..policies.base import Actor, MixturePolicy, check_fits, policy_name

__all__ = [
    "Evaluation",
    "check_policy",
    "compare",
    "episode_seeds",
    "evaluate",
    "load_results",
    "resolve_policy",
    "save_results",
]

_FORMAT = "lstdmu.interaction.evaluation"
_VERSION = 1
_CSV_COLUMNS = (
    "policy", "episode", "reset_seed", "return", "length", "terminated", "truncated", "component",
)  # fmt: skip


# ------------------------------------------------------------------ seeds
def _check_seed(seed: Any) -> int:
    try:
        s = operator.index(seed)
    except TypeError:
        raise DataError(f"seed: expected a non-negative integer, got {seed!r}") from None
    if isinstance(seed, bool) or s < 0:
        raise DataError(f"seed: expected a non-negative integer, got {seed!r}")
    return s


def episode_seeds(seed: int, n_episodes: int) -> np.ndarray:
    """Reset seed of each episode, ``(n_episodes,)`` int64 in ``[0, 2^32)``.

    Episode ``i`` gets the first word of ``SeedSequence(seed, spawn_key=(i, 0))``:
    it depends on ``seed`` and ``i`` only, not on how many episodes are run.
    """
    s = _check_seed(seed)
    return np.array(
        [
            np.random.SeedSequence(s, spawn_key=(i, 0)).generate_state(1)[0]
            for i in range(n_episodes)
        ],
        dtype=np.int64,
    )


def _episode_rng(seed: int, i: int) -> np.random.Generator:
    """The policy's generator in episode ``i`` (stochastic actions, a mixture's draw)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(i, 1)))


# ------------------------------------------------------------------ result
@dataclass(frozen=True, eq=False)
class Evaluation:
    """Outcome of :func:`evaluate`: one entry per episode, summaries as properties.

    Attributes
    ----------
    returns : ndarray (n,) float64
        ``sum_t gamma^t r_t`` of each episode (``gamma = 1``: the plain sum).
    lengths : ndarray (n,) int64
        Steps taken.
    terminated, truncated : ndarray (n,) bool
        How each episode ended, as the environment reported it (an episode cut
        by ``max_steps`` counts as truncated).
    reset_seeds : ndarray (n,) int64
        The seed each episode was reset with (:func:`episode_seeds`).
    seed : int
        The evaluation's seed (it also seeds the bootstrap).
    gamma : float
    components : ndarray (n,) int64 or None
        A mixture's component of each episode.
    policy, env : str
        Names, for reports.
    """

    returns: np.ndarray
    lengths: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    reset_seeds: np.ndarray
    seed: int
    gamma: float = 1.0
    components: np.ndarray | None = None
    policy: str = ""
    env: str = ""

    def __post_init__(self) -> None:
        dtypes = {
            "returns": np.float64,
            "lengths": np.int64,
            "terminated": bool,
            "truncated": bool,
            "reset_seeds": np.int64,
            "components": np.int64,
        }
        n = np.shape(self.returns)[0] if np.ndim(self.returns) == 1 else -1
        for name, dtype in dtypes.items():
            value = getattr(self, name)
            if value is None and name == "components":
                continue
            shape = np.shape(value)
            if shape != (max(n, 0),) or n < 1:
                raise DataError(
                    f"Evaluation: expected {name} of shape (n,) with n >= 1 episodes"
                    + (f" (n = {n})" if n >= 1 else "")
                    + f", got {shape}"
                )
            object.__setattr__(self, name, np.asarray(value, dtype=dtype))

    @property
    def n_episodes(self) -> int:
        return len(self.returns)

    @property
    def mean(self) -> float:
        return float(np.mean(self.returns))

    @property
    def std(self) -> float:
        """Sample standard deviation of the returns (``ddof=1``; 0 for one episode)."""
        return float(np.std(self.returns, ddof=1)) if self.n_episodes > 1 else 0.0

    @functools.cached_property
    def ci(self) -> tuple[float, float]:
        """95% bootstrap confidence interval of the mean return.

        ``scipy.stats.bootstrap`` (BCa, 9999 resamples, seeded from ``seed``; the
        percentile interval where BCa is undefined); ``(mean, mean)`` when all
        returns are equal.
        """
        from scipy import stats

        r = np.asarray(self.returns, dtype=np.float64)
        if np.all(r == r[0]):
            return (self.mean, self.mean)
        for method in ("BCa", "percentile"):
            rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(0, 2)))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # BCa's degenerate-data warning: fall back
                res = stats.bootstrap((r,), np.mean, method=method, rng=rng)
            lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
            if np.isfinite(lo) and np.isfinite(hi):
                return (lo, hi)
        return (self.mean, self.mean)  # pragma: no cover - percentile is always finite

    @property
    def min(self) -> float:
        return float(np.min(self.returns))

    @property
    def max(self) -> float:
        return float(np.max(self.returns))

    @property
    def mean_length(self) -> float:
        return float(np.mean(self.lengths))

    @property
    def share_terminated(self) -> float:
        """Share of episodes that terminated."""
        return float(np.mean(self.terminated))

    @property
    def share_truncated(self) -> float:
        """Share of episodes truncated and not terminated (the two shares sum to 1)."""
        return float(np.mean(self.truncated & ~self.terminated))

    def to_dict(self) -> dict[str, Any]:
        """Summaries and every episode, JSON-serialisable; :meth:`from_dict` reads it back."""
        lo, hi = self.ci
        return {
            "policy": self.policy,
            "env": self.env,
            "n_episodes": self.n_episodes,
            "seed": int(self.seed),
            "gamma": float(self.gamma),
            "mean": self.mean,
            "std": self.std,
            "ci_low": lo,
            "ci_high": hi,
            "min": self.min,
            "max": self.max,
            "mean_length": self.mean_length,
            "share_terminated": self.share_terminated,
            "share_truncated": self.share_truncated,
            "returns": [float(x) for x in self.returns],
            "lengths": [int(x) for x in self.lengths],
            "terminated": [bool(x) for x in self.terminated],
            "truncated": [bool(x) for x in self.truncated],
            "reset_seeds": [int(x) for x in self.reset_seeds],
            "components": None if self.components is None else [int(c) for c in self.components],
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Evaluation:
        """Rebuild from :meth:`to_dict` (the summaries are recomputed, not read)."""
        try:
            comps = d.get("components")
            return cls(
                returns=np.asarray(d["returns"], dtype=np.float64),
                lengths=np.asarray(d["lengths"], dtype=np.int64),
                terminated=np.asarray(d["terminated"], dtype=bool),
                truncated=np.asarray(d["truncated"], dtype=bool),
                reset_seeds=np.asarray(d["reset_seeds"], dtype=np.int64),
                seed=_check_seed(d["seed"]),
                gamma=float(d.get("gamma", 1.0)),
                components=None if comps is None else np.asarray(comps, dtype=np.int64),
                policy=str(d.get("policy", "")),
                env=str(d.get("env", "")),
            )
        except KeyError as exc:
            raise DataError(f"Evaluation: expected a field {exc}, got none") from None
        except (TypeError, ValueError) as exc:
            if isinstance(exc, DataError):
                raise
            raise DataError(f"Evaluation: expected lists of numbers ({exc})") from exc

    def __repr__(self) -> str:
        lo, hi = self.ci
        return (
            f"Evaluation({self.policy or 'policy'} on {self.env or 'env'}: {self.n_episodes} "
            f"episodes, mean {self.mean:.4g} [{lo:.4g}, {hi:.4g}], "
            f"{100 * self.share_terminated:.0f}% terminated)"
        )


# ------------------------------------------------------------------ inputs
def resolve_policy(policy: Any) -> Any:
    """``"random"``, a policy object or callable as is; a path: the policy saved there."""
    if isinstance(policy, str) and policy == "random":
        return policy
    if isinstance(policy, str | os.PathLike):
        from ..policies.serialize import load_policy

        try:
            return load_policy(policy)
        except OSError as exc:
            raise DataError(
                f"policy: expected a policy file written by lstdmu.policies.serialize.save_policy, "
                f"could not read {exc.filename or policy} ({exc.strerror or exc})"
            ) from exc
    return policy


def _label(policy: Any) -> str:
    if isinstance(policy, str | os.PathLike) and policy != "random":
        p = Path(policy)
        return p.stem if p.suffix == ".json" else p.name
    return policy if isinstance(policy, str) else policy_name(policy)


def _resolve_env(env: Any) -> tuple[Any, bool]:
    """``(environment, made_here)``; an id is made with ``gymnasium.make``."""
    import gymnasium as gym

    if not isinstance(env, str):
        if not callable(getattr(env, "step", None)) or not callable(getattr(env, "reset", None)):
            raise DataError(
                f"env: expected a Gymnasium environment, vector environment or id, got "
                f"{type(env).__name__}"
            )
        return env, False
    try:
        return gym.make(env), True
    except gym.error.Error as exc:
        raise DataError(f"env: expected a registered Gymnasium id, got {env!r} ({exc})") from None
    except ImportError as exc:
        raise DataError(f"env: {env!r} needs a package that is not installed ({exc})") from None


def _env_label(env: Any) -> str:
    spec = getattr(env, "spec", None)
    return getattr(spec, "id", None) or type(getattr(env, "unwrapped", env)).__name__


def _spaces(env: Any) -> tuple[Any, Any, bool]:
    """``(observation_space, action_space, is_vector)`` of one sub-environment."""
    import gymnasium as gym

    if isinstance(env, gym.vector.VectorEnv):
        obs_space, act_space, vector = env.single_observation_space, env.single_action_space, True
    else:
        obs_space, act_space, vector = env.observation_space, env.action_space, False
    if not isinstance(act_space, gym.spaces.Discrete):
        raise DataError(f"env: expected a Discrete action space, got {act_space}")
    return obs_space, act_space, vector


def _first_observation(env: Any, seed: int, vector: bool) -> np.ndarray:
    obs, _ = env.reset(seed=int(episode_seeds(seed, 1)[0]))
    obs = np.asarray(obs)
    return obs[:1] if vector else obs[None]


def _positive_int(value: Any, what: str) -> int:
    try:
        v = operator.index(value)
    except TypeError:
        v = 0
    if isinstance(value, bool) or v < 1:
        raise DataError(f"{what}: expected a positive integer, got {value!r}")
    return v


@dataclass(frozen=True)
class _Prepared:
    policy: Any
    actor: Actor
    vector: bool


def _prepare(policy: Any, env: Any, seed: int) -> _Prepared:
    """Checks of :func:`check_policy`; the actor keeps what its probe decided."""
    policy = resolve_policy(policy)
    obs_space, act_space, vector = _spaces(env)
    check_fits(policy, obs_space, act_space)
    actor = Actor(policy, int(act_space.n))
    if actor.kind == "bank":
        raise DataError(
            f"{actor.name}: expected one policy, got a bank of {len(policy.components)}: "
            "evaluate its components (compare)"
        )
    # one call on one observation (each component of a mixture): outputs are checked
    obs = _first_observation(env, seed, vector)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0, 3)))
    if actor.kind == "mixture":
        for c in range(len(actor.components)):
            actor(obs, rng, np.array([c]))
    else:
        actor(obs, rng)
    return _Prepared(policy, actor, vector)


def check_policy(policy: Any, env: Any, seed: int = 0) -> None:
    """:class:`DataError` unless ``policy`` can act in ``env`` (checked before any episode).

    The policy's own description first (observation shape, states, action count
    against the spaces: :func:`lstdmu.policies.check_fits`), then one call on a
    reset observation (on each component of a mixture), which also settles how
    a plain callable is called (:class:`lstdmu.policies.Actor`). Resetting here
    does not change an evaluation: every episode is reset with its own seed.
    """
    seed = _check_seed(seed)
    env, made = _resolve_env(env)
    try:
        _prepare(policy, env, seed)
    finally:
        if made:
            env.close()


# ------------------------------------------------------------------ running
def _check_run(n_episodes: Any, seed: Any, gamma: Any, max_steps: Any) -> tuple[int, int]:
    n = _positive_int(n_episodes, "n_episodes")
    seed = _check_seed(seed)
    if not 0.0 <= float(gamma) <= 1.0:
        raise DataError(f"gamma: expected a discount in [0, 1], got {gamma}")
    if max_steps is not None:
        _positive_int(max_steps, "max_steps")
    return n, seed


def evaluate(
    policy: Any,
    env: Any,
    n_episodes: int,
    seed: int,
    *,
    gamma: float = 1.0,
    max_steps: int | None = None,
    name: str | None = None,
    progress: Callable[[int], None] | None = None,
) -> Evaluation:
    """Run ``policy`` for ``n_episodes`` episodes of ``env`` with seeded resets.

    Parameters
    ----------
    policy : policy, path, callable or "random"
        Any policy of :mod:`lstdmu.policies` (a ``MixturePolicy`` draws one
        component per episode), the path of one saved by
        :func:`lstdmu.policies.serialize.save_policy`, a plain callable of one Gymnasium
        observation (``obs -> int``) or of a batch (``(m, *obs_shape) -> (m,)``),
        or ``"random"`` (uniform actions).
    env : gymnasium.Env, gymnasium.vector.VectorEnv or str
        Discrete actions. An id is made (and closed) here. A vector environment
        runs ``num_envs`` episodes at a time. A ``SyncVectorEnv`` or
        ``AsyncVectorEnv`` (``gym.make_vec(id, k, vectorization_mode="sync")``)
        resets each sub-environment with its next episode's seed as soon as one
        ends (any autoreset mode), so its episodes are those of one environment.
        A native vector env (``make_vec``'s default for e.g. CartPole) takes one
        seed per batch: it runs in waves of ``num_envs`` episodes, each wave reset
        with one seed; results are then the same for every policy and for the
        same ``seed`` and ``num_envs``, but not those of one environment.
    n_episodes : int >= 1
    seed : int >= 0
        Episode ``i`` is reset with ``episode_seeds(seed, n)[i]``; stochastic
        actions and a mixture's draw use a generator of ``(seed, i)``.
    gamma : float in [0, 1]
        Discount of the returns (1: the sum of rewards).
    max_steps : int, optional
        Cut an episode after this many steps (it then counts as truncated).
        Without it episodes end when the environment says so: an environment
        without a time limit and a policy that never terminates do not stop.
    name : str, optional
        The policy's name in the result (default: from the path or its repr).
    progress : callable, optional
        Called with 1 each time an episode ends.

    Returns
    -------
    Evaluation

    The policy is checked against the spaces and called once on a reset
    observation before any episode (:func:`check_policy`).
    """
    n, seed = _check_run(n_episodes, seed, gamma, max_steps)
    label = name if name is not None else _label(policy)
    env, made = _resolve_env(env)
    try:
        prepared = _prepare(policy, env, seed)
        return _evaluate(prepared, env, n, seed, float(gamma), max_steps, label, progress)
    finally:
        if made:
            env.close()


def _evaluate(prepared, env, n, seed, gamma, max_steps, label, progress) -> Evaluation:
    run = _run_vector if prepared.vector else _run_single
    out = run(env, prepared.policy, prepared.actor, n, seed, gamma, max_steps, progress)
    return Evaluation(**out, seed=seed, gamma=gamma, policy=label, env=_env_label(env))


def compare(
    policies: Mapping[str, Any],
    env: Any,
    n_episodes: int,
    seed: int,
    *,
    gamma: float = 1.0,
    max_steps: int | None = None,
    progress: Callable[[int], None] | None = None,
) -> dict[str, Evaluation]:
    """:func:`evaluate` each of ``policies`` (name -> policy) with the same seed.

    All are checked first (:func:`check_policy`), so a misfit is reported before
    any episode runs; then each meets the same start states (the same reset
    seeds) and the same environment noise streams.
    """
    if not policies:
        raise DataError("compare: expected at least one policy, got none")
    n, seed = _check_run(n_episodes, seed, gamma, max_steps)
    env, made = _resolve_env(env)
    try:
        prepared = {str(k): _prepare(p, env, seed) for k, p in policies.items()}
        return {
            k: _evaluate(p, env, n, seed, float(gamma), max_steps, k, progress)
            for k, p in prepared.items()
        }
    finally:
        if made:
            env.close()


def _component(policy: Any, rng: np.random.Generator) -> int | None:
    return int(policy.draw(1, rng)[0]) if isinstance(policy, MixturePolicy) else None


def _result(returns, lengths, terminated, truncated, seeds, comps) -> dict[str, Any]:
    return {
        "returns": returns,
        "lengths": lengths,
        "terminated": terminated,
        "truncated": truncated,
        "reset_seeds": seeds,
        "components": None if comps is None else np.asarray(comps, dtype=np.int64),
    }


def _run_single(env, policy, actor, n, seed, gamma, max_steps, progress) -> dict[str, Any]:
    offset = int(env.action_space.start)
    seeds = episode_seeds(seed, n)
    returns, lengths = np.zeros(n), np.zeros(n, dtype=np.int64)
    terminated, truncated = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
    comps: list[int] | None = [] if isinstance(policy, MixturePolicy) else None
    for i in range(n):
        rng = _episode_rng(seed, i)
        comp = _component(policy, rng)
        if comps is not None:
            comps.append(comp)
        group = None if comp is None else np.array([comp])
        obs, _ = env.reset(seed=int(seeds[i]))
        ret, discount, t = 0.0, 1.0, 0
        while True:
            a = int(actor(np.asarray(obs)[None], rng, group)[0])
            obs, r, term, trunc, _ = env.step(a + offset)
            ret += discount * float(r)
            discount *= gamma
            t += 1
            cut = max_steps is not None and t >= max_steps
            if term or trunc or cut:
                break
        returns[i], lengths[i], terminated[i] = ret, t, bool(term)
        truncated[i] = bool(trunc) or (cut and not term)
        if progress is not None:
            progress(1)
    return _result(returns, lengths, terminated, truncated, seeds, comps)


def _per_env_resets(envs: Any) -> bool:
    """Whether ``envs`` resets chosen sub-environments with their own seeds (``reset_mask``)."""
    from gymnasium.vector import AsyncVectorEnv, SyncVectorEnv

    return isinstance(getattr(envs, "unwrapped", envs), SyncVectorEnv | AsyncVectorEnv)


def _run_vector(envs, policy, actor, n, seed, gamma, max_steps, progress) -> dict[str, Any]:
    """Sync/Async vector envs: each sub-environment, when its episode ends, is reset with
    the next episode's seed. Other (native) vector envs take one seed for the batch: they
    run in waves of ``num_envs`` episodes, wave ``w`` reset with ``episode_seeds[w * k]``
    (recorded as each of its episodes' reset seed), finished sub-environments idling."""
    waves = not _per_env_resets(envs)
    k = int(envs.num_envs)
    offset = int(envs.single_action_space.start)
    seeds = episode_seeds(seed, n)
    returns, lengths = np.zeros(n), np.zeros(n, dtype=np.int64)
    terminated, truncated = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
    mixture = isinstance(policy, MixturePolicy)
    comps = np.zeros(n, dtype=np.int64)
    slot = np.full(k, -1)  # the episode each sub-environment runs (-1: idle)
    rngs: dict[int, np.random.Generator] = {}
    discount = np.ones(n)

    def start(j: int, i: int) -> int:
        slot[j] = i
        rngs[i] = _episode_rng(seed, i)
        c = _component(policy, rngs[i])
        comps[i] = 0 if c is None else c
        return int(seeds[i])

    def wave() -> np.ndarray:
        """Waves: reset the whole batch with its first episode's seed."""
        nonlocal upcoming
        m = min(k, n - upcoming)
        wave_seed = int(seeds[upcoming])
        for j in range(m):
            start(j, upcoming + j)
            seeds[upcoming + j] = wave_seed
        upcoming += m
        return np.array(envs.reset(seed=wave_seed)[0])

    upcoming = 0
    if waves:
        obs = wave()
    else:
        first = min(k, n)
        obs, _ = envs.reset(seed=[start(j, j) if j < first else None for j in range(k)])
        obs = np.array(obs)
        upcoming = first
    while np.any(slot >= 0):
        live = np.flatnonzero(slot >= 0)
        eps = slot[live]
        actions = np.zeros(k, dtype=np.int64)  # idle sub-environments: any valid action
        groups = comps[eps] if mixture else None
        if actor.uses_rng:  # each episode draws from its own generator
            for j, i in zip(live, eps, strict=True):
                g = None if groups is None else comps[i : i + 1]
                actions[j] = actor(obs[j : j + 1], rngs[i], g)[0]
        else:
            actions[live] = actor(obs[live], None, groups)
        nxt, rew, term, trunc, _ = envs.step(actions + offset)
        nxt = np.array(nxt)
        term, trunc = np.asarray(term, dtype=bool), np.asarray(trunc, dtype=bool)
        returns[eps] += discount[eps] * np.asarray(rew, dtype=np.float64)[live]
        discount[eps] *= gamma
        lengths[eps] += 1
        cut = np.zeros(k, dtype=bool)
        if max_steps is not None:
            cut[live] = lengths[eps] >= max_steps
        done = np.zeros(k, dtype=bool)
        done[live] = term[live] | trunc[live] | cut[live]
        seeds_now: list[int | None] = [None] * k
        for j in np.flatnonzero(done):
            i = slot[j]
            terminated[i] = term[j]
            truncated[i] = trunc[j] or (cut[j] and not term[j])
            rngs.pop(int(i))
            slot[j] = -1
            if progress is not None:
                progress(1)
            if upcoming < n and not waves:
                seeds_now[j] = start(j, upcoming)
                upcoming += 1
        obs = nxt
        if waves:
            if not np.any(slot >= 0) and upcoming < n:
                obs = wave()
            continue
        # reset every sub-environment whose episode ended (idle ones too), whatever the
        # autoreset mode: a new episode starts from its own seed, an idle one stays valid
        reset = done | term | trunc
        if reset.any() and np.any(slot >= 0):
            fresh, _ = envs.reset(seed=seeds_now, options={"reset_mask": reset})
            obs[reset] = np.asarray(fresh)[reset]
    return _result(returns, lengths, terminated, truncated, seeds, comps if mixture else None)


# ------------------------------------------------------------------ files
def save_results(results: Mapping[str, Evaluation], path: str | os.PathLike) -> tuple[Path, Path]:
    """Write ``results`` to ``path`` (JSON) and the episodes to a CSV beside it.

    The JSON holds every evaluation's :meth:`Evaluation.to_dict` under its name;
    the CSV (``path`` with suffix ``.csv``) one row per episode: policy,
    episode, reset_seed, return, length, terminated, truncated, component. Both
    are written atomically. Returns ``(json_path, csv_path)``.
    """
    from .._atomic import atomic_open

    json_path = Path(path)
    csv_path = json_path.with_suffix(".csv")
    if csv_path == json_path:
        raise DataError(f"save_results: expected a .json path, got {json_path}")
    doc = {
        "format": _FORMAT,
        "version": _VERSION,
        "results": {name: ev.to_dict() for name, ev in results.items()},
    }
    with atomic_open(json_path, "w") as fh:
        fh.write(json.dumps(doc, indent=2) + "\n")
    with atomic_open(csv_path, "w") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(_CSV_COLUMNS)
        for name, ev in results.items():
            for i in range(ev.n_episodes):
                comp = "" if ev.components is None else int(ev.components[i])
                w.writerow([
                    name, i, int(ev.reset_seeds[i]), repr(float(ev.returns[i])),
                    int(ev.lengths[i]), int(ev.terminated[i]), int(ev.truncated[i]), comp,
                ])  # fmt: skip
    return json_path, csv_path


def load_results(path: str | os.PathLike) -> dict[str, Evaluation]:
    """Read the JSON written by :func:`save_results`."""
    p = Path(path)
    try:
        doc = read_json(p)  # bounded nesting and size
    except DataError as exc:
        why = str(exc).removeprefix(f"{p}: ")
        raise DataError(f"{p}: expected a JSON document, could not parse it ({why})") from None
    if not isinstance(doc, dict) or doc.get("format") != _FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise DataError(f"{p}: expected format {_FORMAT!r}, got {got!r}")
    if doc.get("version") != _VERSION:
        raise DataError(f"{p}: expected format version {_VERSION}, got {doc.get('version')!r}")
    results = doc.get("results")
    if not isinstance(results, dict):
        raise DataError(f"{p}: field 'results': expected an object, got {type(results).__name__}")
    return {name: Evaluation.from_dict(d) for name, d in results.items()}
