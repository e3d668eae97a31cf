"""The inverted pendulum of Lagoudakis & Parr (2003), section 9.2."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ._batch import check_batch, check_count

__all__ = ["NOISE_OPTIONS", "InvertedPendulumEnv"]

NOISE_OPTIONS = ("uniform", "integer", "none")
FAILURE_ANGLE = math.pi / 2
START_HALF_WIDTH = 0.1


class InvertedPendulumEnv(gym.Env):
    """
    ## Description

    A pole attached by an un-actuated joint to a cart on a track, to be kept upright by
    pushing the cart, as in Lagoudakis & Parr, "Least-Squares Policy Iteration" (JMLR 2003),
    section 9.2, and the second benchmark of Klein, Geist & Pietquin (EWRL 2011). Only the
    pole is modelled; the cart position is ignored.

    Vectorised rollouts are available via `reset_batch` and `step_batch`, and the state-reward
    convention via `state_rewards(obs)` and `is_failure(obs)`.

    ## Observation Space

    The observation is a float64 `ndarray` of shape `(2,)`:

    | Num | Observation                                | Min  | Max | Unit    |
    |-----|--------------------------------------------|------|-----|---------|
    | 0   | angle `theta` of the pole from the vertical | -Inf | Inf | rad     |
    | 1   | angular velocity `theta_dot`               | -Inf | Inf | rad / s |

    While the episode runs, `|theta| <= pi / 2`; the last observation of a failed episode lies
    beyond.

    ## Action Space

    `Discrete(3)`: a force on the cart of

    - 0: `-force_magnitude` (-50 N)
    - 1: 0 N
    - 2: `+force_magnitude` (+50 N)

    to which noise is added (see `noise` below).

    ## Transition Dynamics

    With the applied force `u`, `alpha = 1 / (m + M)`:

    *theta_ddot = (g sin(theta) - alpha m l theta_dot^2 sin(2 theta) / 2 - alpha cos(theta) u)
    / (4 l / 3 - alpha m l cos^2(theta))*

    integrated by one explicit Euler step of length `dt`, the acceleration being taken at the
    state before the step:

    *theta_{t+1} = theta_t + theta_dot_t dt*,
    *theta_dot_{t+1} = theta_dot_t + theta_ddot_t dt*.

    ## Reward

    0 while `|theta| <= pi / 2`; -1 for the step that takes the pole beyond (failure). As a
    state reward `R(s)` (see `state_rewards`), -1 where `|theta| > pi / 2`, else 0.

    ## Starting State

    `theta` and `theta_dot` are each drawn uniformly in `[-0.1, 0.1]`.

    ## Episode End

    1. Termination: `|theta| > pi / 2`.
    2. Truncation: 3000 steps (set by the `lstdmu/InvertedPendulum-v0` registration).

    ## Arguments

    ```python
    import gymnasium as gym
    from lstdmu.envs import register_envs

    register_envs()
    env = gym.make("lstdmu/InvertedPendulum-v0", noise="uniform")
    ```

    - `noise`: `"uniform"` (default) adds a force uniform in `[-noise_amplitude,
      noise_amplitude]`; `"integer"` adds an integer uniform in `{-1, 0, 1}` (as in the 2011
      authors' code); `"none"` makes the dynamics deterministic.
    - `gravity` (g, 9.8 m/s^2), `pole_mass` (m, 2.0 kg), `cart_mass` (M, 8.0 kg),
      `pole_length` (l, 0.5 m), `dt` (0.1 s), `force_magnitude` (50.0 N; negative:
      the motor reversed, action 0 pushes with `+|force_magnitude|`), `noise_amplitude`
      (10.0 N).
    - `render_mode`: only `None`.
    """

    metadata = {"render_modes": [], "render_fps": 10}

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        noise: str = "uniform",
        gravity: float = 9.8,
        pole_mass: float = 2.0,
        cart_mass: float = 8.0,
        pole_length: float = 0.5,
        dt: float = 0.1,
        force_magnitude: float = 50.0,
        noise_amplitude: float = 10.0,
    ):
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (no rendering), got {render_mode!r}")
        if noise not in NOISE_OPTIONS:
            raise ValueError(f"noise must be one of {list(NOISE_OPTIONS)}, got {noise!r}")
        for name, value in [
            ("pole_mass", pole_mass),
            ("cart_mass", cart_mass),
            ("pole_length", pole_length),
            ("dt", dt),
        ]:
            if not value > 0:
                raise ValueError(f"{name} must be > 0, got {value!r}")
        if not noise_amplitude >= 0:
            raise ValueError(f"noise_amplitude must be >= 0, got {noise_amplitude!r}")

        self.render_mode = render_mode
        self.noise = noise
        self.gravity = float(gravity)
        self.pole_mass = float(pole_mass)
        self.cart_mass = float(cart_mass)
        self.pole_length = float(pole_length)
        self.dt = float(dt)
        self.force_magnitude = float(force_magnitude)
        self.noise_amplitude = float(noise_amplitude)
        self.alpha = 1.0 / (self.pole_mass + self.cart_mass)

        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float64)
        self.action_space = spaces.Discrete(3)
        self.state = np.zeros(2)

    # State-reward convention.

    @staticmethod
    def is_failure(obs: Any) -> np.ndarray:
        """True where ``|theta| > pi/2``; ``obs`` has shape ``(..., 2)``."""
        return np.abs(np.asarray(obs, dtype=np.float64)[..., 0]) > FAILURE_ANGLE

    @staticmethod
    def state_rewards(obs: Any) -> np.ndarray:
        """State rewards ``R(s)``: -1.0 where ``|theta| > pi/2``, else 0.0."""
        return np.where(InvertedPendulumEnv.is_failure(obs), -1.0, 0.0)

    # Batched simulation.

    def reset_batch(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Start observations of ``n`` rollouts, float64 ``(n, 2)``."""
        return rng.uniform(-START_HALF_WIDTH, START_HALF_WIDTH, size=(check_count(n), 2))

    def step_batch(
        self, obs: Any, actions: Any, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One step of ``n`` rollouts.

        Returns ``(next_obs, rewards, terminated)``: float64 ``(n, 2)``, float64 ``(n,)`` and
        bool ``(n,)``.
        """
        states, acts = check_batch(obs, actions, dim=2, n_actions=3)

        n = states.shape[0]
        force = (acts - 1) * self.force_magnitude + self._sample_noise(n, rng)
        theta, theta_dot = states[:, 0], states[:, 1]
        theta_ddot = self._angular_acceleration(theta, theta_dot, force)
        next_states = np.stack([theta + theta_dot * self.dt, theta_dot + theta_ddot * self.dt], 1)
        terminated = self.is_failure(next_states)
        return next_states, np.where(terminated, -1.0, 0.0), terminated

    def _sample_noise(self, n: int, rng: np.random.Generator) -> np.ndarray:
        if self.noise == "uniform":
            return rng.uniform(-self.noise_amplitude, self.noise_amplitude, size=n)
        if self.noise == "integer":
            return rng.integers(-1, 2, size=n).astype(np.float64)
        return np.zeros(n)

    def _angular_acceleration(
        self, theta: np.ndarray, theta_dot: np.ndarray, force: np.ndarray
    ) -> np.ndarray:
        m, l, a = self.pole_mass, self.pole_length, self.alpha
        sin, cos = np.sin(theta), np.cos(theta)
        # sin(2 theta) / 2 = sin cos: one sine and one cosine per step
        num = self.gravity * sin - a * m * l * theta_dot**2 * sin * cos - a * cos * force
        return num / (4 * l / 3 - a * m * l * cos * cos)

    # Gymnasium API.

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        # The batch sampler with n = 1, so a seeded env and a seeded batch draw alike.
        self.state = self.reset_batch(1, self.np_random)[0]
        return self.state.copy(), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        next_s, reward, terminated = self.step_batch(
            self.state[None], np.array([action]), self.np_random
        )
        self.state = next_s[0]
        return self.state.copy(), float(reward[0]), bool(terminated[0]), False, {}
