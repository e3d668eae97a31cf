"""LPAL: apprenticeship learning by linear programming (Syed, Bowling & Schapire, ICML 2008).

MWAL's game (:mod:`lstdmu.irl.mwal`), ``v* = max_pi min_i (mu_i(pi) - mu_E,i)``, solved
in one linear program over the occupancy measure ``x(s, a)`` of a stationary policy
in a finite MDP (the paper's LP (7)-(9), with the library's terminal convention)::

    max_{B, x >= 0}  B
    s.t.  B <= sum_s d(s) phi_i(s) - mu_E,i                       for every feature i
          sum_a x(s, a) = d(s)                                    for non-terminal s
          d(s) = alpha(s) + gamma sum_{s', a} P(s | s', a) x(s', a)  (Bellman flow)
          x(s, a) = 0  at terminal states (and at pairs the data never tried)

``d`` is the discounted state occupancy from the start distribution ``alpha``: a
terminal state is entered and counted once, nothing after it, so
``mu(pi) = Phi^T d`` is exactly :func:`lstdmu.td.exact.feature_expectations` at
``alpha``. The policy is stationary: ``pi(a | s) = x(s, a) / sum_a x(s, a)`` (uniform
over the allowed actions where ``d(s) = 0``). The LP's optimum is ``v*`` and the
dual variables ``w`` of the feature constraints lie on the simplex; by duality
``pi`` is optimal for the reward ``R = w . phi``: ``reward_``.

The model is given (``transition_matrix``, ``terminal``) or estimated from counts in
a batch: ``P_hat(s' | s, a) = sum w_t 1[s_t, a_t, s'_t] / sum w_t 1[s_t, a_t]``;
pairs never tried are not allowed; a state landed in by a terminated transition is
terminal; a state never acted in (no data on what follows) is absorbing like a
terminal one, counted in ``n_unvisited_states_``. LPAL needs a finite MDP: integer
states; continuous observations are refused.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._params import progress, short_repr
from ..data import Transitions
from ..errors import DataError
from ..features.maps import Tabular, as_feature_map
from ..policies.base import TabularStochasticPolicy
from ..policies.rewards import LinearReward
from ..td import exact
from ..td.lstd import lstd_mu
from .learner import LearnerMixin

__all__ = ["LPAL", "LPResult", "TabularStochasticPolicy", "count_model", "lpal_lp"]


@dataclass(frozen=True, eq=False)
class LPResult:
    """What :func:`lpal_lp` returns.

    Attributes
    ----------
    value : float
        ``B* = v*``.
    occupancy : ndarray of shape (S, A)
        ``x(s, a)``.
    state_occupancy : ndarray of shape (S,)
        ``d(s)`` (terminal states included).
    weights : ndarray of shape (k,)
        Dual variables of the feature constraints (on the simplex).
    policy : TabularStochasticPolicy
    mu : ndarray of shape (k,)
        ``Phi^T d``, the policy's feature expectation at ``alpha``.
    """

    __repr__ = short_repr

    value: float
    occupancy: np.ndarray
    state_occupancy: np.ndarray
    weights: np.ndarray
    policy: TabularStochasticPolicy
    mu: np.ndarray


def _lp_solver() -> str:
    import cvxpy as cp

    return cp.HIGHS if cp.HIGHS in cp.installed_solvers() else cp.CLARABEL


def lpal_lp(
    p: np.ndarray,
    terminal: np.ndarray | None,
    phi_matrix: np.ndarray,
    start_distribution: np.ndarray,
    mu_expert: np.ndarray,
    gamma: float,
    *,
    allowed: np.ndarray | None = None,
    solver: str | None = None,
) -> LPResult:
    """Solve LPAL's linear program (module doc) with cvxpy (HiGHS, else Clarabel).

    ``p`` (S, A, S), ``terminal`` (S,) bool, ``phi_matrix`` (S, k), ``start_distribution``
    (S,), ``mu_expert`` (k,), ``allowed`` (S, A) bool (default: every pair).
    """
    import cvxpy as cp

    p = np.asarray(p, dtype=np.float64)
    n_s, n_a = p.shape[:2]
    exact.policy_matrix(p, np.zeros(n_s, dtype=np.int64), terminal)  # validates P, terminal
    term = np.zeros(n_s, bool) if terminal is None else np.asarray(terminal, bool)
    phi = np.asarray(phi_matrix, dtype=np.float64)
    alpha = np.asarray(start_distribution, dtype=np.float64)
    mu_e = np.asarray(mu_expert, dtype=np.float64)
    if phi.ndim != 2 or phi.shape[0] != n_s or mu_e.shape != (phi.shape[1],):
        raise DataError(
            f"phi_matrix, mu_expert: expected shapes ({n_s}, k) and (k,), got {phi.shape}, "
            f"{mu_e.shape}"
        )
    if alpha.shape != (n_s,) or np.any(alpha < 0) or not np.isclose(alpha.sum(), 1.0):
        raise DataError(
            f"start_distribution: expected {n_s} probabilities summing to 1, got shape "
            f"{alpha.shape}" + (f", sum {alpha.sum():.6g}" if alpha.ndim == 1 else "")
        )
    ok = np.ones((n_s, n_a), bool) if allowed is None else np.asarray(allowed, bool).copy()
    if ok.shape != (n_s, n_a):
        raise DataError(f"allowed: expected shape ({n_s}, {n_a}), got {ok.shape}")
    ok[term] = False
    acting = ok.any(axis=1)
    if np.any(~acting & ~term):
        bad = int(np.flatnonzero(~acting & ~term)[0])
        raise DataError(
            f"allowed: expected an allowed action in every non-terminal state, got none in "
            f"state {bad} (mark it terminal)"
        )
    pairs = np.flatnonzero(ok.reshape(-1))
    x = cp.Variable(pairs.size, nonneg=True)
    flow = p.reshape(n_s * n_a, n_s)[pairs]  # (m, S): P(. | s, a) of each variable
    d = alpha + gamma * (flow.T @ x)
    owner = np.zeros((n_s, pairs.size))
    owner[pairs // n_a, np.arange(pairs.size)] = 1.0
    b = cp.Variable()
    feature_cons = phi.T @ d - mu_e >= b
    nt = np.flatnonzero(~term)
    prob = cp.Problem(cp.Maximize(b), [feature_cons, owner[nt] @ x == d[nt]])
    prob.solve(solver=solver or _lp_solver())
    if prob.status not in ("optimal", "optimal_inaccurate"):
        raise DataError(f"LPAL's linear program: expected an optimal solution, got {prob.status}")
    xv = np.zeros(n_s * n_a)
    xv[pairs] = np.clip(np.asarray(x.value, dtype=np.float64), 0.0, None)
    occ = xv.reshape(n_s, n_a)
    dv = alpha + gamma * np.einsum("sat,sa->t", p, occ)
    w = np.clip(np.asarray(feature_cons.dual_value, dtype=np.float64), 0.0, None)
    w = w / w.sum() if w.sum() > 0 else np.full(w.size, 1.0 / w.size)
    mass = occ.sum(axis=1, keepdims=True)
    uniform = ok / np.maximum(ok.sum(axis=1, keepdims=True), 1)
    uniform[~acting] = 1.0 / n_a  # terminal states: never acted in
    probs = np.where(mass > 1e-12, occ / np.where(mass > 0, mass, 1.0), uniform)
    return LPResult(float(b.value), occ, dv, w, TabularStochasticPolicy(probs), phi.T @ dv)


def count_model(
    data: Transitions, n_states: int, n_actions: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """The model estimated from counts: ``(P_hat, terminal, allowed, n_unvisited)``.

    ``P_hat`` (S, A, S) is the weighted empirical distribution of ``s'`` for each tried
    pair (``allowed`` (S, A)); untried pairs get a self-loop (never used, not allowed).
    ``terminal`` (S,) marks states landed in by a terminated transition and, absorbing,
    states never acted in (``n_unvisited`` of them, not counting the terminal ones).
    """
    s, a, s2 = data.observations, data.actions, data.next_observations
    w = data.sample_weights
    counts = np.zeros((n_states, n_actions, n_states))
    np.add.at(counts, (s, a, s2), w)
    tried = counts.sum(axis=2)
    allowed = tried > 0
    p = np.zeros_like(counts)
    p[allowed] = counts[allowed] / tried[allowed][:, None]
    idx = np.arange(n_states)
    for act in range(n_actions):
        p[idx[~allowed[:, act]], act, idx[~allowed[:, act]]] = 1.0
    terminal = np.zeros(n_states, bool)
    terminal[s2[data.terminations]] = True
    unvisited = ~allowed.any(axis=1) & ~terminal
    return p, terminal | unvisited, allowed & ~terminal[:, None], int(unvisited.sum())


def _finite_states(data: Transitions, who: str) -> None:
    obs = data.observations
    if obs.ndim != 1 or obs.dtype.kind not in "iu":
        raise DataError(
            f"{who}: LPAL needs a finite MDP; expected integer states of shape (n,), got "
            f"{obs.dtype} observations of shape {obs.shape} (a continuous space: use MWAL, "
            "SCIRL or CSI there)"
        )


def _others(data: Transitions, expert: Transitions) -> Transitions | None:
    """``data`` without the expert's transitions where it starts with them (fit adds them)."""
    n = len(expert)
    if len(data) >= n and np.array_equal(data.observations[:n], expert.observations) and (
        np.array_equal(data.actions[:n], expert.actions)
    ):
        return data[n:] if len(data) > n else None
    return data


class LPAL(LearnerMixin):
    """Syed, Bowling & Schapire's LPAL on a finite MDP (module doc).

    Parameters
    ----------
    phi : feature map on integer states, or ndarray of shape (S, k)
    gamma : float
    transition_matrix : ndarray of shape (S, A, S), optional
        The exact model; None: estimated from counts in ``data``.
    terminal : ndarray of shape (S,), optional (with ``transition_matrix``)
    start_distribution : ndarray of shape (S,), optional
        Default: the weighted share of the expert data's episode starts.
    n_states, n_actions : int, optional
        Default: from ``transition_matrix``, else the largest index in the data + 1.
    data : Transitions, optional
        The batch the model is estimated from (default: the expert data), with the
        expert data added.
    estimator : FeatureExpectationEstimator, optional
        Gives ``mu_E``; default: exact when the model and ``expert_policy`` are given,
        else tabular LSTD-mu on the expert data (``ridge``) at the start distribution.
    ridge : float
    lp_solver : str, optional
        A cvxpy solver name; default HiGHS, else Clarabel.

    Attributes (after ``fit``)
    --------------------------
    result_ : LPResult
    policy_ : TabularStochasticPolicy
    reward_ : LinearReward with the dual weights
    value_ : float, ``v*`` (the LP's optimum)
    mu_expert_ : ndarray of shape (k,)
    n_unvisited_states_ : int (estimated model only; 0 otherwise)
    """

    def __init__(
        self,
        phi: Any,
        *,
        gamma: float,
        transition_matrix: np.ndarray | None = None,
        terminal: np.ndarray | None = None,
        start_distribution: np.ndarray | None = None,
        n_states: int | None = None,
        n_actions: int | None = None,
        data: Transitions | None = None,
        estimator: Any = None,
        ridge: float = 0.1,
        lp_solver: str | None = None,
        verbose: bool = False,
    ) -> None:
        self.phi = phi
        self.verbose = verbose
        self.gamma = gamma
        self.transition_matrix = transition_matrix
        self.terminal = terminal
        self.start_distribution = start_distribution
        self.n_states = n_states
        self.n_actions = n_actions
        self.data = data
        self.estimator = estimator
        self.ridge = ridge
        self.lp_solver = lp_solver

    @classmethod
    def from_problem(cls, problem: Any, **options: Any) -> LPAL:
        """LPAL on a :class:`~lstdmu.irl.BatchProblem` of a finite MDP: the model counted
        from the whole batch, ``mu_E`` by tabular LSTD-mu on the expert data."""
        options = {"ridge": problem.ridge, **options}
        return cls(
            problem.phi,
            gamma=problem.gamma,
            n_actions=problem.psi_sa.n_actions,
            data=_others(problem.data, problem.expert),
            **options,
        )

    def _model(self, expert: Transitions | None):
        if self.transition_matrix is not None:
            p = np.asarray(self.transition_matrix, dtype=np.float64)
            if p.ndim != 3:
                raise DataError(f"transition_matrix: expected shape (S, A, S), got {p.shape}")
            term = np.zeros(p.shape[0], bool) if self.terminal is None else self.terminal
            return p, np.asarray(term, bool), None, 0
        batch = expert if self.data is None else self.data
        if batch is None:
            raise DataError("LPAL: expected a transition_matrix or data to count, got neither")
        _finite_states(batch, "data")
        if self.data is not None and expert is not None:
            from ..data import concatenate

            batch = concatenate([self.data, expert])
        n_s = self.n_states
        if n_s is None:
            n_s = int(max(batch.observations.max(), batch.next_observations.max())) + 1
        n_a = int(batch.actions.max()) + 1 if self.n_actions is None else int(self.n_actions)
        batch.check_actions(n_a)
        if max(batch.observations.max(), batch.next_observations.max()) >= n_s:
            raise DataError(f"data: expected states in [0, {n_s}), got larger ones")
        return count_model(batch, int(n_s), n_a)

    def fit(self, expert_data: Transitions | None, *, expert_policy: Any = None) -> LPAL:
        """Solve the LP; returns ``self``."""
        if expert_data is not None:
            if not isinstance(expert_data, Transitions):
                raise DataError(
                    f"expert_data: expected lstdmu.Transitions, got {type(expert_data).__name__}"
                )
            _finite_states(expert_data, "expert_data")
        if not (np.isfinite(self.gamma) and 0.0 <= self.gamma < 1.0):
            raise DataError(f"gamma: expected a discount in [0, 1), got {self.gamma}")
        p, term, allowed, n_unvisited = self._model(expert_data)
        n_s = p.shape[0]
        if isinstance(self.phi, np.ndarray):
            phi_matrix = np.asarray(self.phi, dtype=np.float64)
            phi = (
                Tabular(n_s)
                if phi_matrix.shape == (n_s, n_s) and np.array_equal(phi_matrix, np.eye(n_s))
                else as_feature_map(lambda s, m=phi_matrix: m[np.asarray(s)])
            )
        else:
            phi = as_feature_map(self.phi)
            phi_matrix = np.asarray(phi(np.arange(n_s)), dtype=np.float64)
        alpha = self._alpha(expert_data, n_s)
        mu_e = self._mu_expert(expert_data, expert_policy, p, term, phi, phi_matrix, alpha)
        with progress(self.verbose, "LPAL: the linear program", 1) as advance:
            self.result_ = lpal_lp(
                p,
                term,
                phi_matrix,
                alpha,
                mu_e,
                float(self.gamma),
                allowed=allowed,
                solver=self.lp_solver,
            )
            advance()
        self.policy_ = self.result_.policy
        self.reward_ = LinearReward(self.result_.weights, phi, gamma=float(self.gamma))
        self.value_ = self.result_.value
        self.mu_expert_ = mu_e
        self.n_unvisited_states_ = n_unvisited
        return self

    def _alpha(self, expert: Transitions | None, n_s: int) -> np.ndarray:
        if self.start_distribution is not None:
            return np.asarray(self.start_distribution, dtype=np.float64)
        if expert is None or expert.n_episodes == 0:
            raise DataError(
                "start_distribution: expected one, or expert data with episode starts, got neither"
            )
        starts = expert.episode_starts
        alpha = np.bincount(
            expert.observations[starts], weights=expert.sample_weights[starts], minlength=n_s
        )
        return alpha / alpha.sum()

    def _mu_expert(self, expert, expert_policy, p, term, phi, phi_matrix, alpha) -> np.ndarray:
        if self.estimator is not None:
            return np.asarray(self.estimator.expert(expert, expert_policy), dtype=np.float64)
        if expert_policy is not None and self.transition_matrix is not None:
            probs = getattr(expert_policy, "probabilities", None)
            states = np.arange(p.shape[0])
            table = probs(states) if callable(probs) else expert_policy(states)
            return alpha @ exact.feature_expectations(p, table, phi_matrix, self.gamma, term)
        if expert is None:
            raise DataError("LPAL: expected expert data (or the model and expert_policy), got None")
        est = lstd_mu(expert, phi, Tabular(p.shape[0]), gamma=self.gamma, ridge=self.ridge)
        return alpha @ est(np.arange(p.shape[0]))
