"""Gymnasium environments of the Klein, Geist & Pietquin (2011) benchmarks."""

from __future__ import annotations

import gymnasium

from lstdmu.envs.gridworld import GridWorldEnv
from lstdmu.envs.pendulum import InvertedPendulumEnv

__all__ = [
    "GRIDWORLD_ID",
    "PENDULUM_ID",
    "GridWorldEnv",
    "InvertedPendulumEnv",
    "register_envs",
]

GRIDWORLD_ID = "lstdmu/GridWorld-v0"
PENDULUM_ID = "lstdmu/InvertedPendulum-v0"

_SPECS = {
    GRIDWORLD_ID: ("lstdmu.envs.gridworld:GridWorldEnv", 20),
    PENDULUM_ID: ("lstdmu.envs.pendulum:InvertedPendulumEnv", 3000),
}


def register_envs() -> None:
    """Register both environments with Gymnasium; ids already registered are left as they are."""
    for env_id, (entry_point, max_steps) in _SPECS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point, max_episode_steps=max_steps)
