"""Gymnasium wrappers: a learnt reward handed to any online RL agent.

``LearntReward(env, "learnt/reward.json")`` replaces the environment's reward by the
learnt one, so that Stable-Baselines3's DQN or PPO, or a user's own agent, trains on
it. The reward of a step from ``s_t`` by ``a_t`` to ``s_{t+1}`` is
:func:`lstdmu.policies.rewards.transition_rewards` of that one transition: ``R(s_t, a_t)``
for a state-action reward, ``R(s_t)`` for a state reward plus, on the step that
terminates, the terminal state's term in the convention the reward was learnt under
(``gamma R(s_T)`` when ``"absorbing"``, ``gamma R(s_T) / (1 - gamma)`` when
``"self_loop"``). An agent discounting by the same ``gamma`` then maximises what the
reward means. The environment's own reward is kept in ``info["true_reward"]``.
"""

from __future__ import annotations

import os
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from ..errors import DataError
from ..policies.rewards import is_state_action, transition_rewards

__all__ = ["LearntReward"]


class LearntReward(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """The environment with its reward replaced by a learnt one.

    Parameters
    ----------
    env : gymnasium.Env
        Observations as the reward's features take them (one observation per step).
    reward : path to a reward file, LinearReward or LinearStateActionReward
    gamma : float, optional
        The discount of the terminal term of a state reward; default the one the reward
        was learnt with (its file's ``gamma``). Needed only for a state reward.

    Attributes
    ----------
    reward_fn : the learnt reward
    gamma : float or None
    """

    def __init__(self, env: gym.Env, reward: Any, *, gamma: float | None = None) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, reward=reward, gamma=gamma)
        gym.Wrapper.__init__(self, env)
        if isinstance(reward, (str, os.PathLike)):
            from ..policies.serialize import load_reward

            reward = load_reward(reward)
        if not callable(reward):
            raise DataError(
                f"LearntReward: expected a reward file or a learnt reward, got {reward!r:.80}"
            )
        self.reward_fn = reward
        g = getattr(reward, "gamma", None) if gamma is None else gamma
        if g is None and not is_state_action(reward):
            raise DataError(
                "LearntReward: gamma: expected a discount (the reward records none, as files "
                "written before the convention field), got None"
            )
        if g is not None and not (np.isfinite(g) and 0.0 <= g < 1.0):
            raise DataError(f"LearntReward: gamma: expected a discount in [0, 1), got {g}")
        self.gamma = None if g is None else float(g)
        self._obs: Any = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._obs is None:
            raise gym.error.ResetNeeded("LearntReward: expected reset() before step(), got none")
        obs, true_reward, terminated, truncated, info = self.env.step(action)
        r = transition_rewards(
            self.reward_fn,
            np.asarray([self._obs]),
            np.asarray([action]).reshape(1),
            np.asarray([obs]),
            np.asarray([terminated], dtype=bool),
            gamma=0.0 if self.gamma is None else self.gamma,
        )
        self._obs = obs
        info = dict(info)
        info["true_reward"] = true_reward
        return obs, float(r[0]), terminated, truncated, info
