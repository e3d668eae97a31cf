"""MWAL: multiplicative weights for apprenticeship learning (Syed & Schapire, NIPS 2007).

Apprenticeship learning as a zero-sum game: the learner picks a (mixed) policy
``psi``, nature picks reward weights ``w`` in the simplex over the ``k`` features,
and the learner is paid ``w . (mu(psi) - mu_E)``. Its value

    v* = max_psi min_w w . (mu(psi) - mu_E) = max_psi min_i (mu_i(psi) - mu_E,i)

is >= 0 (the expert is a candidate). MWAL (the paper's Algorithm 1) plays nature
with multiplicative weights and the learner by best responses::

    beta = 1 / (1 + sqrt(2 ln k / T)),  W^(1) = 1
    for t = 1..T:   w^(t) = W^(t) / sum_i W^(t)_i
                    psi^(t) = optimal policy for R = w^(t) . phi        (the solver)
                    mu^(t)  = mu(psi^(t))                               (the estimator)
                    W^(t+1)_i = W^(t)_i exp(ln(beta) G(i, mu^(t))),
                    G(i, mu) = ((1 - gamma)(mu_i - mu_E,i) + 2) / 4
    output: the mixture of psi^(1), ..., psi^(T), each with weight 1 / T.

With features in ``[0, 1]`` the losses ``G`` lie in ``[0, 1]``, and Freund & Schapire's
bound for multiplicative weights (1999, Corollary 4) with exact best responses and
exact ``mu`` gives (the paper's Theorem 2)::

    v* - 4 Delta_T / (1 - gamma) <= min_i (mubar_i - mu_E,i) <= v*
    v* <= (1/T) sum_t w^(t) . (mu^(t) - mu_E) <= v* + 4 Delta_T / (1 - gamma)

with ``mubar`` the mixture's feature expectation and ``Delta_T = sqrt(2 ln k / T) +
ln k / T``: the mixture's margin and the players' average payoff bracket the game
value. With LSTD-mu estimates (batch MWAL) the same loop runs on estimates.

Features outside [0, 1]
-----------------------
The method assumes ``phi_i(s)`` in ``[0, 1]``; ``fit`` checks this on every state of
an exact model (``phi_matrix``) or on the expert data's states, and refuses other
features unless ``scaling`` is given: ``"data"`` (the range seen there) or
``(low, high)`` (arrays of shape ``(k,)``). MWAL then runs on
``phi'(s) = (phi(s) - low) / (high - low)`` (0 for a constant feature) throughout:
the estimator and solver are copied with ``phi'`` (their ``phi`` or ``phi_matrix``
field), and ``reward_`` is in those features. An affine change of features is a
different game (a constant reward matters where episodes end), so it is not
done silently.

The terminal state: ``terminal="absorbing"`` or ``"self_loop"``
--------------------------------------------------------------
Syed & Schapire's game is set in an MDP whose episodes do not end. Nature's rewards
``w . phi`` are non-negative (``w`` in the simplex, ``phi`` in [0, 1]); where reaching a
terminal state ends the episode with nothing after it (SPEC's convention, the
terminal state's features counted once), ending is worth 0, less than any such reward,
so every best response avoids the goal unless ``w`` puts about ``1 / (1 - gamma)``
times more weight on the goal's features than on the others, which multiplicative
weights reach only after very many rounds. On the GridWorld with exact ``mu`` and
value iteration the mixture of ``T = 100`` (or 1000) policies gets 2% (4%) of the
expert's value and its margin stays at -0.39; with the goal repeated forever it gets
99% (99.9%), margin -0.04 (-0.004). ``terminal="self_loop"`` plays the game in the MDP
whose terminal states repeat forever, in which the game is also invariant to the
offset of the ``[0, 1]`` scaling (every ``mu`` moves by ``c / (1 - gamma)``, and
``w`` sums to 1): the estimator's and solver's model (``transition_matrix`` /
``terminal`` fields) gets every terminal state made a self-loop, their ``data``
(``Transitions``) and the expert's data are rewritten by
:func:`self_loop_transitions`. ``"absorbing"`` (the class default, the game as the
estimator and solver define it) keeps them as they are; :meth:`MWAL.from_problem`
(the batch MWAL of ``lstdmu learn``) uses ``"self_loop"``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._params import CountedSolver, progress, short_repr
from ..data import Transitions
from ..errors import DataError
from ..features.maps import FeatureMap, ScaledFeatures, as_feature_map
from ..policies.base import MixturePolicy
from ..policies.rewards import LinearReward
from .abbeel_ng import resolve_estimator
from .learner import LearnerMixin

__all__ = [
    "MWAL",
    "MWALResult",
    "ScaledFeatures",
    "mwal_beta",
    "mwal_bound",
    "mwal_losses",
    "run_mwal",
    "self_loop_model",
    "self_loop_transitions",
]

TERMINAL = ("absorbing", "self_loop")


def self_loop_model(p: np.ndarray, terminal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(P', terminal')``: every terminal state made a self-loop (``P'[s_T, a, s_T] = 1``)
    and no state terminal. ``p`` (S, A, S), ``terminal`` (S,) bool."""
    p = np.array(p, dtype=np.float64)
    idx = np.flatnonzero(np.asarray(terminal, dtype=bool))
    p[idx] = 0.0
    p[idx, :, idx] = 1.0
    return p, np.zeros(p.shape[0], dtype=bool)


def self_loop_transitions(data: Transitions, n_actions: int) -> Transitions:
    """The batch of the MDP whose terminal states repeat forever.

    Every terminated transition ``(s, a, s_T)`` becomes a continuing one, followed (in
    its episode) by ``(s_T, b, s_T)`` for every action ``b``, not terminated, with its
    weight: tabular LSTD on the result is exact for the self-loop MDP (``mu(s_T, b) =
    phi(s_T) / (1 - gamma)``). ``n + n_terminated * n_actions`` transitions; the episode
    starts are kept (the added ones start none); recorded rewards are dropped (the
    terminal state's reward is not in the data; MWAL uses state rewards).
    """
    term = np.asarray(data.terminations, dtype=bool)
    if not term.any():
        return data.replace(rewards=None)
    n, n_a = len(data), int(n_actions)
    idx = np.flatnonzero(term)
    # row order: each original row, then the loops of its terminal state when it has one
    extra = np.where(term, n_a, 0)
    src = np.repeat(np.arange(n), 1 + extra)
    is_loop = np.ones(len(src), dtype=bool)
    first = np.concatenate([[0], np.cumsum(1 + extra)[:-1]])
    is_loop[first] = False
    loop_action = np.zeros(len(src), dtype=np.int64)
    loop_action[is_loop] = np.tile(np.arange(n_a), idx.size)
    obs = data.observations[src].copy()
    nxt = data.next_observations[src].copy()
    obs[is_loop] = data.next_observations[src[is_loop]]
    actions = np.where(is_loop, loop_action, data.actions[src])
    starts = np.zeros(len(src), dtype=bool)
    starts[first] = data.episode_starts
    weights = None if data.weights is None else data.weights[src]
    return Transitions(
        observations=obs,
        actions=actions,
        next_observations=nxt,
        terminations=np.zeros(len(src), dtype=bool),
        truncations=np.where(is_loop, False, data.truncations[src]),
        episode_starts=starts,
        weights=weights,
    )


def _with_self_loop(obj: Any, n_actions: int | None, who: str) -> Any:
    """``obj`` (an estimator or solver dataclass) in the self-loop MDP."""
    if not dataclasses.is_dataclass(obj):
        raise DataError(
            f"terminal='self_loop': expected the {who} as a dataclass with transition_matrix "
            f"and terminal, or data (Transitions), fields, got {type(obj).__name__}"
        )
    names = {f.name for f in dataclasses.fields(obj)}
    changes: dict[str, Any] = {}
    if {"transition_matrix", "terminal"} <= names:
        changes["transition_matrix"], changes["terminal"] = self_loop_model(
            obj.transition_matrix, obj.terminal
        )
    elif "data" in names and obj.data is not None:
        if not isinstance(obj.data, Transitions):
            raise DataError(
                f"terminal='self_loop': expected the {who}'s data as Transitions (to add the "
                f"terminal states' loops), got {type(obj.data).__name__}"
            )
        changes["data"] = self_loop_transitions(obj.data, n_actions)
    else:
        raise DataError(
            f"terminal='self_loop': expected the {who} with transition_matrix and terminal, "
            f"or data, fields, got {type(obj).__name__} with neither"
        )
    return dataclasses.replace(obj, **changes)


def mwal_beta(k: int, n_iter: int) -> float:
    """``beta = 1 / (1 + sqrt(2 ln k / T))``."""
    return 1.0 / (1.0 + np.sqrt(2.0 * np.log(k) / n_iter))


def mwal_bound(k: int, n_iter: int, gamma: float) -> float:
    """``4 Delta_T / (1 - gamma)``, ``Delta_T = sqrt(2 ln k / T) + ln k / T`` (module doc)."""
    delta = np.sqrt(2.0 * np.log(k) / n_iter) + np.log(k) / n_iter
    return float(4.0 * delta / (1.0 - gamma))


def mwal_losses(mu: np.ndarray, mu_expert: np.ndarray, gamma: float) -> np.ndarray:
    """``G(i, mu) = ((1 - gamma)(mu_i - mu_E,i) + 2) / 4``, shape ``(k,)``."""
    return ((1.0 - gamma) * (np.asarray(mu) - np.asarray(mu_expert)) + 2.0) / 4.0


@dataclass(frozen=True, eq=False)
class MWALResult:
    """What :func:`run_mwal` returns.

    Attributes
    ----------
    weights : ndarray of shape (T, k)
        ``w^(t)``, each on the simplex.
    policies : list of T policies ``psi^(t)``
    mus : ndarray of shape (T, k)
        ``mu^(t)``.
    mu_expert : ndarray of shape (k,)
    beta : float
    """

    __repr__ = short_repr

    weights: np.ndarray
    policies: list[Any]
    mus: np.ndarray
    mu_expert: np.ndarray
    beta: float

    @property
    def mixture_mu(self) -> np.ndarray:
        """``mubar = (1/T) sum_t mu^(t)``, the mixture's feature expectation."""
        return self.mus.mean(axis=0)

    @property
    def margin(self) -> float:
        """``min_i (mubar_i - mu_E,i)``: the lower end of the game-value bracket."""
        return float(np.min(self.mixture_mu - self.mu_expert))

    @property
    def average_payoff(self) -> float:
        """``(1/T) sum_t w^(t) . (mu^(t) - mu_E)``: the upper end of the bracket."""
        return float(np.mean(np.sum(self.weights * (self.mus - self.mu_expert), axis=1)))

    def mixture(self) -> MixturePolicy:
        """The uniform mixture of ``psi^(1..T)``."""
        n = len(self.policies)
        return MixturePolicy(self.policies, np.full(n, 1.0 / n))


def run_mwal(
    mu_expert: np.ndarray,
    estimate: Callable[[Any], np.ndarray],
    solve: Callable[[LinearReward], Any],
    phi: FeatureMap,
    *,
    gamma: float,
    n_iter: int,
) -> MWALResult:
    """MWAL's loop on plain callables (module doc): ``estimate(policy) -> mu (k,)``,
    ``solve(reward) -> policy``."""
    mu_e = np.asarray(mu_expert, dtype=np.float64)
    if mu_e.ndim != 1 or mu_e.size == 0:
        raise DataError(f"mu_expert: expected shape (k,) with k >= 1, got {mu_e.shape}")
    if int(n_iter) < 1:
        raise DataError(f"n_iter: expected an integer >= 1, got {n_iter}")
    k, t_max = mu_e.size, int(n_iter)
    beta = mwal_beta(k, t_max)
    log_w = np.zeros(k)  # log W: the products of many betas stay representable
    weights, policies, mus = [], [], []
    for _ in range(t_max):
        w = np.exp(log_w - log_w.max())
        w /= w.sum()
        policy = solve(LinearReward(w, phi))
        mu = np.asarray(estimate(policy), dtype=np.float64)
        if mu.shape != mu_e.shape:
            raise DataError(f"estimate(policy): expected shape {mu_e.shape}, got {mu.shape}")
        weights.append(w)
        policies.append(policy)
        mus.append(mu)
        log_w += np.log(beta) * mwal_losses(mu, mu_e, gamma)
    return MWALResult(np.stack(weights), policies, np.stack(mus), mu_e, beta)


def _feature_values(estimator: Any, phi: FeatureMap, data: Transitions | None) -> tuple:
    """The features MWAL can check, and where they come from."""
    matrix = getattr(estimator, "phi_matrix", None)
    if matrix is not None:
        return np.asarray(matrix, dtype=np.float64), "every state of the model (phi_matrix)"
    if data is None:
        raise DataError(
            "MWAL: expected expert data (or an estimator with phi_matrix) to check that the "
            "features lie in [0, 1], got neither"
        )
    obs = np.concatenate([data.observations, data.next_observations])
    return np.asarray(phi(obs), dtype=np.float64), "the expert data's states"


def _with_phi(obj: Any, scaled: ScaledFeatures, who: str) -> Any:
    if not dataclasses.is_dataclass(obj):
        if getattr(obj, "phi", None) is None and getattr(obj, "phi_matrix", None) is None:
            return obj  # nothing phi-dependent to rebuild (e.g. a reward-callable solver)
        raise DataError(
            f"scaling: expected the {who} as a dataclass with a phi or phi_matrix field (to "
            f"rebuild it on the scaled features), got {type(obj).__name__}"
        )
    names = {f.name for f in dataclasses.fields(obj)}
    changes: dict[str, Any] = {}
    if "phi" in names:
        changes["phi"] = scaled
    if "phi_matrix" in names:
        changes["phi_matrix"] = scaled.scale(np.asarray(obj.phi_matrix, dtype=np.float64))
    return dataclasses.replace(obj, **changes) if changes else obj


def _n_actions(*objs: Any) -> int | None:
    for obj in objs:
        sa = getattr(obj, "psi_sa", None)
        if sa is not None:
            return int(sa.n_actions)
        p = getattr(obj, "transition_matrix", None)
        if p is not None:
            return int(np.shape(p)[1])
    return None


class MWAL(LearnerMixin):
    """Syed & Schapire's MWAL with pluggable estimator and solver (module doc).

    Parameters
    ----------
    estimator : FeatureExpectationEstimator (``LSTDEstimator`` for batch MWAL)
    solver : MDPSolver
    phi : feature map with ``k`` features in [0, 1]
    gamma : float
    n_iter : int
        ``T``.
    scaling : None, "data" or (low, high)
        How features outside [0, 1] are mapped there (module doc); None refuses them.
    terminal : "absorbing" (default) or "self_loop"
        The game in the MDP as the estimator and solver define it, or in the one whose
        terminal states repeat forever (module doc).

    Attributes (after ``fit``)
    --------------------------
    result_ : MWALResult
    policy_ : MixturePolicy, the uniform mixture of the T policies
    reward_ : LinearReward with the average weights ``(1/T) sum_t w^(t)``
    features_ : the features MWAL ran on (``phi`` or its ScaledFeatures)
    game_value_bounds_ : (margin, average payoff), the bracket of ``v*``
    bound_ : float, ``4 Delta_T / (1 - gamma)``
    """

    def __init__(
        self,
        estimator: Any,
        solver: Any,
        phi: Any,
        *,
        gamma: float,
        n_iter: int = 100,
        scaling: Any = None,
        terminal: str = "absorbing",
        verbose: bool = False,
    ) -> None:
        self.estimator = estimator
        self.verbose = verbose
        self.solver = solver
        self.phi = phi
        self.gamma = gamma
        self.n_iter = n_iter
        self.scaling = scaling
        self.terminal = terminal

    @classmethod
    def from_problem(cls, problem: Any, **options: Any) -> MWAL:
        """Batch MWAL on a :class:`~lstdmu.irl.BatchProblem`: every ``mu`` by LSTD-mu,
        every MDP by LSPI on the batch (prepared once); features scaled to [0, 1] over
        the expert data's states unless ``scaling`` says otherwise; the game in the
        self-loop MDP (``terminal="self_loop"``) unless ``terminal`` says otherwise."""
        options = {"scaling": "data", "terminal": "self_loop", **options}
        # self_loop: fit rewrites the data (then estimator and solver each prepare it once)
        data = problem.data if options["terminal"] == "self_loop" else problem.prepared()
        estimator, solver = problem.lstd_estimator(data), problem.mdp_solver(data)
        return cls(estimator, solver, problem.phi, gamma=problem.gamma, **options)

    def _features(self, expert_data: Transitions | None) -> tuple[FeatureMap, Any, Any]:
        phi = as_feature_map(self.phi)
        values, where = _feature_values(self.estimator, phi, expert_data)
        if self.scaling is None:
            lo, hi = float(values.min()), float(values.max())
            if lo < 0.0 or hi > 1.0:
                raise DataError(
                    "phi: expected features in [0, 1] (MWAL's assumption), got values in "
                    f"[{lo:.4g}, {hi:.4g}] on {where}; pass scaling='data' or "
                    "scaling=(low, high) to map them to [0, 1]"
                )
            return phi, self.estimator, self.solver
        if isinstance(self.scaling, str):
            if self.scaling != "data":
                raise DataError(
                    f"scaling: expected None, 'data' or (low, high), got {self.scaling!r}"
                )
            low, high = values.min(axis=0), values.max(axis=0)
        else:
            try:
                low, high = (
                    np.broadcast_to(np.asarray(b, float), values.shape[1:]) for b in self.scaling
                )
            except (TypeError, ValueError) as exc:
                raise DataError(
                    f"scaling: expected (low, high) of shape {values.shape[1:]}, "
                    f"got {self.scaling!r}"
                ) from exc
            if np.any(high < low):
                raise DataError("scaling: expected high >= low for every feature")
        scaled = ScaledFeatures(phi, low, high)
        sv = scaled.scale(values)
        if sv.min() < -1e-12 or sv.max() > 1 + 1e-12:
            raise DataError(
                f"scaling: expected (low, high) to contain the features on {where}, got scaled "
                f"values in [{sv.min():.4g}, {sv.max():.4g}]"
            )
        return (
            scaled,
            _with_phi(self.estimator, scaled, "estimator"),
            _with_phi(self.solver, scaled, "solver"),
        )

    def fit(self, expert_data: Transitions | None, *, expert_policy: Any = None) -> MWAL:
        """Run MWAL on the expert's data (or policy, for estimators that simulate or
        solve a model); returns ``self``."""
        if not (np.isfinite(self.gamma) and 0.0 <= self.gamma < 1.0):
            raise DataError(f"gamma: expected a discount in [0, 1), got {self.gamma}")
        if self.terminal not in TERMINAL:
            raise DataError(f"terminal: expected one of {TERMINAL}, got {self.terminal!r}")
        phi, estimator, solver = self._features(expert_data)
        if self.terminal == "self_loop":
            n_a = _n_actions(estimator, solver)
            estimator = _with_self_loop(estimator, n_a, "estimator")
            solver = _with_self_loop(solver, n_a, "solver")
            if expert_data is not None:
                expert_data = self_loop_transitions(expert_data, n_a or 1)
        estimator = resolve_estimator(estimator, expert_data)
        mu_e = estimator.expert(expert_data, expert_policy)
        with progress(self.verbose, "MWAL", int(self.n_iter)) as advance:
            self.result_ = run_mwal(mu_e, estimator.policy, CountedSolver(solver, advance).solve,
                                    phi, gamma=float(self.gamma), n_iter=self.n_iter)  # fmt: skip
        self.features_ = phi
        self.policy_ = self.result_.mixture()
        self.reward_ = LinearReward(
            self.result_.weights.mean(axis=0), phi, terminal=self.terminal, gamma=float(self.gamma)
        )
        self.game_value_bounds_ = (self.result_.margin, self.result_.average_payoff)
        self.bound_ = mwal_bound(mu_e.size, int(self.n_iter), float(self.gamma))
        return self
