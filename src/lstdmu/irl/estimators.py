"""Feature-expectation estimators: ``mu(s0)`` of the expert and of any policy.

Each satisfies :class:`lstdmu.irl.base.FeatureExpectationEstimator`:

- :class:`LSTDEstimator`: LSTD-mu and state-action LSTD-mu on a batch (no simulator,
  no model; Klein et al. 2011). It warns (:class:`UnboundedEstimateWarning`) when an
  estimate leaves the interval every feature expectation lies in.
- :class:`AveragerEstimator`: kNN fitted-Q evaluation of the vector reward ``phi`` on a
  batch (:mod:`lstdmu.td.averagers`): bounded off-policy, exact on tabular data.
- :class:`MonteCarloEstimator`: rollouts in a simulator (Abbeel & Ng 2004).
- :class:`ExactEstimator`: a finite MDP's exact values by linear algebra.
"""

from __future__ import annotations

import warnings
from dataclasses import KW_ONLY, dataclass, replace
from functools import cached_property
from typing import Any

import numpy as np

from .._params import short_repr
from ..data import Transitions
from ..errors import DataError, LstdmuWarning
from ..features.design import matmul
from ..features.maps import FeatureMap, StateAction, Tabular, as_feature_map
from ..interaction.rollouts import montecarlo_mu, montecarlo_mu_many
from ..policies.base import GreedyPolicy, MixturePolicy, check_actions, greedy_actions
from ..td import averagers, exact
from ..td.lstd import PreparedData, lstd_mu, lstd_mu_q, prepare

__all__ = [
    "DEFAULT_ESTIMATOR",
    "ESTIMATORS",
    "AveragerEstimator",
    "ExactEstimator",
    "LSTDEstimator",
    "MonteCarloEstimator",
    "UnboundedEstimateWarning",
    "make_estimator",
    "trajectory_mu",
]


class UnboundedEstimateWarning(LstdmuWarning):
    """An estimated feature expectation lies outside the interval every true one lies in
    (:func:`lstdmu.td.averagers.feature_bounds`): the estimate is biased (typically
    off-policy LSTD-mu, whose projected operator is no contraction)."""


# Measured on the pendulum (benchmarks/selection.py, ridge table, 20 runs): the expert's
# bias-feature expectation (truth 10.00) from D_E + 3000 random transitions.
_RIDGE_NOTE = (
    "off-policy LSTD-mu overestimates good policies' features (pendulum, D_E + 3000 random "
    "transitions: the expert's bias feature, truly 10.0, comes out 10.7 at ridge 0, 16.1 at "
    "ridge 0.1, 12.7 at ridge 10; the averager gives 10.0)"
)


def _observation_features(phi: FeatureMap, parts: list[Transitions]) -> np.ndarray:
    return np.concatenate(
        [phi(p.observations) for p in parts] + [phi(p.next_observations) for p in parts]
    )


def check_bounds(
    mu: np.ndarray, bounds: tuple[np.ndarray, np.ndarray], what: str, *, stacklevel: int = 3
) -> None:
    """Warn (:class:`UnboundedEstimateWarning`) if a component of ``mu`` (p,) leaves
    ``bounds`` (two arrays (p,)), naming the first such component and the fixes (the
    values are left out of the message, so that Python shows it once per place)."""
    lo, hi = bounds
    slack = 1e-6 * np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))
    out = np.flatnonzero((mu < lo - slack) | (mu > hi + slack))
    if out.size:
        i = int(out[0])
        # no values in the text: a loop of many estimates warns once per component
        warnings.warn(
            f"{what}: component {i} of the estimated feature expectation leaves the interval "
            "every true one lies in ([min phi, max phi] / (1 - gamma) over the data); "
            f"{_RIDGE_NOTE}. Fix: the bounded averager estimator (AveragerEstimator, "
            "estimator 'averager'), more on-policy data, or another ridge",
            UnboundedEstimateWarning,
            stacklevel=stacklevel,
        )


def _starts(start_observations: np.ndarray | None, data: Transitions | None) -> np.ndarray:
    if start_observations is not None:
        s = np.asarray(start_observations)
        if len(s) == 0:
            raise DataError("start_observations: expected at least one start state, got none")
        return s
    if data is None or data.n_episodes == 0:
        raise DataError(
            "start states: expected start_observations, or expert data with episode starts"
        )
    return data.start_observations


@dataclass(eq=False)
class LSTDEstimator:
    """Batch, off-policy, model-free: LSTD-mu on the expert's transitions for ``mu_E``,
    state-action LSTD-mu on ``data`` for every other policy (Klein et al. 2011).

    ``mu(s0)`` is the mean of ``mu_hat`` over ``start_observations``. Left ``None``, the
    first states of the expert data's episodes: ``expert()`` takes them from its
    argument, and :meth:`for_expert` gives the copy whose ``policy()`` uses them too
    (the learners call it), so no call depends on an earlier one.

    ``bound_check`` (default True): warn with :class:`UnboundedEstimateWarning` when a
    component of an estimate leaves ``[min(m, m/(1-gamma)), max(M, M/(1-gamma))]``
    (``m``, ``M``: that feature's minimum and maximum over the data's observations),
    where no true feature expectation can be. Off-policy state-action LSTD-mu does
    leave it: its projected operator is no contraction, and on the pendulum it
    overestimates the expert's bias feature (truly 10.00) from D_E + 3000 random
    transitions as 10.66 at ridge 0, 14.9 at 0.01, 16.1 at 0.1, 13.7 at 1 and 12.7 at
    10 (means of 20 runs, ``benchmarks/selection.py``; on-policy LSTD-mu on D_E: 9.98);
    the averager (:class:`AveragerEstimator`) cannot (10.00).
    """

    __repr__ = short_repr

    phi: FeatureMap
    psi: FeatureMap
    psi_sa: StateAction
    _: KW_ONLY
    gamma: float
    data: Transitions | PreparedData | None = None
    ridge: float = 0.1
    start_observations: np.ndarray | None = None
    truncation_as_terminal: bool = False
    bound_check: bool = True

    def for_expert(self, expert_data: Transitions | None) -> LSTDEstimator:
        """This estimator with the start states resolved from ``expert_data``."""
        if self.start_observations is not None or expert_data is None:
            return self
        return replace(self, start_observations=_starts(None, expert_data))

    @cached_property
    def prepared(self) -> PreparedData:
        """``data`` prepared once for the state-action systems (cached on first use)."""
        if self.data is None:
            raise DataError("LSTDEstimator: expected data to evaluate policies on, got None")
        if isinstance(self.data, PreparedData):
            return self.data
        return prepare(self.data, self.psi_sa, truncation_as_terminal=self.truncation_as_terminal)

    @cached_property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The interval of :func:`lstdmu.td.averagers.feature_bounds` over ``data``'s
        observations and next observations (cached on first use)."""
        parts = [qc.chunk for qc in self.prepared.chunks]
        return averagers.feature_bounds(
            _observation_features(as_feature_map(self.phi), parts), self.gamma
        )

    def expert(self, expert_data: Transitions | None, expert_policy: Any = None) -> np.ndarray:
        if expert_data is None:
            raise DataError("LSTDEstimator: expected expert transitions, got None")
        est = lstd_mu(
            expert_data,
            self.phi,
            self.psi,
            gamma=self.gamma,
            ridge=self.ridge,
            truncation_as_terminal=self.truncation_as_terminal,
        )
        mu = est.at_start(_starts(self.start_observations, expert_data))
        if self.bound_check:
            phi = as_feature_map(self.phi)
            bounds = averagers.feature_bounds(_observation_features(phi, [expert_data]), self.gamma)
            check_bounds(mu, bounds, "LSTD-mu on the expert's data")
        return mu

    def policy(self, policy: Any) -> np.ndarray:
        if self.start_observations is None:
            raise DataError(
                "LSTDEstimator.policy: expected start_observations (or the copy from "
                "for_expert(expert_data), which takes the expert's episode starts), got None"
            )
        est = lstd_mu_q(
            self.prepared,
            policy,
            self.phi,
            self.psi_sa,
            gamma=self.gamma,
            ridge=self.ridge,
            truncation_as_terminal=self.truncation_as_terminal,
        )
        mu = est.at_start(_starts(self.start_observations, None))
        if self.bound_check:
            check_bounds(mu, self.bounds, "state-action LSTD-mu of a policy")
        return mu


def _probabilities(policy: Any, observations: np.ndarray, n_actions: int) -> np.ndarray:
    """``pi(a | s)`` of a policy on a batch, shape ``(n, n_actions)`` (one-hot rows for a
    deterministic one)."""
    probs_fn = getattr(policy, "probabilities", None)
    n = len(observations)
    if callable(probs_fn):
        p = np.asarray(probs_fn(observations), dtype=np.float64)
        if p.shape != (n, n_actions) or np.any(p < 0) or not np.allclose(p.sum(axis=1), 1.0):
            raise DataError(
                f"policy.probabilities: expected non-negative ({n}, {n_actions}) rows summing "
                f"to 1, got shape {p.shape}"
            )
        return p
    if not callable(policy):
        raise DataError(f"policy: expected a callable on observations, got {type(policy).__name__}")
    a = check_actions(policy(observations), n, n_actions)
    out = np.zeros((n, n_actions))
    out[np.arange(n), a] = 1.0
    return out


@dataclass(frozen=True, eq=False)
class _AveragerBatch:
    """A batch prepared for the averager: cells of its next states and of the start states."""

    next_cells: averagers.Averages  # queries: the n next states
    start_cells: averagers.Averages  # queries: the start states
    targets: np.ndarray  # (n, p)
    alive: np.ndarray  # (n,) bool
    next_observations: np.ndarray
    start_observations: np.ndarray

    @property
    def query_observations(self) -> tuple[np.ndarray, np.ndarray]:
        return self.next_observations, self.start_observations


@dataclass(eq=False)
class AveragerEstimator:
    """Bounded off-policy feature expectations: kNN fitted-Q evaluation of ``phi``.

    ``policy(pi)``: Eq. (1) of :mod:`lstdmu.td.averagers` on ``data``: each transition's
    bootstrap ``mu(s', pi(s'))`` is the (weighted) mean of ``mu`` over the ``k`` nearest
    neighbours of ``s'`` among the batch's transitions with that action, on standardised
    states; the fixed point is solved by one sparse LU (iterated on large batches). A
    ``gamma``-contraction: every estimate stays inside ``[min phi, max phi] / (1 - gamma)``.
    ``expert(expert_data)``: the same averager in state form on the expert's transitions
    (the behaviour's own feature expectation, as LSTD-mu), neighbours among the expert's
    states. ``mu(s0)`` is the mean over ``start_observations`` (default: the expert
    data's episode starts, resolved by :meth:`for_expert`, as for :class:`LSTDEstimator`).

    Parameters
    ----------
    phi : feature map (n, p)
        Reward features.
    gamma : float in [0, 1)
    data : Transitions
        The batch on which policies are evaluated (any behaviour).
    n_actions : int, optional
        Default: one more than the largest action in ``data``.
    k : int
        Neighbours per average (5). An action the policy takes with fewer than ``k``
        transitions in the data is a :class:`DataError`.
    basis : feature map, optional
        Where distances are measured: None for the observations themselves (integer
        observations are matched exactly, a finite state space), a :class:`Tabular` basis
        for exact same-state neighbours (the empirical model: exact on tabular data), any
        other map for kNN on its standardised outputs.
    start_observations, truncation_as_terminal : as :class:`LSTDEstimator`
    solver : "auto", "lu" or "iterate" (see :func:`lstdmu.td.averagers.averager_fixed_point`)

    Notes
    -----
    Neighbour structures are computed once per batch (on first use) and cached; a
    policy evaluation is then one sparse solve.
    """

    __repr__ = short_repr

    phi: FeatureMap
    _: KW_ONLY
    gamma: float
    data: Transitions | None = None
    n_actions: int | None = None
    k: int = 5
    basis: Any = None
    start_observations: np.ndarray | None = None
    truncation_as_terminal: bool = False
    solver: str = "auto"

    def for_expert(self, expert_data: Transitions | None) -> AveragerEstimator:
        """This estimator with the start states resolved from ``expert_data``."""
        if self.start_observations is not None or expert_data is None:
            return self
        return replace(self, start_observations=_starts(None, expert_data))

    # ------------------------------------------------------------------ helpers
    def exact(self, reference: np.ndarray) -> bool:
        """Exact same-state neighbours (a finite state space) rather than kNN: a
        :class:`Tabular` basis, or integer observations without a basis."""
        if isinstance(self.basis, Tabular):
            return True
        return self.basis is None and np.asarray(reference).dtype.kind in "iu"

    def _coordinates(self, obs: np.ndarray, reference: np.ndarray) -> np.ndarray:
        if self.exact(reference):
            return self.basis.indices(obs) if isinstance(self.basis, Tabular) else obs
        if self.basis is None:
            return averagers.standardise(obs, reference)
        f = as_feature_map(self.basis)
        return averagers.standardise(f(obs), f(reference))

    def _cells(
        self, points, actions, queries, n_actions: int, weights, reference
    ) -> averagers.Averages:
        x = self._coordinates(points, reference)
        q = self._coordinates(queries, reference)
        if self.exact(reference):
            return averagers.exact_averages(x, actions, q, n_actions=n_actions, weights=weights)
        return averagers.knn_averages(
            x, actions, q, n_actions=n_actions, k=self.k, weights=weights
        )

    def _prepare(
        self, data: Transitions, actions: np.ndarray, n_actions: int, starts: np.ndarray
    ) -> _AveragerBatch:
        gamma = float(self.gamma)
        if not 0.0 <= gamma < 1.0:
            raise DataError(f"gamma: expected a discount in [0, 1), got {self.gamma}")
        phi = as_feature_map(self.phi)
        absorbing = data.terminations | (data.truncations & bool(self.truncation_as_terminal))
        targets = averagers.averager_targets(
            phi(data.observations),
            phi(data.next_observations[data.terminations]),
            data.terminations,
            gamma,
        )
        ref = self.data.observations if self.data is not None else data.observations
        queries = np.concatenate([data.next_observations, np.asarray(starts)])
        cells = self._cells(data.observations, actions, queries, n_actions, data.weights, ref)
        n = len(data)
        return _AveragerBatch(
            cells.rows(0, n),
            cells.rows(n, len(queries)),
            targets,
            ~absorbing,
            data.next_observations,
            np.asarray(starts),
        )

    def _solve(self, batch: _AveragerBatch, probs_next, probs_start) -> np.ndarray:
        u = averagers.policy_operator(batch.next_cells, probs_next, batch.alive)
        u0 = averagers.policy_operator(
            batch.start_cells, probs_start, np.ones(len(probs_start), dtype=bool)
        )
        # mu(s0) = mean_i u0_i M mu: one adjoint solve (not p of them)
        w = np.asarray(u0.mean(axis=0)).ravel() @ batch.next_cells.matrix
        return averagers.averager_start_value(
            batch.targets, u, batch.next_cells.matrix, w, float(self.gamma), solver=self.solver
        )

    @property
    def action_count(self) -> int:
        if self.n_actions is not None:
            return int(self.n_actions)
        if self.data is None:
            raise DataError("AveragerEstimator: expected data to evaluate policies on, got None")
        return int(self.data.actions.max()) + 1

    @cached_property
    def prepared(self) -> _AveragerBatch:
        """``data``'s cells for its next states and the start states (cached on first use)."""
        if self.data is None:
            raise DataError("AveragerEstimator: expected data to evaluate policies on, got None")
        if not isinstance(self.data, Transitions):
            raise DataError(
                f"AveragerEstimator.data: expected Transitions, got {type(self.data).__name__}"
            )
        if self.start_observations is None:
            raise DataError(
                "AveragerEstimator.policy: expected start_observations (or the copy from "
                "for_expert(expert_data), which takes the expert's episode starts), got None"
            )
        self.data.check_actions(self.action_count)
        starts = _starts(self.start_observations, None)
        return self._prepare(self.data, self.data.actions, self.action_count, starts)

    # ---------------------------------------------------------------- contract
    def expert(self, expert_data: Transitions | None, expert_policy: Any = None) -> np.ndarray:
        if expert_data is None:
            raise DataError("AveragerEstimator: expected expert transitions, got None")
        starts = _starts(self.start_observations, expert_data)
        ref = self.data.observations if self.data is not None else expert_data.observations
        if not self.exact(ref) and len(expert_data) < int(self.k):
            raise DataError(
                f"AveragerEstimator.expert: expected at least k = {self.k} expert transitions "
                f"for a kNN average, got {len(expert_data)}"
            )
        batch = self._prepare(expert_data, np.zeros(len(expert_data), np.int64), 1, starts)
        ones = np.ones((len(expert_data), 1))
        return self._solve(batch, ones, np.ones((len(starts), 1)))

    def policy(self, policy: Any) -> np.ndarray:
        if isinstance(policy, MixturePolicy):  # one component per episode: mu mixes linearly
            mus = np.stack([self.policy(c) for c in policy.components])
            return policy.weights @ mus
        batch = self.prepared
        n_a = self.action_count
        if type(policy) is GreedyPolicy and policy.n_actions == n_a:
            probs = [self._greedy(policy, obs) for obs in (0, 1)]
        else:
            probs = [_probabilities(policy, o, n_a) for o in batch.query_observations]
        return self._solve(batch, *probs)

    #: base features of the query states kept per basis up to this many bytes
    base_cache_bytes = 1 << 29

    def _greedy(self, policy: GreedyPolicy, which: int) -> np.ndarray:
        """One-hot ``pi(s)`` of a greedy policy on the next (0) or start (1) states: its
        actions from the base features of those states, evaluated once per basis (the loop
        evaluates many greedy policies on one basis), the same products as its call."""
        base = policy.psi_sa.base
        obs = self.prepared.query_observations[which]
        cache = self.__dict__.setdefault("_base_designs", {})
        key = (id(base), which)
        hit = cache.get(key)
        if hit is not None and hit[0] is base:
            design = hit[1]
        else:
            x, single = policy._split(obs)  # the batch exactly as the policy's call sees it
            if single:
                return _probabilities(policy, obs, policy.n_actions)
            design = base.design(x)
            values = getattr(design, "values", None)
            if values is None or values.nbytes <= self.base_cache_bytes:
                cache[key] = (base, design)
        a = greedy_actions(matmul(design, policy.weights.reshape(policy.n_actions, -1).T))
        out = np.zeros((len(obs), policy.n_actions))
        out[np.arange(len(obs)), a] = 1.0
        return out

    def policies(self, policies: list[Any]) -> np.ndarray:
        """Many policies, shape ``(k, p)`` (the cells are shared)."""
        return np.stack([self.policy(p) for p in policies])


def trajectory_mu(data: Transitions, phi: FeatureMap, gamma: float) -> np.ndarray:
    """Abbeel & Ng's Monte-Carlo ``mu_E``: mean over the data's episodes of
    ``sum_t gamma^t phi(s_t)`` (plus the terminal state's features, once)."""
    if data.n_episodes == 0 or not data.episode_starts[0]:
        raise DataError("trajectory_mu: expected whole episodes, the first transition a start")
    ep = np.cumsum(data.episode_starts) - 1
    first = np.flatnonzero(data.episode_starts)
    t = np.arange(len(data)) - first[ep]
    disc = float(gamma) ** t
    f = as_feature_map(phi)(data.observations) * disc[:, None]
    term = np.flatnonzero(data.terminations)
    total = np.zeros((data.n_episodes, f.shape[1]))
    np.add.at(total, ep, f)
    if term.size:
        ft = as_feature_map(phi)(data.next_observations[term]) * (disc[term] * gamma)[:, None]
        np.add.at(total, ep[term], ft)
    return total.mean(axis=0)


@dataclass(eq=False)
class MonteCarloEstimator:
    """Abbeel & Ng's estimates, with a simulator: every policy by ``n_rollouts`` rollouts.

    ``expert_source``: ``"rollouts"`` (simulate the expert policy) or
    ``"trajectories"`` (average over the expert data's episodes).
    """

    __repr__ = short_repr

    simulator: Any
    phi: FeatureMap
    _: KW_ONLY
    gamma: float
    n_rollouts: int
    horizon: int
    seed: int | np.random.Generator
    expert_source: str = "rollouts"
    start_observations: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.expert_source not in ("rollouts", "trajectories"):
            raise DataError(
                f"expert_source: expected 'rollouts' or 'trajectories', got {self.expert_source!r}"
            )

    @cached_property
    def _generator(self) -> np.random.Generator:
        """One stream for every estimate (a Generator given as ``seed`` is used as is)."""
        return np.random.default_rng(self.seed)

    def _mc(self, policy: Any) -> np.ndarray:
        return montecarlo_mu(
            self.simulator,
            policy,
            self.phi,
            gamma=self.gamma,
            n_rollouts=self.n_rollouts,
            horizon=self.horizon,
            seed=self._generator,
            start_observations=self.start_observations,
        ).mean

    def expert(self, expert_data: Transitions | None, expert_policy: Any = None) -> np.ndarray:
        if self.expert_source == "trajectories":
            if expert_data is None:
                raise DataError("MonteCarloEstimator: expected expert trajectories, got None")
            return trajectory_mu(expert_data, self.phi, self.gamma)
        if expert_policy is None:
            raise DataError("MonteCarloEstimator: expert_source='rollouts' needs expert_policy")
        return self._mc(expert_policy)

    def policy(self, policy: Any) -> np.ndarray:
        return self._mc(policy)

    def policies(self, policies: list[Any]) -> np.ndarray:
        """Many policies at once (greedy ones simulated together), shape ``(k, p)``."""
        return montecarlo_mu_many(
            self.simulator,
            list(policies),
            self.phi,
            gamma=self.gamma,
            n_rollouts=self.n_rollouts,
            horizon=self.horizon,
            seed=self._generator,
        )


def _policy_table(policy: Any, n_states: int) -> np.ndarray:
    if isinstance(policy, MixturePolicy):
        raise DataError("exact evaluation of a mixture: evaluate its components and mix")
    probs = getattr(policy, "probabilities", None)
    states = np.arange(n_states)
    return np.asarray(probs(states)) if callable(probs) else np.asarray(policy(states))


@dataclass(eq=False)
class ExactEstimator:
    """Exact feature expectations of a finite MDP, ``mu(s0) = d0 . mu``.

    ``horizon=None``: the infinite-horizon ones; an integer: the episodic task cut
    after that many actions (the GridWorld's 20 steps).
    """

    __repr__ = short_repr

    transition_matrix: np.ndarray
    terminal: np.ndarray
    phi_matrix: np.ndarray  # (S, p)
    _: KW_ONLY
    gamma: float
    start_distribution: np.ndarray
    horizon: int | None = None

    def policy(self, policy: Any) -> np.ndarray:
        table = _policy_table(policy, len(self.terminal))
        if self.horizon is None:
            mu = exact.feature_expectations(
                self.transition_matrix, table, self.phi_matrix, self.gamma, self.terminal
            )
        else:
            mu = exact.feature_expectations_finite_horizon(
                self.transition_matrix,
                table,
                self.phi_matrix,
                self.gamma,
                self.horizon,
                self.terminal,
            )
        return self.start_distribution @ mu

    def expert(self, expert_data: Transitions | None, expert_policy: Any = None) -> np.ndarray:
        if expert_policy is None:
            raise DataError("ExactEstimator: expected expert_policy, got None")
        return self.policy(expert_policy)


DEFAULT_ESTIMATOR = "averager"  # the measured best batch estimator (benchmarks/selection.py)

ESTIMATORS: dict[str, type] = {
    "lstd": LSTDEstimator,
    "averager": AveragerEstimator,
}


def make_estimator(
    name: str = DEFAULT_ESTIMATOR,
    *,
    phi: FeatureMap,
    psi_sa: StateAction,
    gamma: float,
    data: Transitions,
    psi: FeatureMap | None = None,
    ridge: float = 0.1,
    start_observations: np.ndarray | None = None,
    truncation_as_terminal: bool = False,
    **options: Any,
) -> Any:
    """A batch estimator by name (``ESTIMATORS``; default ``DEFAULT_ESTIMATOR``), from the
    settings the batch estimators share: ``"lstd"`` (:class:`LSTDEstimator`; ``psi``
    defaults to ``psi_sa.base``) or ``"averager"`` (:class:`AveragerEstimator`,
    ``n_actions`` from ``psi_sa``; ``ridge`` unused). ``options`` go to the class
    (``k``, ``basis``, ``bound_check``, ...)."""
    if name not in ESTIMATORS:
        raise DataError(f"estimator: expected one of {sorted(ESTIMATORS)}, got {name!r}")
    if name == "lstd":
        return LSTDEstimator(
            phi,
            psi_sa.base if psi is None else psi,
            psi_sa,
            gamma=gamma,
            data=data,
            ridge=ridge,
            start_observations=start_observations,
            truncation_as_terminal=truncation_as_terminal,
            **options,
        )
    return AveragerEstimator(
        phi,
        gamma=gamma,
        data=data,
        n_actions=psi_sa.n_actions,
        start_observations=start_observations,
        truncation_as_terminal=truncation_as_terminal,
        **options,
    )
