"""The paper's experiments (SPEC 4): configs, run functions, the registry and the driver.

Each experiment is one module that registers itself (:func:`register`); ``reproduce``,
``report`` and the command line read the registry. See :mod:`lstdmu.experiments.base`.
"""

from importlib import import_module
from typing import TYPE_CHECKING, Any

from .base import Claim, Experiment, experiment_of, figures, register, registered
from .configs import ExperimentConfig, GridWorldExperiment, PendulumExperiment, derive_seed

if TYPE_CHECKING:  # for type checkers and the API reference; loaded on first use below
    from .gridworld import GridWorld
    from .mountaincar import MountainCar, MountainCarExperiment
    from .pendulum import Pendulum, pendulum_features

# The built-in experiments load on first use (they register then, in the order of
# base.BUILTIN), so that importing this package, or its sweep, stays light.
_LAZY = {
    "GridWorld": "gridworld",
    "Pendulum": "pendulum",
    "pendulum_features": "pendulum",
    "MountainCar": "mountaincar",
    "MountainCarExperiment": "mountaincar",
}
_SUBMODULES = ("gridworld", "mountaincar", "pendulum", "report", "reproduce", "sweep")


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    if name in _SUBMODULES:
        return import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY) | set(_SUBMODULES))


__all__ = [
    "Claim",
    "Experiment",
    "ExperimentConfig",
    "GridWorld",
    "GridWorldExperiment",
    "MountainCar",
    "MountainCarExperiment",
    "Pendulum",
    "PendulumExperiment",
    "derive_seed",
    "experiment_of",
    "figures",
    "pendulum_features",
    "register",
    "registered",
]
