"""Named bases: feature maps that a task, a paper or the CLI refers to by name."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .maps import RBF, StateAction, grid

__all__ = ["pendulum_features"]


@lru_cache(maxsize=1)
def pendulum_features() -> tuple[RBF, StateAction]:
    """Lagoudakis & Parr's basis: [1, 9 Gaussians] per action (SPEC 3)."""
    phi = RBF(grid([-np.pi / 4, 0.0, np.pi / 4], [-1.0, 0.0, 1.0]), sigma=1.0)
    return phi, StateAction(phi, 3)
