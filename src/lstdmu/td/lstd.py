"""LSTD, LSTD-Q and LSTD-mu (Klein, Geist & Pietquin 2011, Eq. 4-5, erratum fixed).

All four solve one linear system built from sums over transitions ``t``
(weights ``w_t``, discount ``gamma``, ``term_t`` = terminated, ``c_t`` = 0 when the
transition is absorbing, 1 otherwise)::

    A = sum_t w_t psi_t (psi_t - gamma c_t psi'_t)^T + ridge I            (q x q)
    B = sum_t w_t psi_t (phi(s_t) + gamma term_t phi(s'_t))^T             (q x p)
    Xi = A^{-1} B,    mu_hat(s) = Xi^T psi(s)

- ``lstd_mu``: ``psi_t = psi(s_t)``, ``psi'_t = psi(s'_t)`` (on-policy data);
  the paper prints ``psi(s_t) - gamma psi(s_t)`` in Eq. (4): the next state is right.
- ``lstd_mu_q``: ``psi_t = psi(s_t, a_t)``, ``psi'_t = psi(s'_t, pi(s'_t))`` or its
  expectation under a stochastic ``pi``: off-policy, for any target policy.
- ``lstd`` / ``lstd_q``: the same with the scalar reward ``R(s)`` as the only
  feature (``p = 1``); with ``reward=None`` the recorded transition rewards
  ``r_t`` stand for ``phi(s_t) + gamma term_t phi(s'_t)``.

The terminal state's features are counted once (the ``term_t`` part of ``B``);
a truncated transition bootstraps (``c_t = 1``) unless ``truncation_as_terminal``.
Statistics are sums, so ``data`` may be an iterable of ``Transitions`` chunks:
memory then does not grow with the number of transitions.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._params import short_repr
from ..errors import DataError
from ..features.design import matmul
from ..features.maps import FeatureMap, StateAction
from .statistics import (
    LSTDStatistics,
    PreparedData,
    Reward,
    Source,
    check_params,
    check_state_action,
    feature_targets,
    lstd_statistics,
    next_design,
    prepare,
    q_system,
    reward_targets,
    solve_system,
    state_map,
    state_system,
)

__all__ = [
    "FeatureExpectation",
    "LSTDStatistics",
    "PreparedData",
    "QEstimate",
    "StateActionFeatureExpectation",
    "ValueEstimate",
    "from_statistics",
    "lstd",
    "lstd_mu",
    "lstd_mu_q",
    "lstd_q",
    "lstd_statistics",
    "prepare",
    "solve_system",
]


# ------------------------------------------------------------------- estimates
class _Linear:
    """Shared evaluation of a linear estimate ``Xi^T psi``."""

    weights: np.ndarray
    start_observations: np.ndarray | None

    def _starts(self, start_observations: np.ndarray | None) -> np.ndarray:
        s = (
            self.start_observations
            if start_observations is None
            else np.asarray(start_observations)
        )
        if s is None or len(s) == 0:
            raise DataError(
                "start states: expected a non-empty sample of start observations; the data "
                "has no episode starts, so pass start_observations"
            )
        return s


@dataclass(frozen=True, eq=False)
class FeatureExpectation(_Linear):
    """``mu_hat(s) = Xi^T psi(s)`` from :func:`lstd_mu`.

    Attributes
    ----------
    weights : ndarray of shape (q, p)
        ``Xi``.
    condition_number : float
        1-norm condition number of the solved ``A`` (large: an ill-posed system).
    n_transitions : int
    start_observations : ndarray or None
        The data's episode starts, the default sample for :meth:`at_start`.
    """

    __repr__ = short_repr

    weights: np.ndarray
    psi: FeatureMap
    gamma: float
    condition_number: float
    n_transitions: int
    start_observations: np.ndarray | None

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        """``mu_hat(s)`` for a batch, shape ``(n, p)``."""
        return matmul(self.psi.design(observations), self.weights)

    def at_start(self, start_observations: np.ndarray | None = None) -> np.ndarray:
        """``mu_hat(s0)`` averaged over start states (default: the data's episode starts)."""
        return self(self._starts(start_observations)).mean(axis=0)


@dataclass(frozen=True, eq=False)
class ValueEstimate(FeatureExpectation):
    """``V_hat(s) = xi^T psi(s)`` from :func:`lstd` (``weights`` of shape ``(q, 1)``)."""

    __repr__ = short_repr

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        return super().__call__(observations)[:, 0]

    def at_start(self, start_observations: np.ndarray | None = None) -> float:
        return float(self(self._starts(start_observations)).mean())


@dataclass(frozen=True, eq=False)
class StateActionFeatureExpectation(_Linear):
    """``mu_hat^pi(s, a) = Xi^T psi(s, a)`` from :func:`lstd_mu_q`.

    ``mu_hat^pi(s) = Xi^T psi(s, pi(s))``.
    """

    __repr__ = short_repr

    weights: np.ndarray
    psi_sa: StateAction
    policy: Any
    gamma: float
    condition_number: float
    n_transitions: int
    start_observations: np.ndarray | None

    def __call__(self, observations: np.ndarray, actions: np.ndarray | None = None) -> np.ndarray:
        """At given actions, or at ``pi(s)`` (in expectation for a stochastic ``pi``)."""
        obs = np.asarray(observations)
        x = (
            next_design(self.psi_sa, self.policy, obs)
            if actions is None
            else self.psi_sa.design(obs, actions=actions)
        )
        return matmul(x, self.weights)

    def all_actions(self, observations: np.ndarray) -> np.ndarray:
        """``mu_hat(s, a)`` for every action, shape ``(n, n_actions, p)``."""
        base = self.psi_sa.base.design(observations)
        k, n_a = self.psi_sa.base.n_features, self.psi_sa.n_actions
        return np.stack([matmul(base, self.weights[a * k : (a + 1) * k]) for a in range(n_a)], 1)

    def at_start(self, start_observations: np.ndarray | None = None) -> np.ndarray:
        return self(self._starts(start_observations)).mean(axis=0)


@dataclass(frozen=True, eq=False)
class QEstimate(StateActionFeatureExpectation):
    """``Q_hat^pi(s, a) = w^T psi(s, a)`` from :func:`lstd_q` (``weights`` of shape ``(q, 1)``)."""

    __repr__ = short_repr

    def __call__(self, observations: np.ndarray, actions: np.ndarray | None = None) -> np.ndarray:
        return super().__call__(observations, actions)[:, 0]

    def q_values(self, observations: np.ndarray) -> np.ndarray:
        """``Q_hat(s, a)`` for every action, shape ``(n, n_actions)``."""
        return self.all_actions(observations)[:, :, 0]

    def at_start(self, start_observations: np.ndarray | None = None) -> float:
        return float(self(self._starts(start_observations)).mean())


def from_statistics(
    stats: LSTDStatistics,
    psi: FeatureMap | StateAction,
    *,
    gamma: float,
    ridge: float,
    policy: Any = None,
    scalar: bool = False,
) -> FeatureExpectation | StateActionFeatureExpectation:
    """The estimate that solving ``stats`` gives: ``Xi = (A + ridge I)^{-1} B``.

    State form (``policy=None``): :class:`FeatureExpectation` (or :class:`ValueEstimate`
    with ``scalar``); state-action form: :class:`StateActionFeatureExpectation` (or
    :class:`QEstimate`). Serial, streamed and distributed estimators all end here.
    """
    xi, cond = stats.solve(ridge)
    starts = stats.start_observations
    if policy is None:
        cls = ValueEstimate if scalar else FeatureExpectation
        return cls(xi, psi, gamma, cond, stats.n, starts)
    cls_sa = QEstimate if scalar else StateActionFeatureExpectation
    return cls_sa(xi, psi, policy, gamma, cond, stats.n, starts)


# ------------------------------------------------------------------ estimators
def lstd_mu(
    data: Source,
    phi: FeatureMap | Callable[[np.ndarray], np.ndarray],
    psi: FeatureMap | Callable[[np.ndarray], np.ndarray],
    *,
    gamma: float,
    ridge: float = 0.1,
    truncation_as_terminal: bool = False,
) -> FeatureExpectation:
    """LSTD-mu: the feature expectation of the policy that generated ``data``.

    Solves ``Xi = A^{-1} B`` with ``A = sum_t w_t psi(s_t) (psi(s_t) - gamma c_t psi(s'_t))^T
    + ridge I`` and ``B = sum_t w_t psi(s_t) (phi(s_t) + gamma term_t phi(s'_t))^T``: the
    paper's Eq. (4)-(5) with the erratum fixed (next state in the TD term).

    Parameters
    ----------
    data : Transitions or iterable of Transitions
        On-policy transitions; an iterable is read once, chunk by chunk.
    phi : feature map, ``(n, p)``
        Reward features.
    psi : feature map, ``(n, q)``
        Features of the approximation of ``mu``.
    gamma : float in [0, 1)
    ridge : float
        Added to the diagonal of ``A``.
    truncation_as_terminal : bool
        Treat time-limit truncation as termination (the authors' code).
    """
    gamma, ridge = check_params(gamma, ridge)
    psi = state_map("psi", psi)
    acc = state_system(data, psi, feature_targets(phi), gamma, truncation_as_terminal)
    return from_statistics(acc, psi, gamma=gamma, ridge=ridge)


def lstd(
    data: Source,
    reward: Reward,
    psi: FeatureMap | Callable[[np.ndarray], np.ndarray],
    *,
    gamma: float,
    ridge: float = 0.1,
    truncation_as_terminal: bool = False,
) -> ValueEstimate:
    """LSTD (Bradtke & Barto 1996): ``V_hat`` of the data's policy for the state reward ``R(s)``.

    ``reward`` is a callable ``obs -> (n,)`` (the state-reward convention
    ``V(s) = R(s) + gamma E V(s')``, terminal reward counted once), or ``None`` to
    use the recorded transition rewards ``r_t`` (``V(s) = E[r + gamma V(s')]``).
    Equals :func:`lstd_mu` with ``phi = R``.
    """
    gamma, ridge = check_params(gamma, ridge)
    psi = state_map("psi", psi)
    acc = state_system(data, psi, reward_targets(reward), gamma, truncation_as_terminal)
    return from_statistics(acc, psi, gamma=gamma, ridge=ridge, scalar=True)


def lstd_mu_q(
    data: Source,
    policy: Any,
    phi: FeatureMap | Callable[[np.ndarray], np.ndarray],
    psi_sa: StateAction,
    *,
    gamma: float,
    ridge: float = 0.1,
    truncation_as_terminal: bool = False,
) -> StateActionFeatureExpectation:
    """State-action LSTD-mu: the feature expectation of any target ``policy``, off-policy.

    As :func:`lstd_mu` with ``psi(s_t, a_t)`` on the left and ``psi(s'_t, pi(s'_t))``
    (its expectation under ``policy.probabilities`` for a stochastic policy) in the
    bootstrap term (the LSTD-Q analogue, Lagoudakis & Parr 2003).

    Parameters
    ----------
    data : Transitions or iterable of Transitions
        Transitions of any behaviour.
    policy : callable ``obs -> (n,) int``, or with ``probabilities(obs) -> (n, n_actions)``
    phi : feature map ``(n, p)``
    psi_sa : lstdmu.features.StateAction
    """
    gamma, ridge = check_params(gamma, ridge)
    psi_sa = check_state_action(psi_sa)
    acc = q_system(data, psi_sa, policy, feature_targets(phi), gamma, truncation_as_terminal)
    return from_statistics(acc, psi_sa, gamma=gamma, ridge=ridge, policy=policy)


def lstd_q(
    data: Source,
    policy: Any,
    reward: Reward,
    psi_sa: StateAction,
    *,
    gamma: float,
    ridge: float = 0.1,
    truncation_as_terminal: bool = False,
) -> QEstimate:
    """LSTD-Q (Lagoudakis & Parr 2003): ``Q_hat^pi`` off-policy, for the reward of :func:`lstd`."""
    gamma, ridge = check_params(gamma, ridge)
    psi_sa = check_state_action(psi_sa)
    acc = q_system(data, psi_sa, policy, reward_targets(reward), gamma, truncation_as_terminal)
    return from_statistics(acc, psi_sa, gamma=gamma, ridge=ridge, policy=policy, scalar=True)
