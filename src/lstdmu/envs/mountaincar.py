"""Mountain car (Moore 1990; Sutton & Barto 2018, section 10.1), as Gymnasium's
``MountainCar-v0``, with batched simulation and a configurable start box."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ._batch import check_batch, check_count

__all__ = ["GOAL_POSITION", "HIGH", "LOW", "MountainCarEnv"]

#: bounds of the state (position, velocity), as Gymnasium's ``MountainCar-v0``
LOW = np.array([-1.2, -0.07])
HIGH = np.array([0.6, 0.07])
GOAL_POSITION = 0.5
GOAL_VELOCITY = 0.0
FORCE = 0.001
GRAVITY = 0.0025


def _check_box(start_low: Any, start_high: Any) -> tuple[np.ndarray, np.ndarray]:
    lo = np.asarray(start_low, dtype=np.float64)
    hi = np.asarray(start_high, dtype=np.float64)
    if lo.shape != (2,) or hi.shape != (2,):
        raise ValueError(
            f"start_low, start_high must have shape (2,) (position, velocity), got "
            f"{lo.shape}, {hi.shape}"
        )
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo <= hi)):
        raise ValueError(
            f"start_low, start_high must be finite with start_low <= start_high, got "
            f"{lo.tolist()}, {hi.tolist()}"
        )
    if np.any(lo < LOW) or np.any(hi > HIGH):
        raise ValueError(
            f"start box must lie within the state bounds {LOW.tolist()} - {HIGH.tolist()}, got "
            f"{lo.tolist()} - {hi.tolist()}"
        )
    return lo, hi


class MountainCarEnv(gym.Env):
    """
    ## Description

    An under-powered car in a valley must reach the top of the right hill by first
    backing up the left one: Moore's mountain car, with the dynamics of Sutton & Barto
    and of Gymnasium's `MountainCar-v0` (transition for transition, in float64), the
    benchmark of SCIRL (Klein et al. 2012) and CSI (Klein et al. 2013).

    Vectorised rollouts are available via `reset_batch` and `step_batch` (the interface of
    `lstdmu.interaction.rollouts`), and the goal test via `is_goal(obs)`.

    ## Observation Space

    A float64 `ndarray` of shape `(2,)`:

    | Num | Observation | Min   | Max   |
    |-----|-------------|-------|-------|
    | 0   | position    | -1.2  | 0.6   |
    | 1   | velocity    | -0.07 | 0.07  |

    (Gymnasium returns the same state cast to float32.)

    ## Action Space

    `Discrete(3)`: 0 accelerate left, 1 do not accelerate, 2 accelerate right.

    ## Transition Dynamics

    *velocity_{t+1} = clip(velocity_t + (action - 1) force - cos(3 position_t) gravity,
    -0.07, 0.07)*,
    *position_{t+1} = clip(position_t + velocity_{t+1}, -1.2, 0.6)*,

    with `force = 0.001` and `gravity = 0.0025`; the velocity is set to 0 when the car
    hits the left wall (position -1.2 with a negative velocity). The sums are taken in
    Gymnasium's order, so both give the same floats.

    ## Reward

    -1 per step (the terminating one included).

    ## Starting State

    Uniform in the box `[start_low, start_high]` of (position, velocity). The default,
    `None`, is Gymnasium's: position uniform in `[-0.6, -0.4]`, velocity 0.

    ## Episode End

    1. Termination: position >= 0.5 (and velocity >= 0, which then always holds).
    2. Truncation: 200 steps (set by the `lstdmu/MountainCar-v0` registration).

    ## Arguments

    ```python
    import gymnasium as gym
    from lstdmu.envs import register_envs

    register_envs()
    env = gym.make("lstdmu/MountainCar-v0", start_low=(-1.2, -0.07), start_high=(0.5, 0.07))
    ```

    - `start_low`, `start_high`: the start box (both or neither).
    - `render_mode`: only `None`.
    """

    metadata = {"render_modes": [], "render_fps": 30}

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        start_low: Any = None,
        start_high: Any = None,
    ):
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (no rendering), got {render_mode!r}")
        if (start_low is None) != (start_high is None):
            raise ValueError(
                f"start_low and start_high must be given together, got {start_low!r} and "
                f"{start_high!r}"
            )
        if start_low is None:
            self.start_low, self.start_high = np.array([-0.6, 0.0]), np.array([-0.4, 0.0])
        else:
            self.start_low, self.start_high = _check_box(start_low, start_high)
        self.render_mode = render_mode
        self.observation_space = spaces.Box(LOW, HIGH, shape=(2,), dtype=np.float64)
        self.action_space = spaces.Discrete(3)
        self.state = np.zeros(2)

    # Goal test.

    @staticmethod
    def is_goal(obs: Any) -> np.ndarray:
        """True where the car is at the goal (position >= 0.5, velocity >= 0); ``obs``
        has shape ``(..., 2)``."""
        o = np.asarray(obs, dtype=np.float64)
        return (o[..., 0] >= GOAL_POSITION) & (o[..., 1] >= GOAL_VELOCITY)

    # Batched simulation.

    def reset_batch(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Start observations of ``n`` rollouts, uniform in the start box, float64 ``(n, 2)``."""
        return rng.uniform(self.start_low, self.start_high, size=(check_count(n), 2))

    def step_batch(
        self, obs: Any, actions: Any, rng: np.random.Generator | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One step of ``n`` rollouts (deterministic: ``rng`` is not used).

        Returns ``(next_obs, rewards, terminated)``: float64 ``(n, 2)``, float64 ``(n,)``
        and bool ``(n,)``.
        """
        states, acts = check_batch(obs, actions, dim=2, n_actions=3)
        pos, vel = states[:, 0], states[:, 1]
        # Gymnasium's order: v += ((a - 1) force + cos(3 p) (-gravity)), one rounding less
        vel = vel + ((acts - 1) * FORCE + np.cos(3 * pos) * (-GRAVITY))
        vel = np.clip(vel, LOW[1], HIGH[1])
        pos = np.clip(pos + vel, LOW[0], HIGH[0])
        vel = np.where((pos == LOW[0]) & (vel < 0), 0.0, vel)
        nxt = np.column_stack([pos, vel])
        return nxt, np.full(len(nxt), -1.0), self.is_goal(nxt)

    # Gymnasium API.

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        # The batch sampler with n = 1, so a seeded env and a seeded batch draw alike.
        self.state = self.reset_batch(1, self.np_random)[0]
        return self.state.copy(), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        next_s, reward, terminated = self.step_batch(self.state[None], np.array([action]))
        self.state = next_s[0]
        return self.state.copy(), float(reward[0]), bool(terminated[0]), False, {}
