"""The paper's experiments (SPEC 4): configs, run functions and the reproduction driver."""

from .configs import GridWorldExperiment, PendulumExperiment, derive_seed

__all__ = ["GridWorldExperiment", "PendulumExperiment", "derive_seed"]
