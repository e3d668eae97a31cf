"""The exported batches and their conversion to the peers' data types, by numpy alone.

This file imports numpy only: the project's env tests it, and the peers' script
(:mod:`peer_run`, run in the peers' venv) imports it by path. Each conversion takes
the arrays of one exported file and returns exactly the keyword arguments given to
the peer's constructor (imitation's ``Transitions``, d3rlpy's ``MDPDataset``).

An exported file (``<task>-seed<S>-expert<N>.npz``, written without pickles) holds:

- ``observations, actions, next_observations, terminals, truncations, rewards``:
  ``D_E`` (the first ``N`` expert episodes) followed by the random batch, one row a
  transition (``rewards``: the environment's, which only CQL uses);
- ``episode_starts``: True on each episode's first row; ``is_expert``: True on ``D_E``;
- ``eval_seeds``: the reset seed of each evaluation episode; ``eval_start_observations``:
  the observation each of those resets gives (a check that the peers' gymnasium
  starts the same episodes);
- ``task, env_id, success``: names (unicode scalars); ``seed, expert_episodes``: ints;
  ``eval_seed``: the seed ``lstdmu.evaluate`` was given (``eval_seeds`` are its episodes').
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

ARRAYS = ("observations", "actions", "next_observations", "terminals", "truncations",
          "rewards", "episode_starts", "is_expert", "eval_seeds",
          "eval_start_observations")  # fmt: skip
SCALARS = ("task", "env_id", "success", "seed", "expert_episodes", "eval_seed")
FIELDS = ARRAYS + SCALARS


class ExportError(ValueError):
    """An exported file that is not what :func:`check_batch` expects."""


def file_name(task: str, seed: int, expert_episodes: int) -> str:
    return f"{task}-seed{seed}-expert{expert_episodes}.npz"


def check_batch(batch: dict[str, Any]) -> dict[str, Any]:
    """``batch`` with its arrays' dtypes and shapes checked (raises :class:`ExportError`)."""
    missing = [f for f in FIELDS if f not in batch]
    if missing:
        raise ExportError(f"batch: expected fields {', '.join(FIELDS)}, got none of "
                          f"{', '.join(missing)}")  # fmt: skip
    n = len(batch["observations"])
    for f in ("actions", "next_observations", "terminals", "truncations", "rewards",
              "episode_starts", "is_expert"):  # fmt: skip
        if len(batch[f]) != n:
            raise ExportError(f"{f}: expected {n} rows as observations, got {len(batch[f])}")
    if batch["next_observations"].shape != batch["observations"].shape:
        raise ExportError(f"next_observations: expected shape {batch['observations'].shape}, "
                          f"got {batch['next_observations'].shape}")  # fmt: skip
    for f in ("terminals", "truncations", "episode_starts", "is_expert"):
        if batch[f].dtype != np.bool_:
            raise ExportError(f"{f}: expected booleans, got dtype {batch[f].dtype}")
    if not np.issubdtype(batch["actions"].dtype, np.integer):
        raise ExportError(f"actions: expected integers, got dtype {batch['actions'].dtype}")
    if n and not batch["episode_starts"][0]:
        raise ExportError("episode_starts: expected True on the first row, got False")
    return batch


def save_batch(path: Path, batch: dict[str, Any]) -> None:
    """Write ``batch`` (numpy arrays and scalars only: no pickles)."""
    check_batch(batch)
    np.savez_compressed(path, **{k: np.asarray(batch[k]) for k in FIELDS})


def load_batch(path: Path) -> dict[str, Any]:
    """Read a file written by :func:`save_batch` (``allow_pickle=False``): arrays, and the
    scalars as ``str`` / ``int``."""
    with np.load(path, allow_pickle=False) as z:
        out: dict[str, Any] = {k: z[k] for k in z.files}
    for k in ("task", "env_id", "success"):
        if k in out:
            out[k] = str(out[k])
    for k in ("seed", "expert_episodes", "eval_seed"):
        if k in out:
            out[k] = int(out[k])
    return check_batch(out)


def episode_ends(batch: dict[str, Any]) -> np.ndarray:
    """True on each episode's last row (the row before an episode start, and the last)."""
    starts = np.asarray(batch["episode_starts"], dtype=bool)
    ends = np.zeros(len(starts), dtype=bool)
    if len(starts):
        ends[:-1] = starts[1:]
        ends[-1] = True
    return ends


def imitation_transitions(batch: dict[str, Any], expert_only: bool = True) -> dict[str, Any]:
    """Keyword arguments of ``imitation.data.types.Transitions`` (``obs, acts, infos,
    next_obs, dones``): ``D_E``'s rows by default; ``dones`` = terminated or truncated
    (imitation's BC reads none of them but ``obs`` and ``acts``); ``infos`` an object
    array of empty dicts, as imitation's own rollouts make."""
    rows = batch["is_expert"] if expert_only else np.ones(len(batch["is_expert"]), dtype=bool)
    n = int(rows.sum())
    infos = np.empty(n, dtype=object)
    infos[:] = [{} for _ in range(n)]
    return {
        "obs": np.ascontiguousarray(batch["observations"][rows], dtype=np.float32),
        "acts": np.ascontiguousarray(batch["actions"][rows], dtype=np.int64),
        "infos": infos,
        "next_obs": np.ascontiguousarray(batch["next_observations"][rows], dtype=np.float32),
        "dones": (batch["terminals"] | batch["truncations"] | episode_ends(batch))[rows],
    }


def d3rlpy_dataset(batch: dict[str, Any], expert_only: bool) -> dict[str, np.ndarray]:
    """Keyword arguments of ``d3rlpy.dataset.MDPDataset`` (``observations, actions,
    rewards, terminals, timeouts``), ``D_E``'s rows or every row.

    d3rlpy (2.6) stores observations, not transitions: an episode is the rows up to a
    terminal or a timeout flag; row ``t``'s next observation is row ``t + 1``'s; an
    episode that terminated yields all its rows as transitions (the last one terminal),
    one that did not yields all but its last row. So an episode that ended by
    termination keeps its rows, ``terminals`` on the last; any other (a time limit, or
    cut by the batch) gets one row more: its last next observation, with action 0,
    reward 0 and ``timeouts`` set, never a transition itself. d3rlpy then yields
    exactly the batch's transitions. A within-episode row whose next observation is
    not the next row's, or a termination inside an episode, is refused.
    """
    rows = batch["is_expert"] if expert_only else np.ones(len(batch["is_expert"]), dtype=bool)
    obs = np.asarray(batch["observations"])[rows]
    nxt = np.asarray(batch["next_observations"])[rows]
    acts = np.asarray(batch["actions"])[rows]
    rew = np.asarray(batch["rewards"])[rows]
    term = np.asarray(batch["terminals"], dtype=bool)[rows]
    starts = np.asarray(batch["episode_starts"], dtype=bool)[rows].copy()
    n = len(starts)
    if n:
        starts[0] = True
    ends = np.zeros(n, dtype=bool)
    if n:
        ends[:-1], ends[-1] = starts[1:], True
    inner = np.flatnonzero(~ends)
    if inner.size and not np.array_equal(nxt[inner], obs[inner + 1]):
        bad = int(inner[np.flatnonzero(np.any(nxt[inner] != obs[inner + 1],
                                              axis=tuple(range(1, obs.ndim))))[0]])  # fmt: skip
        raise ExportError(f"row {bad}: expected next_observations to be the next row's "
                          "observations within an episode, got a different one")  # fmt: skip
    if np.any(term & ~ends):
        bad = int(np.flatnonzero(term & ~ends)[0])
        raise ExportError(f"row {bad}: expected a termination on an episode's last row, "
                          "got one inside an episode")  # fmt: skip
    pad = ends & ~term  # episodes whose last next observation d3rlpy needs as a row
    pos = np.arange(n) + np.concatenate([[0], np.cumsum(pad)[:-1]]).astype(np.int64)
    m = n + int(pad.sum())
    out_obs = np.zeros((m, *obs.shape[1:]), dtype=np.float32)
    out_obs[pos], out_obs[pos[pad] + 1] = obs, nxt[pad]
    out_acts = np.zeros(m, dtype=np.int64)
    out_acts[pos] = acts
    out_rew = np.zeros(m, dtype=np.float32)
    out_rew[pos] = rew
    terminals, timeouts = np.zeros(m, dtype=np.float32), np.zeros(m, dtype=np.float32)
    terminals[pos[term]] = 1.0
    timeouts[pos[pad] + 1] = 1.0
    return {"observations": out_obs, "actions": out_acts, "rewards": out_rew,
            "terminals": terminals, "timeouts": timeouts}  # fmt: skip
