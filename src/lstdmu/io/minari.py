"""Local Minari datasets in and out (extra ``lstd-mu[minari]``; never downloads).

A Minari episode of ``T`` steps holds ``T + 1`` observations, ``T`` actions,
rewards, terminations and truncations. Its transition ``t`` is
``(obs[t], act[t], obs[t + 1])`` with the flags of step ``t`` exactly as recorded;
the last observation becomes the last ``next_observation``; every episode starts
an episode. Writing does the reverse, episodes cut at ``episode_starts``, so the
round trip ``Transitions -> Minari -> Transitions`` is exact, including an episode
cut neither terminated nor truncated (Minari stores the flags as they are).

What Minari has no field for goes into the dataset metadata key ``"lstdmu"``:
whether rewards were recorded (if not, zeros are stored and read back as
``None``) and whether sample weights are stored; the weights are the per-step
info ``lstdmu_weight`` (the weight of transition ``t`` at index ``t``, a 0 pad at
index ``T``).

Reading never builds an environment: the observation and action spaces come from
the ``observation_space`` / ``action_space`` stored in the dataset's
``metadata.json`` (Minari writes both). A dataset without them is refused, since
Minari would otherwise rebuild the environment its ``env_spec`` names (an entry
point is any importable callable: a data file must not run code).
"""

from __future__ import annotations

import shutil
import warnings
from typing import Any

import numpy as np

from .._json import loads_limited, read_json
from ..data import Transitions
from ..errors import DataError
from ..registry import register
from ._common import build, check_continuous, episode_bounds, joined
from .reader import Reader

__all__ = ["MinariReader", "from_minari", "to_minari"]

_WEIGHT_INFO = "lstdmu_weight"
_META_KEY = "lstdmu"


def _minari() -> Any:
    try:
        import minari
    except ImportError as exc:  # pragma: no cover - the extra is installed in the test env
        raise ImportError(
            "Minari support needs the optional dependencies: pip install 'lstd-mu[minari]'"
        ) from exc
    return minari


def _space_offset(space: Any, what: str, source: str, allowed: tuple[type, ...]) -> int:
    import gymnasium as gym

    if not isinstance(space, allowed):
        names = " or ".join(c.__name__ for c in allowed)
        raise DataError(f"{source}: {what}: expected a {names} space, got {space}")
    return int(space.start) if isinstance(space, gym.spaces.Discrete) else 0


_SPACE_KEYS = ("observation_space", "action_space")


def _checked_space(raw: Any, key: str, source: str) -> Any:
    """A Discrete or Box space from its stored JSON text, sizes checked before building it."""
    from minari.serialization import deserialize_space

    if not isinstance(raw, str):
        raise DataError(
            f"{source}: metadata.json: {key}: expected a serialised space (a JSON string), "
            f"got {type(raw).__name__}"
        )
    doc = loads_limited(raw, f"{source}: metadata.json: {key}")
    kind = doc.get("type") if isinstance(doc, dict) else None
    if kind not in ("Box", "Discrete"):
        raise DataError(f"{source}: {key}: expected a Box or Discrete space, got {kind!r}")
    if kind == "Box":
        shape = doc.get("shape")
        if not (isinstance(shape, list) and all(type(d) is int and d >= 0 for d in shape)):
            raise DataError(f"{source}: {key}: shape: expected a list of sizes, got {shape!r}")
        size = int(np.prod(shape, dtype=object))
        for bound in ("low", "high"):
            n = np.asarray(doc.get(bound), dtype=object).size
            if n != size:  # Minari stores every bound: the JSON text bounds the space's size
                raise DataError(
                    f"{source}: {key}: {bound}: expected {size} values for shape "
                    f"{tuple(shape)}, got {n}"
                )
    try:
        return deserialize_space(doc)
    except (AssertionError, KeyError, TypeError, ValueError) as exc:
        raise DataError(f"{source}: {key}: expected a valid {kind} space, got {exc!r}") from None


def _load_local(dataset_id: str) -> Any:
    """A local dataset, built from its stored spaces (never through ``gym.make``)."""
    minari = _minari()
    from minari.dataset._storages import get_minari_storage
    from minari.storage.datasets_root_dir import get_dataset_path

    source = f"minari dataset {dataset_id!r}"
    data_path = get_dataset_path(dataset_id) / "data"
    meta_path = data_path / "metadata.json"
    if not meta_path.exists():
        raise FileNotFoundError(f"{source}: not found locally at {data_path.parent}")
    meta = read_json(meta_path, f"{source}: metadata.json")
    if not isinstance(meta, dict):
        raise DataError(
            f"{source}: metadata.json: expected a JSON object, got {type(meta).__name__}"
        )
    missing = [k for k in _SPACE_KEYS if k not in meta]
    if missing:
        raise DataError(
            f"{source}: metadata.json: expected the stored {' and '.join(missing)}, got none; "
            "lstdmu does not build the environment a dataset names (its env_spec) to find them"
        )
    obs_space, act_space = (_checked_space(meta[k], k, source) for k in _SPACE_KEYS)
    try:
        storage = get_minari_storage(meta.get("data_format"))(
            data_path, obs_space, act_space, jpeg_encoding=bool(meta.get("jpeg_encoding", True))
        )
        # MinariDataset parses env_spec (EnvSpec.from_json builds no environment).
        return minari.MinariDataset(storage)
    except (AssertionError, KeyError, TypeError, ValueError) as exc:
        raise DataError(f"{source}: expected a readable Minari dataset, got {exc!r}") from None


def from_minari(
    dataset: Any, *, episode_indices: Any = None, include_rewards: bool = True
) -> Transitions:
    """Transitions of a local Minari dataset, episode structure and flags as recorded.

    Parameters
    ----------
    dataset : minari.MinariDataset or str
        A dataset or the id of a local one (``MINARI_DATASETS_PATH``, default
        ``~/.minari/datasets``); nothing is downloaded, and a local one is opened
        with its stored spaces, never by building its environment.
    episode_indices : sequence of int, optional
        Only these episodes (default: all, in storage order).
    include_rewards : bool
        Keep the recorded rewards (``None`` if the dataset was written by
        :func:`to_minari` from transitions without rewards).

    Raises
    ------
    DataError
        For a non-Discrete action space, an observation space other than Box or
        Discrete, an episode with no transitions, or inconsistent episode arrays.
    """
    import gymnasium as gym

    if isinstance(dataset, str):
        dataset = _load_local(dataset)
    source = f"minari dataset {dataset.spec.dataset_id!r}"
    offset = _space_offset(dataset.action_space, "action space", source, (gym.spaces.Discrete,))
    obs_space = dataset.observation_space
    _space_offset(obs_space, "observation space", source, (gym.spaces.Box, gym.spaces.Discrete))
    meta = dataset.storage.metadata.get(_META_KEY) or {}
    has_rewards = include_rewards and bool(meta.get("rewards", True))
    has_weights = bool(meta.get("weights", False))
    cols: dict[str, list[np.ndarray]] = {
        k: []
        for k in (
            "observations",
            "actions",
            "next_observations",
            "terminations",
            "truncations",
            "episode_starts",
            "rewards",
            "weights",
        )
    }
    episodes = dataset.iterate_episodes(episode_indices)
    for ep in episodes:
        n = len(ep)
        where = f"{source}, episode {ep.id}"
        if n == 0:
            raise DataError(f"{where}: expected at least one transition, got an empty episode")
        obs = np.asarray(ep.observations)
        if len(obs) != n + 1:
            raise DataError(f"{where}: expected {n + 1} observations for {n} steps, got {len(obs)}")
        for name in ("actions", "terminations", "truncations", "rewards"):
            if len(np.asarray(getattr(ep, name))) != n:
                raise DataError(
                    f"{where}: {name}: expected {n} values, got {len(getattr(ep, name))}"
                )
        cols["observations"].append(obs[:-1])
        cols["next_observations"].append(obs[1:])
        cols["actions"].append(np.asarray(ep.actions).reshape(n) - offset)
        cols["terminations"].append(np.asarray(ep.terminations, dtype=bool))
        cols["truncations"].append(np.asarray(ep.truncations, dtype=bool))
        starts = np.zeros(n, dtype=bool)
        starts[0] = True
        cols["episode_starts"].append(starts)
        cols["rewards"].append(np.asarray(ep.rewards, dtype=np.float64))
        if has_weights:
            w = np.asarray(ep.infos.get(_WEIGHT_INFO, ()), dtype=np.float64)
            if len(w) != n + 1:
                raise DataError(
                    f"{where}: info {_WEIGHT_INFO}: expected {n + 1} values, got {len(w)}"
                )
            cols["weights"].append(w[:n])
    if not cols["actions"]:
        raise DataError(f"{source}: expected at least one episode, got an empty dataset")
    fields = {k: np.concatenate(v) for k, v in cols.items() if v}
    if not has_rewards:
        fields.pop("rewards")
    return build(source, fields)


def _infer_spaces(t: Transitions, n_actions: int | None) -> tuple[Any, Any]:
    import gymnasium as gym

    obs = t.observations
    if t.obs_shape == () and obs.dtype.kind in "iu":
        lo = min(int(obs.min()), int(t.next_observations.min()))
        hi = max(int(obs.max()), int(t.next_observations.max()))
        if lo < 0:
            raise DataError(
                f"to_minari: expected integer states >= 0 for a Discrete space, got {lo}; "
                "pass observation_space"
            )
        obs_space: Any = gym.spaces.Discrete(hi + 1)
    elif obs.dtype.kind == "f":
        obs_space = gym.spaces.Box(-np.inf, np.inf, t.obs_shape, obs.dtype)
    else:
        info = np.iinfo(obs.dtype)
        obs_space = gym.spaces.Box(info.min, info.max, t.obs_shape or (1,), obs.dtype)
    n = int(t.actions.max()) + 1 if n_actions is None else int(n_actions)
    return obs_space, gym.spaces.Discrete(n)


def _cast_to_space(arr: np.ndarray, space: Any, name: str) -> np.ndarray:
    dtype = np.dtype(space.dtype)
    if arr.dtype == dtype:
        return arr
    out = arr.astype(dtype)
    if not np.array_equal(out.astype(arr.dtype), arr):
        raise DataError(
            f"to_minari: {name}: expected values representable in the space's dtype {dtype}, "
            f"got {arr.dtype} values that change when cast"
        )
    return out


def to_minari(
    transitions: Transitions,
    dataset_id: str,
    *,
    env: Any = None,
    observation_space: Any = None,
    action_space: Any = None,
    n_actions: int | None = None,
    data_format: str = "arrow",
    **metadata: Any,
) -> Any:
    """Write transitions as a new local Minari dataset, one episode per ``episode_starts`` run.

    Parameters
    ----------
    transitions : Transitions
        Inside each episode, ``next_observations[t]`` must equal ``observations[t + 1]``.
    dataset_id : str
        ``(namespace/)(env_name/)name-vN``; it must not exist yet.
    env : str, gymnasium.Env or EnvSpec, optional
        The environment the data come from (its spec is stored; the lstdmu
        environments have string entry points, so theirs serialises).
    observation_space, action_space : gymnasium spaces, optional
        Default: those of ``env``, else inferred (integer states -> Discrete,
        floats -> unbounded Box, actions -> Discrete(``n_actions`` or max + 1)).
    data_format : "arrow" or "parquet"
        Minari's storage (``"hdf5"`` needs h5py, not installed by the extra).
    **metadata
        Passed to ``minari.create_dataset_from_buffers`` (``author``,
        ``description``, ``algorithm_name``, ...).

    Returns
    -------
    minari.MinariDataset
        If writing fails, the partial dataset folder is removed.
    """
    import gymnasium as gym

    minari = _minari()
    from minari.data_collector.episode_buffer import EpisodeBuffer
    from minari.storage.datasets_root_dir import get_dataset_path

    if not isinstance(transitions, Transitions):
        raise DataError(f"to_minari: expected Transitions, got {type(transitions).__name__}")
    check_continuous(transitions, "to_minari", "Minari")
    if env is not None and (observation_space is None or action_space is None):
        e = gym.make(env) if isinstance(env, str | gym.envs.registration.EnvSpec) else env
        observation_space = observation_space or e.observation_space
        action_space = action_space or e.action_space
    inferred = _infer_spaces(transitions, n_actions)
    observation_space = observation_space or inferred[0]
    action_space = action_space or inferred[1]
    offset = _space_offset(action_space, "action_space", "to_minari", (gym.spaces.Discrete,))
    _space_offset(
        observation_space, "observation_space", "to_minari", (gym.spaces.Box, gym.spaces.Discrete)
    )
    transitions.check_actions(int(action_space.n))
    obs = _cast_to_space(transitions.observations, observation_space, "observations")
    nxt = _cast_to_space(transitions.next_observations, observation_space, "next_observations")
    actions = transitions.actions + offset
    rewards = transitions.rewards if transitions.rewards is not None else np.zeros(len(obs))
    buffers = []
    for k, (lo, hi) in enumerate(episode_bounds(transitions)):
        infos = None
        if transitions.weights is not None:
            infos = {_WEIGHT_INFO: [*transitions.weights[lo:hi].tolist(), 0.0]}
        buffers.append(
            EpisodeBuffer(
                id=k,
                observations=np.concatenate([obs[lo:hi], nxt[hi - 1 : hi]]),
                actions=actions[lo:hi],
                rewards=rewards[lo:hi].tolist(),
                terminations=transitions.terminations[lo:hi].tolist(),
                truncations=transitions.truncations[lo:hi].tolist(),
                infos=infos,
            )
        )
    if get_dataset_path(dataset_id).exists():
        raise DataError(
            f"to_minari: expected a new dataset id, got {dataset_id!r}, which exists at "
            f"{get_dataset_path(dataset_id)}"
        )
    try:
        with warnings.catch_warnings():
            # Minari advises on every metadata field left out; they are the caller's choice.
            warnings.filterwarnings("ignore", message=r".*is set to None", category=UserWarning)
            warnings.filterwarnings("ignore", message=r"env_spec is None", category=UserWarning)
            dataset = minari.create_dataset_from_buffers(
                dataset_id,
                buffers,
                env=env,
                observation_space=observation_space,
                action_space=action_space,
                data_format=data_format,
                **metadata,
            )
            dataset.storage.update_metadata(
                {
                    _META_KEY: {
                        "format": 1,
                        "rewards": transitions.rewards is not None,
                        "weights": transitions.weights is not None,
                    }
                }
            )
    except BaseException:
        shutil.rmtree(get_dataset_path(dataset_id), ignore_errors=True)
        raise
    return dataset


@register("reader", "minari")
class MinariReader(Reader):
    """``minari:DATASET_ID``: a local Minari dataset, read whole (:func:`from_minari`)."""

    prefix = "minari:"
    what = "a local Minari dataset"

    def load(self) -> Transitions:
        return from_minari(self.source[len(self.prefix) :])

    def save(self, data: Any, **options: Any) -> Any:
        return to_minari(joined(data), self.source[len(self.prefix) :], **options)
