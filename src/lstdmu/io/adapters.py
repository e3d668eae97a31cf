"""Other libraries' data types, read by their fields (neither library is imported).

- ``imitation``: ``Trajectory`` / ``TrajectoryWithRew`` (``obs`` holds ``T + 1``
  observations, ``acts``, ``infos``, ``terminal``, optionally ``rews``) and the flat
  ``Transitions`` (``obs``, ``acts``, ``next_obs``, ``dones``, ``infos``, optionally
  ``rews``). ``terminal`` / ``dones`` become terminations, except where the step's
  info says ``"TimeLimit.truncated": True`` (Stable-Baselines' convention), which
  becomes a truncation. A trajectory with ``terminal=False`` (a fragment) ends
  neither terminated nor truncated.
- d3rlpy / D4RL flat arrays (``observations``, ``actions``, ``rewards``,
  ``terminals``, ``timeouts``), see :func:`from_d3rlpy`, and d3rlpy 2's
  ``dataset.episodes`` (``observations``, ``actions``, ``rewards``, ``terminated``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from ..data import Transitions, concatenate
from ..errors import DataError
from ._common import (
    build,
    check_continuous,
    check_transitions,
    episode_bounds,
    expected_n_actions,
    warn_no_terminal_info,
)

__all__ = ["ImitationTrajectory", "from_d3rlpy", "from_imitation", "to_imitation_trajectories"]

_TRUNCATED_INFO = "TimeLimit.truncated"


def _field(obj: Any, name: str, source: str, required: bool = True) -> Any:
    if isinstance(obj, Mapping):
        value = obj.get(name)
    else:
        value = getattr(obj, name, None)
    if value is None and required:
        raise DataError(f"{source}: expected a field {name!r}, got none")
    return value


def _array(value: Any, source: str, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged sequences, dict observations, ...
        raise DataError(f"{source}: {name}: expected an array, got {type(value).__name__}") from exc
    if arr.dtype == object or arr.dtype.kind not in "biuf":
        raise DataError(f"{source}: {name}: expected a numeric array, got dtype {arr.dtype}")
    return arr


def _actions(value: Any, n: int, source: str) -> np.ndarray:
    a = _array(value, source, "acts")
    if a.ndim == 2 and a.shape[1] == 1:  # (T, 1) as some libraries store discrete actions
        a = a[:, 0]
    if a.shape != (n,):
        raise DataError(f"{source}: acts: expected shape ({n},), got {a.shape}")
    if a.dtype.kind == "f" and np.all(np.isfinite(a)) and np.all(a == np.round(a)):
        a = a.astype(np.int64)  # integral floats: a common way to store discrete actions
    return a


def _truncated_flags(infos: Any, n: int) -> np.ndarray:
    out = np.zeros(n, dtype=bool)
    if infos is None:
        return out
    for i, info in enumerate(list(infos)[:n]):
        if isinstance(info, Mapping) and bool(info.get(_TRUNCATED_INFO, False)):
            out[i] = True
    return out


def _is_flat(obj: Any) -> bool:
    return all(_field(obj, k, "", required=False) is not None for k in ("next_obs", "dones"))


def _trajectory(traj: Any, source: str) -> dict[str, np.ndarray]:
    obs = _array(_field(traj, "obs", source), source, "obs")
    if obs.ndim == 0 or len(obs) < 1:
        raise DataError(f"{source}: obs: expected T + 1 >= 1 observations, got shape {obs.shape}")
    n = len(obs) - 1
    if n == 0:
        raise DataError(f"{source}: expected at least one transition, got an episode with none")
    acts = _actions(_field(traj, "acts", source), n, source)
    terminal = bool(_field(traj, "terminal", source, required=False) or False)
    trunc_last = bool(_truncated_flags(_field(traj, "infos", source, False), n)[-1])
    term = np.zeros(n, dtype=bool)
    trunc = np.zeros(n, dtype=bool)
    if terminal:
        (trunc if trunc_last else term)[-1] = True
    starts = np.zeros(n, dtype=bool)
    starts[0] = True
    out = {
        "observations": obs[:-1],
        "actions": acts,
        "next_observations": obs[1:],
        "terminations": term,
        "truncations": trunc,
        "episode_starts": starts,
    }
    rews = _field(traj, "rews", source, required=False)
    if rews is not None:
        out["rewards"] = _array(rews, source, "rews")
    return out


def from_imitation(
    data: Any, *, n_actions: int | None = None, action_space: Any = None, obs_shape: Any = None
) -> Transitions:
    """Transitions from ``imitation`` objects: trajectories or flat transitions.

    The objects are read by their fields (attributes or mapping keys), so
    ``imitation`` need not be installed. Rewards are kept only if every trajectory
    has ``rews``.
    """
    n_act = expected_n_actions(n_actions, action_space)
    if _is_flat(data):
        source = "imitation transitions"
        obs = _array(_field(data, "obs", source), source, "obs")
        n = len(obs) if obs.ndim else 0
        if n == 0:
            raise DataError(f"{source}: expected at least one transition, got an empty dataset")
        dones = _array(_field(data, "dones", source), source, "dones").reshape(-1).astype(bool)
        if dones.shape != (n,):
            raise DataError(f"{source}: dones: expected shape ({n},), got {dones.shape}")
        trunc = dones & _truncated_flags(_field(data, "infos", source, False), n)
        fields = {
            "observations": obs,
            "actions": _actions(_field(data, "acts", source), n, source),
            "next_observations": _array(_field(data, "next_obs", source), source, "next_obs"),
            "terminations": dones & ~trunc,
            "truncations": trunc,
        }
        rews = _field(data, "rews", source, required=False)
        if rews is not None:
            fields["rewards"] = _array(rews, source, "rews")
        t = build(source, fields)
        return check_transitions(t, source, n_actions=n_act, obs_shape=obs_shape)
    trajs = [data] if _field(data, "obs", "", required=False) is not None else list(data)
    if not trajs:
        raise DataError("imitation trajectories: expected at least one trajectory, got none")
    parts = [_trajectory(tr, f"imitation trajectory {i}") for i, tr in enumerate(trajs)]
    keep_rewards = all("rewards" in p for p in parts)
    built = []
    for i, p in enumerate(parts):
        if not keep_rewards:
            p.pop("rewards", None)
        built.append(build(f"imitation trajectory {i}", p))
    source = "imitation trajectories"
    try:
        t = concatenate(built)
    except DataError as exc:
        raise DataError(f"{source}: {exc}") from None
    return check_transitions(t, source, n_actions=n_act, obs_shape=obs_shape)


@dataclass(frozen=True, eq=False)
class ImitationTrajectory:
    """The fields of ``imitation.data.types.TrajectoryWithRew`` (``rews`` None: a ``Trajectory``).

    ``imitation.data.types.TrajectoryWithRew(**vars(traj))`` makes the real one.
    """

    obs: np.ndarray
    acts: np.ndarray
    infos: np.ndarray
    terminal: bool
    rews: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.acts)


def to_imitation_trajectories(transitions: Transitions) -> list[ImitationTrajectory]:
    """One ``imitation``-style trajectory per episode (``obs`` has ``T + 1`` rows).

    ``terminal`` is True when the episode ends terminated or truncated; a
    truncated end also sets ``infos[-1]["TimeLimit.truncated"] = True``, so
    :func:`from_imitation` gives the transitions back. Trajectories cannot
    express a termination or truncation before an episode's last step, nor
    sample weights: the first raises ``DataError``, the weights are left out.
    """
    t = transitions
    check_continuous(t, "to_imitation_trajectories", "imitation")
    out = []
    for lo, hi in episode_bounds(t):
        flags = t.terminations[lo : hi - 1] | t.truncations[lo : hi - 1]
        if flags.any():
            i = lo + int(np.flatnonzero(flags)[0])
            raise DataError(
                f"to_imitation_trajectories: expected episode ends only at an episode's last "
                f"transition, got one at t = {i} inside the episode starting at {lo}"
            )
        term, trunc = bool(t.terminations[hi - 1]), bool(t.truncations[hi - 1])
        infos = np.empty(hi - lo, dtype=object)
        for i in range(hi - lo):
            infos[i] = {}
        if trunc and not term:
            infos[-1] = {_TRUNCATED_INFO: True}
        out.append(
            ImitationTrajectory(
                obs=np.concatenate([t.observations[lo:hi], t.next_observations[hi - 1 : hi]]),
                acts=t.actions[lo:hi].copy(),
                infos=infos,
                terminal=term or trunc,
                rews=None if t.rewards is None else t.rewards[lo:hi].copy(),
            )
        )
    return out


def _d3rlpy_episodes(episodes: Sequence[Any]) -> dict[str, np.ndarray]:
    """d3rlpy 2 episodes to flat arrays: a non-terminated episode ended by a timeout."""
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("o", "a", "r", "term", "tout")}
    for i, ep in enumerate(episodes):
        source = f"d3rlpy episode {i}"
        obs = _array(_field(ep, "observations", source), source, "observations")
        n = len(obs)
        if n == 0:
            raise DataError(f"{source}: expected at least one step, got an empty episode")
        end = np.zeros(n, dtype=bool)
        end[-1] = True
        terminated = bool(_field(ep, "terminated", source, required=False) or False)
        cols["o"].append(obs)
        cols["a"].append(_actions(_field(ep, "actions", source), n, source))
        rews = _field(ep, "rewards", source, required=False)
        r = np.zeros(n) if rews is None else _array(rews, source, "rewards").reshape(n)
        cols["r"].append(r)
        cols["term"].append(end & terminated)
        cols["tout"].append(end & (not terminated))
    if not cols["o"]:
        raise DataError("d3rlpy dataset: expected at least one episode, got none")
    return {k: np.concatenate(v) for k, v in cols.items()}


def from_d3rlpy(
    observations: Any,
    actions: Any = None,
    rewards: Any = None,
    terminals: Any = None,
    timeouts: Any = None,
    *,
    next_observations: Any = None,
    terminal_next_observation: Literal["same", "zeros"] = "same",
    n_actions: int | None = None,
    action_space: Any = None,
    obs_shape: Any = None,
) -> Transitions:
    """Transitions from d3rlpy / D4RL-style flat arrays, one row per step.

    ``observations`` may also be a mapping or object holding the arrays by those
    names (a D4RL dict, a d3rlpy 1 ``MDPDataset``), or a d3rlpy 2 dataset with
    ``episodes``.

    Row ``t`` is ``(o_t, a_t, r_t, terminal_t, timeout_t)``; an episode ends after
    row ``t`` when ``terminal_t`` or ``timeout_t``. Without ``next_observations``
    the next observation of row ``t`` is ``o_{t+1}`` inside an episode, and:

    - a ``terminal`` row's next observation was never stored: it is ``o_t``
      itself (``terminal_next_observation="same"``, the default) or zeros
      (``"zeros"``, d3rlpy's own choice), and the transition is terminated;
    - a ``timeout`` row has no successor: it is dropped and the transition into it
      is marked truncated (an episode left with no transition raises
      ``DataError``);
    - the last row of the arrays, if neither, is dropped the same way, and the
      transition into it ends the data cut (neither terminated nor truncated).

    With ``next_observations`` every row is a transition, terminated when
    ``terminal``, truncated when ``timeout`` and not ``terminal``. Without
    ``terminals`` and ``timeouts`` the data are read as one episode with a
    :class:`NoTerminalInfoWarning`.
    """
    if hasattr(observations, "episodes") and not isinstance(observations, np.ndarray):
        flat = _d3rlpy_episodes(list(observations.episodes))
        observations, actions, rewards = flat["o"], flat["a"], flat["r"]
        terminals, timeouts = flat["term"], flat["tout"]
    elif isinstance(observations, Mapping) or hasattr(observations, "observations"):
        holder = observations
        observations = _field(holder, "observations", "d3rlpy dataset")
        actions = _field(holder, "actions", "d3rlpy dataset")
        rewards = _field(holder, "rewards", "d3rlpy dataset", required=False)
        terminals = _field(holder, "terminals", "d3rlpy dataset", required=False)
        timeouts = _field(holder, "timeouts", "d3rlpy dataset", required=False)
        next_observations = _field(holder, "next_observations", "d3rlpy dataset", False)
    source = "d3rlpy arrays"
    if actions is None:
        raise DataError(f"{source}: expected actions, got none")
    if terminal_next_observation not in ("same", "zeros"):
        raise DataError(
            f"terminal_next_observation: expected 'same' or 'zeros', got "
            f"{terminal_next_observation!r}"
        )
    obs = _array(observations, source, "observations")
    n = len(obs) if obs.ndim else 0
    if n == 0:
        raise DataError(f"{source}: expected at least one row, got an empty dataset")
    act = _actions(actions, n, source)

    def flags(value: Any, name: str) -> np.ndarray:
        if value is None:
            return np.zeros(n, dtype=bool)
        f = _array(value, source, name).reshape(-1)
        if f.shape != (n,):
            raise DataError(f"{source}: {name}: expected shape ({n},), got {f.shape}")
        if f.dtype != bool and not np.all((f == 0) | (f == 1)):
            raise DataError(f"{source}: {name}: expected booleans or 0/1, got other values")
        return f.astype(bool)

    term, tout = flags(terminals, "terminals"), flags(timeouts, "timeouts")
    tout &= ~term
    rew = None if rewards is None else _array(rewards, source, "rewards").reshape(-1)
    if rew is not None and rew.shape != (n,):
        raise DataError(f"{source}: rewards: expected shape ({n},), got {rew.shape}")
    if terminals is None and timeouts is None:
        warn_no_terminal_info(
            source,
            "read as one episode with no termination; the last row has no successor and is dropped"
            if next_observations is None
            else "read as one episode with no termination or truncation",
        )
    if next_observations is not None:
        nxt = _array(next_observations, source, "next_observations")
        fields = {
            "observations": obs,
            "actions": act,
            "next_observations": nxt,
            "terminations": term,
            "truncations": tout,
            "rewards": rew,
        }
        t = build(source, fields)
        return check_transitions(
            t, source, n_actions=expected_n_actions(n_actions, action_space), obs_shape=obs_shape
        )
    ends = term | tout
    # A row is a transition unless it has no successor: a timeout, or the very last row.
    keep = term.copy()
    keep[:-1] |= ~ends[:-1]
    nxt = np.empty_like(obs)
    nxt[:-1] = obs[1:]
    nxt[-1] = obs[-1]
    nxt[term] = 0 if terminal_next_observation == "zeros" else obs[term]
    cut = ~keep  # dropped rows: the transition before each one ends its episode's data
    trunc = np.zeros(n, dtype=bool)
    trunc[:-1] = cut[1:] & tout[1:] & ~ends[:-1]
    starts = np.empty(n, dtype=bool)
    starts[0] = True
    starts[1:] = ends[:-1]
    # Every episode (rows between ends) must keep at least one transition.
    episode = np.cumsum(starts) - 1
    kept_per_episode = np.bincount(episode, weights=keep, minlength=int(episode[-1]) + 1)
    empty = np.flatnonzero(kept_per_episode == 0)
    if empty.size:
        row = int(np.flatnonzero(episode == empty[0])[0])
        raise DataError(
            f"{source}: expected at least one transition per episode, got an episode of one "
            f"row without a next observation (timeout or end of data) at row {row}"
        )
    fields = {
        "observations": obs[keep],
        "actions": act[keep],
        "next_observations": nxt[keep],
        "terminations": term[keep],
        "truncations": trunc[keep],
        "episode_starts": starts[keep],
        "rewards": None if rew is None else rew[keep],
    }
    t = build(source, fields)
    return check_transitions(
        t, source, n_actions=expected_n_actions(n_actions, action_space), obs_shape=obs_shape
    )
