"""Least-Squares Policy Iteration (Lagoudakis & Parr 2003, JMLR 4, Fig. 8).

``w_0 = 0`` (its greedy policy plays action 0 everywhere); then repeatedly
``w_{k+1} = LSTD-Q(pi_k)`` with ``pi_k`` greedy in ``w_k`` (ties to the lowest
action), until the stopping rule holds or after ``max_iter`` iterations.

Stopping rules (``stop``):

- ``"relative"`` (the default): ``||w_{k+1} - w_k||_2 / ||w_{k+1}||_2 < eps``. Scale-free:
  features scaled by ``c`` (the ridge by ``c^2``) scale every ``w`` by ``1/c`` and leave
  the rule, the iterations and the policy as they were. An exact fixed point (the greedy
  policy unchanged on the batch's next states, so the next solve repeats the weights)
  gives a change of exactly 0 and stops at the next iteration for any ``eps > 0``.
- ``"absolute"``: ``||w_{k+1} - w_k||_2 < eps``, in the weights' units (SPEC 2, the
  paper's reproduction). Features scaled by ``1e8`` shrink every change below any fixed
  ``eps`` and stop LSPI after one iteration, far from convergence.

Measured at feature scales 1e-8, 1e-4, 1, 1e4, 1e8 (pendulum RBFs, 300 random episodes;
GridWorld one-hot, 3000 random transitions): ``"relative"`` with eps 0.1 / 0.01 stops
after 6 / 7 (pendulum) and 4 / 5 (GridWorld) iterations at every scale, with the policy
of the converged run on every state; ``"absolute"`` with eps 0.1 stops after one
iteration at scales 1e4 and 1e8, agreeing with it on 49.9% (pendulum) and 60%
(GridWorld) of the states.

``eps = 0`` never stops before ``max_iter`` with either rule.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._params import short_repr
from ..data import Transitions, iter_chunks
from ..errors import DataError
from ..features.maps import StateAction, known_n_features
from ..policies.base import GreedyPolicy
from ..threads import blas_threads_for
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

__all__ = ["STOP_RULES", "LSPIResult", "lspi"]

#: The stopping rules of :func:`lspi` (see the module docstring).
STOP_RULES = ("relative", "absolute")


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
        The stopping rule held (``stopped_by`` is not ``"max_iter"``).
    condition_numbers : list of float
        Of each iteration's system.
    relative_history : list of float
        ``||w_{k+1} - w_k||_2 / ||w_{k+1}||_2`` per iteration (0 when both are 0).
    stopped_by : str
        What ended the loop: ``"relative"`` or ``"absolute"`` (that rule held) or
        ``"max_iter"``.
    """

    __repr__ = short_repr

    policy: GreedyPolicy
    weights: np.ndarray
    history: list[float] = field(default_factory=list)
    converged: bool = False
    condition_numbers: list[float] = field(default_factory=list)
    relative_history: list[float] = field(default_factory=list)
    stopped_by: str = "max_iter"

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
    stop: str = "relative",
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
        The stopping threshold of ``stop``.
    max_iter : int
        At most this many LSTD-Q solves.
    initial_policy : callable, optional
        ``pi_0``; default greedy in zero weights (action 0 everywhere).
    stop : {"relative", "absolute"}
        ``"relative"``: stop when ``||w_{k+1} - w_k|| / ||w_{k+1}|| < eps`` (scale-free);
        ``"absolute"``: when ``||w_{k+1} - w_k|| < eps`` (SPEC 2, in the weights' units,
        as the paper's reproduction runs it). See the module docstring.
    """
    gamma, ridge = check_params(gamma, ridge)
    psi_sa = check_state_action(psi_sa)
    check_lspi_params(eps, max_iter, stop)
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

    with blas_threads_for(known_n_features(psi_sa)):  # once for the loop, not per solve
        return lspi_iterations(
            statistics,
            psi_sa,
            ridge=ridge,
            eps=eps,
            max_iter=max_iter,
            initial_policy=initial_policy,
            stop=stop,
        )


def check_lspi_params(eps: float, max_iter: int, stop: str = "relative") -> None:
    """Validate LSPI's stopping rule: ``eps >= 0``, ``max_iter >= 1``, ``stop`` a rule."""
    if not (np.isfinite(eps) and eps >= 0):
        raise DataError(f"lspi: expected eps >= 0, got {eps}")
    if int(max_iter) < 1:
        raise DataError(f"lspi: expected max_iter >= 1, got {max_iter}")
    if stop not in STOP_RULES:
        raise DataError(f"lspi: expected stop in {STOP_RULES}, got {stop!r}")


def _relative_change(delta: float, norm: float) -> float:
    """``delta / norm`` (0 for no change, infinite for a change to zero weights)."""
    if delta == 0:
        return 0.0
    return delta / norm if norm > 0 else np.inf


def stop_rule_holds(stop: str, eps: float, delta: float, relative: float) -> bool:
    """Whether a change of the weights by ``delta`` (``relative`` of their new norm)
    stops LSPI under the rule ``stop``."""
    if stop == "absolute":
        return delta < eps
    return relative < eps or (eps > 0 and delta == 0)


def lspi_iterations(
    statistics: Callable[[np.ndarray, Any, bool], LSTDStatistics],
    psi_sa: StateAction,
    *,
    ridge: float,
    eps: float,
    max_iter: int,
    initial_policy: Any = None,
    stop: str = "relative",
) -> LSPIResult:
    """LSPI's loop on a function that gives one iteration's LSTD-Q statistics.

    ``statistics(w, policy, with_b)``: ``A`` (and ``B`` when ``with_b``) for ``policy``,
    which is ``initial_policy`` on the first iteration and ``None`` (greedy in ``w``)
    after; ``B`` does not depend on the policy, so it is computed once. The serial,
    streaming and Dask forms of LSPI differ only in that function. ``stop``: the
    stopping rule (:func:`lspi`).
    """
    check_lspi_params(eps, max_iter, stop)
    w = np.zeros(psi_sa.n_features)
    policy = initial_policy
    history: list[float] = []
    relative: list[float] = []
    conds: list[float] = []
    b_total: np.ndarray | None = None
    stopped_by = "max_iter"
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
        relative.append(_relative_change(delta, float(np.linalg.norm(w_new))))
        conds.append(cond)
        w, policy = w_new, None
        if stop_rule_holds(stop, eps, delta, relative[-1]):
            stopped_by = stop
            break
    return LSPIResult(
        GreedyPolicy(w, psi_sa),
        w,
        history,
        stopped_by != "max_iter",
        conds,
        relative,
        stopped_by,
    )
