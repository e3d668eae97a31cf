"""The contracts of the IRL package's three axes: estimators, solvers and algorithms.

Every feature-expectation algorithm of :mod:`lstdmu.irl` is built from two pluggable
parts, and a new variant of any axis is one new file that satisfies one of these.

- :class:`FeatureExpectationEstimator` gives ``mu(s0)``, an array of shape ``(p,)``
  (``p`` = the number of reward features), of the expert and of any policy.
- :class:`MDPSolver` gives a (near-)optimal policy for a linear state reward
  ``R(s) = theta . phi(s)``.
- :class:`Algorithm` learns a reward (and a policy) from expert transitions.

Implementations do no work in their constructors (they store parameters; data are
prepared on first use and cached), and ``expert()`` and ``policy()`` may be called
in any order.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .._params import short_repr
from ..data import Transitions
from ..features.maps import FeatureMap, StateAction
from ..policies.rewards import LinearReward

__all__ = ["Algorithm", "BatchProblem", "FeatureExpectationEstimator", "MDPSolver"]


@runtime_checkable
class FeatureExpectationEstimator(Protocol):
    """Feature expectations at the start states, each an ndarray of shape ``(p,)``.

    ``expert(expert_data, expert_policy=None)``: ``mu_E(s0)`` from the expert's
    transitions (``Transitions``), or from the expert policy where the estimator
    simulates or solves a model. ``policy(policy)``: ``mu^pi(s0)`` of any policy.

    Optional: ``policies(list) -> ndarray of shape (k, p)`` (many at once) and
    ``for_expert(expert_data) -> estimator`` (a copy whose defaults, such as the start
    states, are taken from the expert's data; the learners call it before use).
    """

    def expert(self, expert_data: Transitions | None, expert_policy: Any = None) -> np.ndarray:
        """``mu_E(s0)``, shape ``(p,)``."""
        ...

    def policy(self, policy: Any) -> np.ndarray:
        """``mu^pi(s0)``, shape ``(p,)``."""
        ...


@runtime_checkable
class MDPSolver(Protocol):
    """``solve(reward)``: a policy (``obs -> (n,) int``) near-optimal for ``reward``."""

    def solve(self, reward: LinearReward) -> Any:
        """A policy for the state reward ``R(s) = reward.theta . phi(s)``."""
        ...


@dataclass(frozen=True, kw_only=True, eq=False)
class BatchProblem:
    """A batch apprenticeship-learning problem, as a user with only data has it.

    Attributes
    ----------
    expert : Transitions
        The expert's transitions ``D_E``.
    data : Transitions
        Every transition available for solving MDPs and evaluating policies
        (``D_E`` and any other behaviour's).
    phi : FeatureMap
        Reward features (``R = theta . phi``), ``p`` of them.
    psi_sa : StateAction
        State-action features for LSTD-Q / LSPI and state-action LSTD-mu.
    gamma, ridge : float
        Discount and the ridge of every LSTD system.
    lspi_eps, lspi_max_iter, lspi_stop
        LSPI's stopping rule (``lspi_stop``: ``"relative"``, scale-free, or
        ``"absolute"``, SPEC 2; see :func:`lstdmu.lspi`).
    truncation_as_terminal : bool
        Treat time-limit truncation as termination (the authors' code).
    solver : str
        The MDP solver of the algorithms built from this problem (a key of
        ``lstdmu.irl.SOLVERS``: ``"lspi"``, ``"fqi"``, ``"kernel"``), see :meth:`mdp_solver`.
    solver_options : mapping, optional
        Its options (:func:`lstdmu.irl.make_solver`); LSPI's default to ``ridge``,
        ``lspi_eps`` and ``lspi_max_iter``.
    """

    __repr__ = short_repr

    expert: Transitions
    data: Transitions
    phi: FeatureMap
    psi_sa: StateAction
    gamma: float
    ridge: float = 0.1
    lspi_eps: float = 0.01
    lspi_max_iter: int = 20
    lspi_stop: str = "relative"
    truncation_as_terminal: bool = False
    solver: str = "lspi"
    solver_options: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        from .solvers import check_solver_options

        check_solver_options(self.solver, self.solver_options or {})

    def mdp_solver(self, data: Any = None) -> Any:
        """The problem's MDP solver (``solver``, ``solver_options``) on ``data`` (default
        ``self.data``): :meth:`lspi_solver` for ``"lspi"`` (a prepared copy is shared);
        the others need the transitions themselves, so a prepared copy stands for
        ``self.data``."""
        from ..td.statistics import PreparedData
        from .solvers import make_solver

        options = dict(self.solver_options or {})
        if self.solver == "lspi":
            if not options:
                return self.lspi_solver(data)
            options = {"ridge": self.ridge, "eps": self.lspi_eps,
                       "max_iter": self.lspi_max_iter, **options}  # fmt: skip
        elif data is None or isinstance(data, PreparedData):
            data = self.data
        return make_solver(
            self.solver,
            self.data if data is None else data,
            psi_sa=self.psi_sa,
            gamma=self.gamma,
            truncation_as_terminal=self.truncation_as_terminal,
            **options,
        )

    def prepared(self) -> Any:
        """``data`` prepared for the state-action systems (:func:`lstdmu.td.statistics.prepare`);
        prepare it once and pass it to both :meth:`lspi_solver` and :meth:`lstd_estimator`."""
        from ..td.statistics import prepare

        return prepare(self.data, self.psi_sa, truncation_as_terminal=self.truncation_as_terminal)

    def lspi_solver(self, data: Any = None) -> Any:
        """An :class:`~lstdmu.irl.LSPISolver` with this problem's settings on ``data``
        (default ``self.data``; a prepared copy from :meth:`prepared` is shared)."""
        from .solvers import LSPISolver

        return LSPISolver(
            self.data if data is None else data,
            self.psi_sa,
            gamma=self.gamma,
            ridge=self.ridge,
            eps=self.lspi_eps,
            max_iter=self.lspi_max_iter,
            truncation_as_terminal=self.truncation_as_terminal,
            stop=self.lspi_stop,
        )

    def lstd_estimator(self, data: Any = None) -> Any:
        """An :class:`~lstdmu.irl.LSTDEstimator` (``psi = phi``) on ``data`` (default
        ``self.data``), with this problem's settings."""
        from .estimators import LSTDEstimator

        return LSTDEstimator(
            self.phi,
            self.phi,
            self.psi_sa,
            gamma=self.gamma,
            data=self.data if data is None else data,
            ridge=self.ridge,
            truncation_as_terminal=self.truncation_as_terminal,
        )


@runtime_checkable
class Algorithm(Protocol):
    """An IRL algorithm: ``fit(expert_data, *, expert_policy=None)`` returns ``self``
    with ``reward_`` (a :class:`lstdmu.LinearReward`) and ``policy_`` set.

    Registered algorithms (``lstdmu.irl.ALGORITHMS``) also build themselves from a
    :class:`BatchProblem`: ``from_problem(problem, **options)`` (``options`` are the
    algorithm's own keyword parameters), which is how ``lstdmu learn --algorithm``
    and the benchmarks construct them.
    """

    def fit(self, expert_data: Transitions | None, *, expert_policy: Any = None) -> Algorithm:
        """Learn from the expert's transitions; returns ``self``."""
        ...
