"""Re-solving a learnt reward: the reward and a batch of (possibly new) dynamics, no expert.

A reward learnt by any algorithm of :mod:`lstdmu.irl` (as ``lstdmu learn`` writes it,
``reward.json``) is optimised again by LSPI on a batch of any behaviour, in the
terminal convention it was learnt under (:func:`lstdmu.policies.rewards.transition_rewards`):
what to do when the world changes and the expert's actions no longer fit.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ..data import Transitions
from ..errors import DataError
from ..features.maps import StateAction
from ..policies.rewards import is_state_action, transition_rewards
from ..td.lspi import LSPIResult, lspi

__all__ = ["SOLVERS", "reward_gamma", "solve"]

SOLVERS = ("lspi",)


def reward_gamma(reward: Any, gamma: float | None) -> float:
    """The discount to use: ``gamma`` if given, else the one the reward records."""
    recorded = getattr(reward, "gamma", None)
    if gamma is None:
        if recorded is None:
            raise DataError(
                "gamma: expected a discount (the reward records none, as files written before "
                "the convention field), got None"
            )
        return float(recorded)
    return float(gamma)


def default_basis(reward: Any, n_actions: int) -> StateAction:
    """LSPI's basis when none is given: the reward's own features, one block per action."""
    if is_state_action(reward):
        if reward.psi_sa.n_actions != n_actions:
            raise DataError(
                f"n_actions: expected {reward.psi_sa.n_actions} (as the reward's psi_sa), got "
                f"{n_actions}"
            )
        return reward.psi_sa
    return StateAction(reward.phi, n_actions)


def solve(
    reward: Any,
    data: Transitions,
    *,
    psi_sa: StateAction | None = None,
    n_actions: int | None = None,
    gamma: float | None = None,
    ridge: float = 0.1,
    eps: float = 0.1,
    max_iter: int = 20,
    solver: str = "lspi",
    truncation_as_terminal: bool = False,
) -> LSPIResult:
    """The policy that maximises a learnt reward, from a batch of transitions.

    Parameters
    ----------
    reward : LinearReward, LinearStateActionReward, or a path to a reward file
        ``R(s)`` or ``R(s, a)``; its ``terminal`` convention decides what a terminal
        state is worth (:mod:`lstdmu.policies.rewards`).
    data : Transitions
        Any behaviour in the dynamics to solve in (its recorded rewards are ignored).
    psi_sa : StateAction, optional
        LSPI's basis; default the reward's features, one block per action.
    n_actions : int, optional
        Default: ``psi_sa``'s, else the data's largest action + 1.
    gamma : float, optional
        Default the discount the reward was learnt with (recorded in its file).
    ridge, eps, max_iter, truncation_as_terminal
        As in :func:`lstdmu.lspi`.
    solver : "lspi"

    Returns
    -------
    LSPIResult
        ``.policy`` is a :class:`~lstdmu.policies.GreedyPolicy` (``save_policy`` writes it).
    """
    if isinstance(reward, (str, os.PathLike)):
        from ..policies.serialize import load_reward

        reward = load_reward(reward)
    if solver not in SOLVERS:
        raise DataError(f"solver: expected one of {SOLVERS}, got {solver!r}")
    if not isinstance(data, Transitions):
        raise DataError(f"data: expected Transitions, got {type(data).__name__}")
    if not (callable(reward) and (is_state_action(reward) or hasattr(reward, "phi"))):
        raise DataError(
            "reward: expected a LinearReward, a LinearStateActionReward or a reward file, got "
            f"{type(reward).__name__}"
        )
    g = reward_gamma(reward, gamma)
    if n_actions is None:
        n_actions = psi_sa.n_actions if psi_sa is not None else int(data.actions.max()) + 1
    basis = default_basis(reward, int(n_actions)) if psi_sa is None else psi_sa
    r = transition_rewards(
        reward,
        data.observations,
        data.actions,
        data.next_observations,
        data.terminations,
        gamma=g,
    )
    if not np.all(np.isfinite(r)):
        raise DataError("reward: expected finite rewards on the data, got NaN or infinity")
    return lspi(
        data.replace(rewards=r),
        None,
        basis,
        gamma=g,
        ridge=ridge,
        eps=eps,
        max_iter=max_iter,
        truncation_as_terminal=truncation_as_terminal,
    )
