"""Least-Squares Policy Iteration (Lagoudakis & Parr 2003, JMLR 4, Fig. 8).

``w_0 = 0`` (its greedy policy plays action 0 everywhere); then repeatedly
``w_{k+1} = LSTD-Q(pi_k)`` with ``pi_k`` greedy in ``w_k`` (ties to the lowest
action), until ``||w_{k+1} - w_k||_2 < eps`` or ``max_iter`` iterations.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._params import short_repr
from .data import Transitions, iter_chunks
from .errors import DataError
from .features import StateAction, known_n_features
from .policies import GreedyPolicy
from .statistics import (
    LSTDStatistics,
    PreparedData,
    Reward,
    Source,
    check_params,
    check_state_action,
    lstd_statistics,
    prepare,
    reward_targets,
    solve_system,
)

__all__ = ["LSPIResult", "lspi"]


@dataclass(frozen=True, eq=False)
class LSPIResult:
    """What :func:`lspi` returns.

    Attributes
    ----------
    policy : GreedyPolicy
        Greedy in the last weights.
    weights : ndarray of shape (q,)
    history : list of float
        ``||w_{k+1} - w_k||_2`` per iteration.
    converged : bool
        The last change was below ``eps``.
    condition_numbers : list of float
        Of each iteration's system.
    """

    __repr__ = short_repr

    policy: GreedyPolicy
    weights: np.ndarray
    history: list[float] = field(default_factory=list)
    converged: bool = False
    condition_numbers: list[float] = field(default_factory=list)

    @property
    def n_iterations(self) -> int:
        return len(self.history)


def _reiterable(data: Any, psi_sa: StateAction, truncation_as_terminal: bool):
    if isinstance(data, Transitions):
        return prepare(data, psi_sa, truncation_as_terminal=truncation_as_terminal)
    if isinstance(data, PreparedData):
        return data
    if isinstance(data, Iterator):
        raise DataError(
            "lspi: expected Transitions, a PreparedData or a re-iterable source of chunks "
            "(LSPI reads the data once per iteration), got a one-shot iterator"
        )
    return data


def lspi(
    data: Source | PreparedData,
    reward: Reward,
    psi_sa: StateAction,
    *,
    gamma: float,
    ridge: float = 0.1,
    eps: float = 0.1,
    max_iter: int = 20,
    initial_policy: Any = None,
    truncation_as_terminal: bool = False,
) -> LSPIResult:
    """Approximate the optimal policy for ``reward`` from a batch of transitions.

    Parameters
    ----------
    data : Transitions, PreparedData or a re-iterable of Transitions chunks
        Any behaviour; chunks are streamed again at every iteration.
    reward : callable ``obs -> (n,)`` or None
        State reward ``R(s)`` (terminal reward counted once), or ``None`` for the
        recorded transition rewards.
    psi_sa : lstdmu.features.StateAction
    gamma, ridge : floats
        As in :func:`lstdmu.lstd_q`.
    eps : float
        Stop when the weights change by less than this (Euclidean norm).
    max_iter : int
        At most this many LSTD-Q solves.
    initial_policy : callable, optional
        ``pi_0``; default greedy in zero weights (action 0 everywhere).
    """
    gamma, ridge = check_params(gamma, ridge)
    psi_sa = check_state_action(psi_sa)
    check_lspi_params(eps, max_iter)
    source = _reiterable(data, psi_sa, truncation_as_terminal)
    if known_n_features(psi_sa) is None:  # a plain callable basis: its width from the data
        psi_sa.base.probe(next(iter_chunks(source)).observations)
    targets = reward_targets(reward)

    def statistics(w: np.ndarray, policy: Any, with_b: bool) -> LSTDStatistics:
        # one LSTD-Q system: A for the current policy; B (policy-free) on the first pass only
        return lstd_statistics(
            source,
            targets,
            psi_sa,
            gamma=gamma,
            policy=GreedyPolicy(w, psi_sa) if policy is None else policy,
            truncation_as_terminal=truncation_as_terminal,
            with_b=with_b,
        )

    return lspi_iterations(
        statistics, psi_sa, ridge=ridge, eps=eps, max_iter=max_iter, initial_policy=initial_policy
    )


def check_lspi_params(eps: float, max_iter: int) -> None:
    """Validate LSPI's stopping rule: ``eps >= 0`` and ``max_iter >= 1``."""
    if not (np.isfinite(eps) and eps >= 0):
        raise DataError(f"lspi: expected eps >= 0, got {eps}")
    if int(max_iter) < 1:
        raise DataError(f"lspi: expected max_iter >= 1, got {max_iter}")


def lspi_iterations(
    statistics: Callable[[np.ndarray, Any, bool], LSTDStatistics],
    psi_sa: StateAction,
    *,
    ridge: float,
    eps: float,
    max_iter: int,
    initial_policy: Any = None,
) -> LSPIResult:
    """LSPI's loop on a function that gives one iteration's LSTD-Q statistics.

    ``statistics(w, policy, with_b)``: ``A`` (and ``B`` when ``with_b``) for ``policy``,
    which is ``initial_policy`` on the first iteration and ``None`` (greedy in ``w``)
    after; ``B`` does not depend on the policy, so it is computed once. The serial,
    streaming and Dask forms of LSPI differ only in that function.
    """
    w = np.zeros(psi_sa.n_features)
    policy = initial_policy
    history: list[float] = []
    conds: list[float] = []
    b_total: np.ndarray | None = None
    converged = False
    for _ in range(int(max_iter)):
        stats = statistics(w, policy, b_total is None)
        if b_total is None:
            b_total = stats.b
        w_new, cond = solve_system(
            stats.system(ridge)[0],
            b_total,
            ridge=stats.ridge_value(ridge),
            gram_diagonal=stats.gram_diagonal,
        )
        w_new = w_new[:, 0]
        delta = float(np.linalg.norm(w_new - w))
        history.append(delta)
        conds.append(cond)
        w, policy = w_new, None
        if delta < eps:
            converged = True
            break
    return LSPIResult(GreedyPolicy(w, psi_sa), w, history, converged, conds)
