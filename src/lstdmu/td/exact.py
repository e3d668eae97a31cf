"""Exact answers for finite MDPs, by linear algebra: the ground truth of the tests.

Conventions (SPEC 2): ``P[s, a, s']``; a terminal state is absorbing and its
features are counted once: ``mu(s) = phi(s)`` at a terminal ``s``, otherwise
``mu(s) = phi(s) + gamma sum_s' P_pi(s, s') mu(s')``. Hence
``mu = (I - gamma Pt_pi)^{-1} phi`` with ``Pt_pi`` = ``P_pi`` with terminal rows zeroed.
A policy is an integer table ``(S,)`` or a stochastic matrix ``(S, A)``.
"""

from __future__ import annotations

import numpy as np

from ..data import Transitions
from ..errors import DataError
from ..policies.base import greedy_actions

__all__ = [
    "feature_expectations",
    "feature_expectations_finite_horizon",
    "model_transitions",
    "policy_matrix",
    "policy_probabilities",
    "q_values",
    "state_action_feature_expectations",
    "value_iteration",
    "values",
]


def _check_model(p: np.ndarray, terminal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 3 or p.shape[0] != p.shape[2]:
        raise DataError(f"P: expected shape (S, A, S), got {p.shape}")
    if np.any(p < 0) or not np.allclose(p.sum(axis=2), 1.0):
        sums = p.sum(axis=2)
        raise DataError(
            f"P: expected non-negative rows P[s, a, :] summing to 1, got entries down to "
            f"{p.min():.3g} and row sums in [{sums.min():.6g}, {sums.max():.6g}]"
        )
    s = p.shape[0]
    term = np.zeros(s, dtype=bool) if terminal is None else np.asarray(terminal, dtype=bool)
    if term.shape != (s,):
        raise DataError(f"terminal: expected shape ({s},), got {term.shape}")
    return p, term


def _check_phi(phi: np.ndarray, n_states: int, name: str = "phi") -> tuple[np.ndarray, bool]:
    """``phi`` as ``(S, k)`` float, and whether it was given as ``(S,)``."""
    arr = np.asarray(phi, dtype=np.float64)
    if arr.ndim not in (1, 2) or arr.shape[0] != n_states:
        raise DataError(f"{name}: expected shape ({n_states},) or ({n_states}, k), got {arr.shape}")
    return arr.reshape(n_states, -1), arr.ndim == 1


def policy_probabilities(policy: np.ndarray, n_states: int, n_actions: int) -> np.ndarray:
    """A policy as an ``(S, A)`` stochastic matrix."""
    pol = np.asarray(policy)
    if pol.shape == (n_states,):
        if pol.dtype.kind not in "iu" or pol.min() < 0 or pol.max() >= n_actions:
            raise DataError(f"policy: expected integer actions in [0, {n_actions}), got {pol}")
        out = np.zeros((n_states, n_actions))
        out[np.arange(n_states), pol] = 1.0
        return out
    if pol.shape == (n_states, n_actions):
        if np.any(pol < 0) or not np.allclose(pol.sum(axis=1), 1.0):
            sums = pol.sum(axis=1)
            raise DataError(
                f"policy: expected non-negative rows of probabilities summing to 1, got entries "
                f"down to {pol.min():.3g} and row sums in [{sums.min():.6g}, {sums.max():.6g}]"
            )
        return pol.astype(np.float64)
    raise DataError(
        f"policy: expected shape ({n_states},) or ({n_states}, {n_actions}), got {pol.shape}"
    )


def policy_matrix(
    p: np.ndarray, policy: np.ndarray, terminal: np.ndarray | None = None
) -> np.ndarray:
    """``Pt_pi[s, s'] = sum_a pi(a|s) P[s, a, s']``, terminal rows zeroed."""
    p, term = _check_model(p, terminal)
    pi = policy_probabilities(policy, p.shape[0], p.shape[1])
    out = np.einsum("sa,sat->st", pi, p)
    out[term] = 0.0
    return out


def feature_expectations(
    p: np.ndarray,
    policy: np.ndarray,
    phi: np.ndarray,
    gamma: float,
    terminal: np.ndarray | None = None,
) -> np.ndarray:
    """Infinite-horizon ``mu^pi``, shape ``(S, k)``: ``(I - gamma Pt_pi)^{-1} phi``."""
    pt = policy_matrix(p, policy, terminal)
    phi, squeeze = _check_phi(phi, len(pt))
    out = np.linalg.solve(np.eye(len(pt)) - gamma * pt, phi)
    return out[:, 0] if squeeze else out


def values(p, policy, rewards, gamma, terminal=None) -> np.ndarray:
    """``V^pi(s)`` for the state reward ``R(s)``, shape ``(S,)``."""
    return feature_expectations(p, policy, np.asarray(rewards, dtype=np.float64), gamma, terminal)


def state_action_feature_expectations(
    p: np.ndarray,
    policy: np.ndarray,
    phi: np.ndarray,
    gamma: float,
    terminal: np.ndarray | None = None,
) -> np.ndarray:
    """``mu^pi(s, a)``, shape ``(S, A, k)``: ``phi(s) + gamma sum_s' P[s, a, s'] mu^pi(s')``.

    At a terminal ``s`` every action gives ``phi(s)``.
    """
    p, term = _check_model(p, terminal)
    phi, _ = _check_phi(phi, p.shape[0])
    mu = feature_expectations(p, policy, phi, gamma, term)
    out = phi[:, None, :] + gamma * np.einsum("sat,tk->sak", p, mu)
    out[term] = phi[term][:, None, :]
    return out


def q_values(p, policy, rewards, gamma, terminal=None) -> np.ndarray:
    """``Q^pi(s, a)`` for the state reward ``R(s)``, shape ``(S, A)``."""
    return state_action_feature_expectations(p, policy, rewards, gamma, terminal)[:, :, 0]


def feature_expectations_finite_horizon(
    p: np.ndarray,
    policy: np.ndarray,
    phi: np.ndarray,
    gamma: float,
    horizon: int,
    terminal: np.ndarray | None = None,
) -> np.ndarray:
    """``mu_H(s) = E[sum_{t<min(T,H)} gamma^t phi(s_t) + 1[T<=H] gamma^T phi(s_T)]``.

    The episodic task cut after ``horizon`` actions (``T`` the termination step):
    states acted in, plus a terminal state reached within the horizon, counted once.
    Recursion: ``mu_0 = 0`` off terminal states, ``mu_h = phi + gamma Pt_pi mu_{h-1}``,
    and ``mu_h = phi`` at terminal states for every ``h``.
    """
    pt = policy_matrix(p, policy, terminal)
    _, term = _check_model(p, terminal)
    phi, squeeze = _check_phi(phi, len(pt))
    mu = np.where(term[:, None], phi, 0.0)
    for _ in range(int(horizon)):
        mu = phi + gamma * pt @ mu
    return mu[:, 0] if squeeze else mu


def value_iteration(
    p: np.ndarray,
    rewards: np.ndarray,
    gamma: float,
    terminal: np.ndarray | None = None,
    *,
    tol: float = 1e-12,
    max_iter: int = 100_000,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Optimal ``(V*, Q*, greedy policy)`` for the state reward ``R(s)``.

    Ties go to the lowest action.
    """
    p, term = _check_model(p, terminal)
    r = np.asarray(rewards, dtype=np.float64)
    if r.shape != (p.shape[0],):
        raise DataError(f"rewards: expected shape ({p.shape[0]},), got {r.shape}")
    v = np.zeros(p.shape[0])
    for _ in range(int(max_iter)):
        q = r[:, None] + gamma * np.where(term[:, None], 0.0, p @ v)
        v_new = q.max(axis=1)
        if np.max(np.abs(v_new - v)) < tol:
            v = v_new
            break
        v = v_new
    q = r[:, None] + gamma * np.where(term[:, None], 0.0, p @ v)
    return v, q, greedy_actions(q)


def model_transitions(
    p: np.ndarray,
    terminal: np.ndarray | None = None,
    *,
    state_weights: np.ndarray | None = None,
    action_probs: np.ndarray | None = None,
) -> Transitions:
    """Every ``(s, a, s')`` with ``P > 0`` from non-terminal ``s``, weighted ``d(s) pi(a|s) P``.

    Fed to a tabular LSTD estimator this dataset gives the exact answer: the
    model-based system, written as a weighted batch.
    """
    p, term = _check_model(p, terminal)
    n_s, n_a, _ = p.shape
    d = np.ones(n_s) if state_weights is None else np.asarray(state_weights, dtype=np.float64)
    if d.shape != (n_s,) or not np.all(np.isfinite(d)) or np.any(d < 0):
        raise DataError(
            f"state_weights: expected finite non-negative weights of shape ({n_s},), "
            f"got shape {d.shape}" + (f", min {d.min()}" if d.size else "")
        )
    if action_probs is None:
        pi = np.full((n_s, n_a), 1.0 / n_a)
    else:
        pi = policy_probabilities(action_probs, n_s, n_a)
    w = d[:, None, None] * pi[:, :, None] * p
    w[term] = 0.0
    s, a, s2 = np.nonzero(w)
    return Transitions(
        observations=s.astype(np.int64),
        actions=a.astype(np.int64),
        next_observations=s2.astype(np.int64),
        terminations=term[s2],
        truncations=np.zeros(len(s), dtype=bool),
        episode_starts=np.zeros(len(s), dtype=bool),
        weights=w[s, a, s2],
    )
