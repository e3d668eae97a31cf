"""A dataset's summary, computed chunk by chunk (memory independent of the size)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from ..data import Transitions, iter_chunks

__all__ = ["summarize"]


def summarize(data: Transitions | Iterable[Transitions], n_states: int | None = None) -> dict:
    """Counts of a dataset: transitions, episodes and their lengths, actions, ends, coverage.

    Parameters
    ----------
    data : Transitions or a (re-)iterable of chunks, e.g. :func:`lstdmu.io.read_chunks`
    n_states : int, optional
        Size of a finite (integer) state space, for the coverage fraction;
        default: the largest state seen + 1.

    Returns
    -------
    dict
        ``n_transitions``, ``n_episodes``, ``episode_lengths`` (min / mean / max),
        ``action_counts``, ``terminated``, ``truncated``, ``cut`` (episodes ending
        neither terminated nor truncated), ``obs_shape``, ``obs_dtype``,
        ``has_rewards``, ``has_weights``, and ``states`` (finite spaces: distinct
        states seen, of how many) or ``obs_min`` / ``obs_max`` (per dimension).
    """
    n = terminated = truncated = cut = 0
    lengths: list[int] = []
    current = 0
    last_flag = True
    actions = np.zeros(0, dtype=np.int64)
    seen: np.ndarray | None = None
    lo = hi = None
    first: Transitions | None = None
    rewards_sum = 0.0
    for chunk in iter_chunks(data):
        first = first or chunk
        starts = chunk.episode_starts.copy()
        if n == 0:
            starts[0] = True
        ends = chunk.terminations | chunk.truncations
        prev = None  # the last episode start seen in this chunk
        for i in np.flatnonzero(starts).tolist():
            if prev is None:
                if n > 0:  # the episode running from earlier chunks ends here
                    lengths.append(current + i)
                    cut += int(not (ends[i - 1] if i else last_flag))
            else:
                lengths.append(i - prev)
                cut += int(not ends[i - 1])
            prev = i
        current = current + len(chunk) if prev is None else len(chunk) - prev
        last_flag = bool(ends[-1])
        n += len(chunk)
        terminated += int(chunk.terminations.sum())
        truncated += int(chunk.truncations.sum())
        counts = np.bincount(chunk.actions)
        if len(counts) > len(actions):
            actions = np.pad(actions, (0, len(counts) - len(actions)))
        actions[: len(counts)] += counts
        if chunk.rewards is not None:
            rewards_sum += float(chunk.rewards.sum())
        if chunk.obs_shape == () and chunk.observations.dtype.kind in "iu":
            both = np.unique(np.concatenate([chunk.observations, chunk.next_observations]))
            seen = both if seen is None else np.union1d(seen, both)
        else:
            flat = np.concatenate([chunk.observations, chunk.next_observations]).reshape(
                2 * len(chunk), -1
            )
            cmin, cmax = flat.min(axis=0), flat.max(axis=0)
            lo = cmin if lo is None else np.minimum(lo, cmin)
            hi = cmax if hi is None else np.maximum(hi, cmax)
    if first is None:  # iter_chunks raised already for an empty source
        raise AssertionError("unreachable")
    lengths.append(current)
    cut += int(not last_flag)
    out: dict[str, Any] = {
        "n_transitions": n,
        "n_episodes": len(lengths),
        "episode_lengths": {
            "min": int(min(lengths)),
            "mean": float(np.mean(lengths)),
            "max": int(max(lengths)),
        },
        "action_counts": actions.tolist(),
        "terminated": terminated,
        "truncated": truncated,
        "cut": cut,
        "obs_shape": list(first.obs_shape),
        "obs_dtype": str(first.observations.dtype),
        "has_rewards": first.rewards is not None,
        "has_weights": first.weights is not None,
    }
    if first.rewards is not None:
        out["reward_sum"] = rewards_sum
    if seen is not None:
        total = int(seen.max()) + 1 if n_states is None else int(n_states)
        out["states"] = {
            "distinct": int(seen.size),
            "of": total,
            "inferred": n_states is None,
            "min": int(seen.min()),
            "max": int(seen.max()),
        }
    else:
        out["obs_min"] = np.asarray(lo).tolist()
        out["obs_max"] = np.asarray(hi).tolist()
    return out
