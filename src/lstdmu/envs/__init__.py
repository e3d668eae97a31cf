"""Gymnasium environments of the Klein, Geist & Pietquin (2011) benchmarks."""

from __future__ import annotations

import gymnasium

from lstdmu.envs.gridworld import GridWorldEnv
from lstdmu.envs.mountaincar import MountainCarEnv
from lstdmu.envs.pendulum import InvertedPendulumEnv

__all__ = [
    "GRIDWORLD_ID",
    "MOUNTAINCAR_ID",
    "PENDULUM_ID",
    "GridWorldEnv",
    "InvertedPendulumEnv",
    "MountainCarEnv",
    "register_envs",
]

GRIDWORLD_ID = "lstdmu/GridWorld-v0"
PENDULUM_ID = "lstdmu/InvertedPendulum-v0"
MOUNTAINCAR_ID = "lstdmu/MountainCar-v0"

_SPECS = {
    GRIDWORLD_ID: ("lstdmu.envs.gridworld:GridWorldEnv", 20),
    PENDULUM_ID: ("lstdmu.envs.pendulum:InvertedPendulumEnv", 3000),
    MOUNTAINCAR_ID: ("lstdmu.envs.mountaincar:MountainCarEnv", 200),
}


def register_envs() -> None:
    """Register the environments with Gymnasium; ids already registered are left as they are."""
    for env_id, (entry_point, max_steps) in _SPECS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point, max_episode_steps=max_steps)


register_envs()
