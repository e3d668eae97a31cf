"""MDP solvers for a linear state reward; each satisfies :class:`lstdmu.irl.base.MDPSolver`.

- :class:`LSPISolver`: LSPI on a fixed batch (model-free; the paper's).
- :class:`FQISolver`: fitted Q-iteration with extremely randomised trees (Ernst, Geurts &
  Wehenkel 2005, JMLR 6), on a fixed batch.
- :class:`KernelSolver`: the batch as a finite MDP over its own transitions (Ormoneit &
  Sen 2002): ``Q(s, a)`` a kernel average of the backed-up values of the ``k`` nearest
  transitions with action ``a``; on integer (tabular) states the cells are the exact
  matches, so it solves the batch's empirical MDP exactly.
- :class:`ValueIterationSolver`: value iteration on a finite MDP's exact model.

The batch solvers see one scalar reward per transition, SPEC 2's convention
(:func:`transition_rewards`): ``r_t = R(s_t) + gamma term_t R(s'_t)``, nothing
bootstraps after an absorbing transition. Each registers itself as a ``"solver"``
(:mod:`lstdmu.registry`); :func:`make_solver` builds one from a batch by name (``SOLVERS``:
``"lspi"``, ``"fqi"``, ``"kernel"``, and a user's own, registered with
``@register("solver", NAME)`` and a classmethod ``from_batch``), as ``lstdmu learn
--solver`` does. ``"value-iteration"`` needs a finite MDP's exact model, not a batch.
"""

from __future__ import annotations

import dataclasses
import inspect
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import KW_ONLY, dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import scipy.sparse as sp

from .. import registry
from .._params import short_repr
from ..data import Transitions
from ..errors import DataError
from ..features.maps import StateAction
from ..policies.base import TabularPolicy, greedy_actions
from ..policies.nonparametric import KernelQPolicy, TreeQPolicy, kernel_cells
from ..policies.rewards import LinearReward
from ..td import exact
from ..td.averagers import (
    LU_MAX_ROWS,
    Averages,
    averager_fixed_point,
    exact_averages,
    policy_operator,
)
from ..td.lspi import lspi
from ..td.lstd import PreparedData, prepare

__all__ = [
    "SOLVERS",
    "FQISolver",
    "KernelSolver",
    "LSPISolver",
    "ValueIterationSolver",
    "batch_solvers",
    "check_solver_options",
    "make_solver",
    "solver_options",
    "transition_rewards",
]


@registry.register("solver", "lspi")
@dataclass(eq=False)
class LSPISolver:
    """LSPI on a fixed batch of transitions (prepared once, reused for every reward);
    ``eps``, ``max_iter`` and ``stop`` (the stopping rule) as in :func:`lstdmu.lspi`."""

    __repr__ = short_repr

    data: Transitions | PreparedData
    psi_sa: StateAction
    _: KW_ONLY
    gamma: float
    ridge: float = 0.1
    eps: float = 0.1
    max_iter: int = 20
    truncation_as_terminal: bool = False
    stop: str = "relative"

    @cached_property
    def prepared(self) -> PreparedData:
        """``data`` prepared once for every reward (cached on first use)."""
        if isinstance(self.data, PreparedData):
            return self.data
        return prepare(self.data, self.psi_sa, truncation_as_terminal=self.truncation_as_terminal)

    @classmethod
    def from_batch(
        cls,
        data: Transitions | PreparedData,
        *,
        psi_sa: StateAction,
        gamma: float,
        truncation_as_terminal: bool = False,
        **options: Any,
    ) -> LSPISolver:
        """:func:`make_solver`'s constructor (``options``: ridge, eps, max_iter, stop)."""
        return cls(data, psi_sa, gamma=gamma, truncation_as_terminal=truncation_as_terminal,
                   **options)  # fmt: skip

    def solve(self, reward: LinearReward) -> Any:
        return lspi(
            self.prepared,
            reward,
            self.psi_sa,
            gamma=self.gamma,
            ridge=self.ridge,
            eps=self.eps,
            max_iter=self.max_iter,
            truncation_as_terminal=self.truncation_as_terminal,
            stop=self.stop,
        ).policy


@registry.register("solver", "value-iteration")
@dataclass(eq=False)
class ValueIterationSolver:
    """Exact optimal policy of a finite MDP for ``R(s) = theta . phi(s)``."""

    __repr__ = short_repr

    transition_matrix: np.ndarray
    terminal: np.ndarray
    phi_matrix: np.ndarray
    _: KW_ONLY
    gamma: float

    def solve(self, reward: LinearReward) -> TabularPolicy:
        r = self.phi_matrix @ reward.theta
        _, _, best = exact.value_iteration(self.transition_matrix, r, self.gamma, self.terminal)
        return TabularPolicy(best, n_actions=self.transition_matrix.shape[1])


# ----------------------------------------------------------------------------- batch solvers
def transition_rewards(
    data: Transitions,
    reward: Callable[[np.ndarray], np.ndarray] | None,
    gamma: float,
    *,
    terminal_weight: float | None = None,
) -> np.ndarray:
    """One scalar per transition, SPEC 2: ``r_t = R(s_t) + gamma term_t R(s'_t)`` (the
    terminal state's reward once; ``terminal_weight`` replaces ``gamma``, e.g.
    ``gamma / (1 - gamma)`` for a rewarding self-loop), or the recorded rewards for
    ``reward=None``."""
    if reward is None:
        if data.rewards is None:
            raise DataError("reward: expected a reward, or data with recorded rewards; got neither")
        return np.asarray(data.rewards, dtype=np.float64).copy()
    if not callable(reward):
        raise DataError(f"reward: expected a callable obs -> (n,), got {type(reward).__name__}")
    r = np.asarray(reward(data.observations), dtype=np.float64).reshape(-1).copy()
    if r.shape != (len(data),):
        raise DataError(f"reward: expected {len(data)} values, got shape {r.shape}")
    term = np.flatnonzero(data.terminations)
    if term.size:
        w = float(gamma) if terminal_weight is None else float(terminal_weight)
        r[term] += w * np.asarray(reward(data.next_observations[term]), dtype=np.float64)
    return r


def _check_batch(data: Any, who: str) -> Transitions:
    if not isinstance(data, Transitions):
        raise DataError(f"{who}.data: expected lstdmu.Transitions, got {type(data).__name__}")
    return data


def _check_gamma(gamma: Any, who: str) -> float:
    g = float(gamma)
    if not 0.0 <= g < 1.0:
        raise DataError(f"{who}.gamma: expected a discount in [0, 1), got {gamma}")
    return g


def _check_int(value: Any, name: str, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise DataError(f"{name}: expected an integer >= {low}, got {value!r}")
    return int(value)


def _check_positive(value: Any, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise DataError(f"{name}: expected a positive number, got {value!r}") from None
    if not v > 0:
        raise DataError(f"{name}: expected a positive number, got {value!r}")
    return v


def _generator(rng: Any, who: str) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool) and rng >= 0:
        return np.random.default_rng(int(rng))
    raise DataError(f"{who}.rng: expected a numpy Generator or a seed >= 0, got {rng!r}")


class _BatchSolver:
    """The reward forms every batch solver takes: a state reward (``solve``), the SCIRL /
    MWAL self-loop goal (``solve_self_loop``), a state-action reward (``solve_state_action``,
    CSI) and the recorded rewards (``solve(None)``)."""

    data: Transitions
    gamma: float
    truncation_as_terminal: bool

    def solve_rewards(self, rewards: np.ndarray) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    @classmethod
    def from_batch(
        cls,
        data: Transitions | PreparedData,
        *,
        psi_sa: StateAction,
        gamma: float,
        truncation_as_terminal: bool = False,
        **options: Any,
    ) -> Any:
        """:func:`make_solver`'s constructor: ``psi_sa`` gives the number of actions."""
        if isinstance(data, PreparedData):
            name = registry.name_of("solver", cls)
            raise DataError(f"solver {name!r}: expected Transitions, got a PreparedData")
        return cls(data, psi_sa.n_actions, gamma=gamma,
                   truncation_as_terminal=truncation_as_terminal, **options)  # fmt: skip

    @property
    def _alive(self) -> np.ndarray:
        d = self.data
        dead = d.terminations | d.truncations if self.truncation_as_terminal else d.terminations
        return ~np.asarray(dead, dtype=bool)

    def solve(self, reward: LinearReward | Callable[[np.ndarray], np.ndarray] | None) -> Any:
        return self.solve_rewards(transition_rewards(self.data, reward, self.gamma))

    def solve_self_loop(self, reward: LinearReward) -> Any:
        g = self.gamma
        return self.solve_rewards(
            transition_rewards(self.data, reward, g, terminal_weight=g / (1.0 - g))
        )

    def solve_state_action(self, reward: Any) -> Any:
        d = self.data
        return self.solve_rewards(
            np.asarray(reward(d.observations, d.actions), dtype=np.float64).reshape(-1)
        )


def _n_actions(data: Transitions, n_actions: Any, who: str) -> int:
    n = _check_int(n_actions, f"{who}.n_actions", 1)
    data.check_actions(n)
    return n


FQI_MODELS = ("joint", "per_action")
FQI_STRUCTURES = ("frozen", "regrown")


class _Leaves:
    """A fitted forest's leaves as one index over all its trees: the weighted mean of
    new targets in each leaf is each tree's prediction again, without regrowing."""

    def __init__(self, model: Any, x: np.ndarray, weights: np.ndarray | None,
                 queries: list[np.ndarray]) -> None:  # fmt: skip
        self.trees = model.estimators_
        counts = [e.tree_.node_count for e in self.trees]
        self.offsets = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        self.n_nodes = int(sum(counts))
        self.n_trees = len(self.trees)
        self.index = (model.apply(x) + self.offsets).ravel()  # (sample, tree), row-major
        w = np.ones(len(x)) if weights is None else np.asarray(weights, dtype=np.float64)
        self.w = np.repeat(w, self.n_trees)
        self.den = np.bincount(self.index, weights=self.w, minlength=self.n_nodes)
        self.leaf = self.den > 0
        # the leaves as indices and their weights, once: masks cost a pass over every node
        self.leaf_nodes = np.flatnonzero(self.leaf)
        self.leaf_den = self.den[self.leaf_nodes]
        self.values = np.concatenate([e.tree_.value[:, 0, 0] for e in self.trees])
        # tree-major (n_trees, n_queries): each query's mean adds its trees in tree order,
        # as the mean over the (F-ordered) (n_queries, n_trees) leaves of `apply` did
        self.queries = [np.ascontiguousarray((model.apply(q) + self.offsets).T)
                        for q in queries]  # fmt: skip
        self.sums = None
        if weights is None:
            # each leaf's sum of targets as one sparse product: the (sample, leaf) matrix's
            # rows are `index` as it stands (no sort), and its transpose adds the samples
            # into the leaves in the bincount's order below (the same sums bit for bit,
            # without the bincount's (sample, tree) temporaries: about twice as fast)
            rank = np.cumsum(self.leaf) - 1
            self.sums = sp.csr_matrix(
                (self.w, rank[self.index], np.arange(0, len(self.index) + 1, self.n_trees)),
                shape=(len(x), int(self.leaf.sum())),
            ).T

    def refresh(self, y: np.ndarray) -> None:
        if self.sums is not None:
            self.values[self.leaf_nodes] = (self.sums @ y) / self.leaf_den
            return
        num = np.bincount(self.index, weights=self.w * np.repeat(y, self.n_trees),
                          minlength=self.n_nodes)  # fmt: skip
        self.values[self.leaf_nodes] = num[self.leaf_nodes] / self.leaf_den

    def predict(self, i: int) -> np.ndarray:
        return np.take(self.values, self.queries[i]).mean(axis=0)

    def write_back(self) -> None:
        """The refreshed values into the trees themselves (their ``predict``, saving)."""
        for tree, start in zip(self.trees, self.offsets, strict=True):
            v = tree.tree_.value
            v[:, 0, 0] = self.values[start : start + len(v)]


@registry.register("solver", "fqi")
@dataclass(eq=False)
class FQISolver(_BatchSolver):
    """Fitted Q-iteration with extremely randomised trees (Ernst et al. 2005).

    ``Q_0 = 0``; ``Q_k`` is scikit-learn's ``ExtraTreesRegressor`` fitted to the targets
    ``y_t = r_t + gamma alive_t max_a Q_{k-1}(s'_t, a)`` (SPEC 2's rewards, nothing
    bootstrapping after an absorbing transition); the policy is greedy in the last ``Q``.

    Two schedules (``structure``):

    - ``"frozen"`` (the default): the trees are grown anew only ``grows`` times, after
      0, 1, 3, 7, 15, ... backups (sooner when the targets settle, one last time on
      settled targets); in between, the structure is kept and only the leaves'
      values are refreshed to the new targets' means (Ernst et al.'s frozen
      structure, Section 4.3: with the structure fixed the iteration is a
      ``gamma``-contraction, so it converges). A refresh costs a few milliseconds where
      a regression costs seconds, so the iterations run to the horizon of ``gamma``.
    - ``"regrown"``: a new ensemble every iteration (Ernst et al.'s plain form), with
      ``early_estimators`` trees while the targets move and ``n_estimators`` for at
      least the last ``full_iter``.

    Measured (``benchmarks/QUALITY21.md``: the quality benchmark's batches, the true
    reward, 3 seeds): CartPole-v1 (``rbf:3``, gamma 0.9) 351 / 427 / 473 at 1 / 5 / 10
    expert episodes, where LSPI gets 270 / 327 / 364; Acrobot-v1 (gamma 0.99) -88 at 5
    and 10 episodes, LSPI -145 / -119. One solve on 49,120 CartPole transitions: about
    60 s of CPU.

    Parameters
    ----------
    data : Transitions
    n_actions : int
    gamma : float
    n_estimators : int, optional
        Trees of every grown ensemble (``"regrown"``: of the last ``full_iter``);
        default 100 (``"regrown"``: 50).
    structure : "frozen" or "regrown"
    grows : int
        ``"frozen"``: how many times the trees are grown.
    early_estimators : int
        ``"regrown"``: trees of the regressions while the targets still move by more
        than ``10 tol`` (and before the last ``full_iter``).
    full_iter : int
        ``"regrown"``: at least this many regressions at the end are at full size
        (``full_iter = max_iter`` is Ernst et al.'s plain form). Small ensembles' noise
        is maximised over in every backup, so too few full regressions cost return
        (CartPole, true reward, gamma 0.9, one batch: 475 with about 40 of 60 at full
        size, 450 with all 60, 424 with the last 30, 403 with the last 3; 20-episode
        evaluations, so differences of 30 are within noise).
    max_iter : int, optional
        At most this many backups; default the horizon of ``gamma``, the first ``k``
        with ``gamma^k <= 1e-3`` (66 at 0.9, 688 at 0.99), or 60 for ``"regrown"``.
    tol : float, optional
        The targets have settled when they change by at most ``tol`` times their range
        on average: ``mean_t |y_t^k - y_t^{k-1}| <= tol (max y^k - min y^k)``; default
        1e-4 (``"regrown"``: 2e-3, where the trees' own noise keeps the targets moving).
    min_samples_leaf : int
        Of every tree (Ernst et al. grow them fully, ``n_min = 2``; 5 fits a third
        faster on CartPole's batch, with smaller saved policies).
    model : "joint" or "per_action"
        One regressor on ``(state, one-hot action)``, or one per action on the states
        (``"regrown"``, CartPole, true reward, gamma 0.9, 3 batches: 387 / 475 / 500
        against 407 / 447 / 454).
    rng : numpy Generator or int seed
        Each solve draws the trees' seeds from it.
    truncation_as_terminal : bool

    Notes
    -----
    After ``solve``: ``history_`` (the relative target change per iteration),
    ``n_iterations_`` and ``n_grown_`` (ensembles grown).
    """

    data: Transitions
    n_actions: int
    _: KW_ONLY
    gamma: float
    n_estimators: int | None = None
    structure: str = "frozen"
    grows: int = 6
    early_estimators: int = 10
    full_iter: int = 30
    max_iter: int | None = None
    tol: float | None = None
    min_samples_leaf: int = 5
    model: str = "joint"
    rng: Any = 0
    truncation_as_terminal: bool = False
    history_: list[float] = field(default_factory=list, init=False, repr=False)
    n_grown_: int = field(default=0, init=False, repr=False)

    def __post_init__(self) -> None:
        who = "FQISolver"
        self.data = _check_batch(self.data, who)
        self.n_actions = _n_actions(self.data, self.n_actions, who)
        self.gamma = _check_gamma(self.gamma, who)
        self.early_estimators = _check_int(self.early_estimators, f"{who}.early_estimators", 1)
        if self.structure not in FQI_STRUCTURES:
            raise DataError(
                f"{who}.structure: expected one of {FQI_STRUCTURES}, got {self.structure!r}"
            )
        self.grows = _check_int(self.grows, f"{who}.grows", 1)
        frozen = self.structure == "frozen"
        if self.n_estimators is None:
            self.n_estimators = 100 if frozen else 50
        self.n_estimators = _check_int(self.n_estimators, f"{who}.n_estimators", 1)
        if self.tol is None:
            self.tol = 1e-4 if frozen else 2e-3
        if self.max_iter is None:
            horizon = math.ceil(math.log(1e-3) / math.log(self.gamma)) if self.gamma > 0 else 1
            self.max_iter = horizon if frozen else 60
        self.max_iter = _check_int(self.max_iter, f"{who}.max_iter", 1)
        self.full_iter = _check_int(self.full_iter, f"{who}.full_iter", 1)
        self.min_samples_leaf = _check_int(self.min_samples_leaf, f"{who}.min_samples_leaf", 1)
        self.tol = float(self.tol)
        if not (np.isfinite(self.tol) and self.tol >= 0):
            raise DataError(f"{who}.tol: expected a number >= 0, got {self.tol}")
        if self.model not in FQI_MODELS:
            raise DataError(f"{who}.model: expected one of {FQI_MODELS}, got {self.model!r}")
        self.rng = _generator(self.rng, who)
        if np.asarray(self.data.observations).dtype.kind not in "iufb":
            raise DataError(f"{who}.data: expected numeric observations")

    @property
    def n_iterations_(self) -> int:
        return len(self.history_)

    def _inputs(self, x: np.ndarray, a: int) -> np.ndarray:
        onehot = np.zeros((len(x), self.n_actions))
        onehot[:, a] = 1.0
        return np.hstack([x, onehot])

    def solve_rewards(self, rewards: np.ndarray) -> TreeQPolicy:
        from sklearn.ensemble import ExtraTreesRegressor

        d = self.data
        r = np.asarray(rewards, dtype=np.float64)
        if r.shape != (len(d),) or not np.all(np.isfinite(r)):
            raise DataError(f"rewards: expected {len(d)} finite values, got shape {r.shape}")
        x = np.asarray(d.observations, dtype=np.float64).reshape(len(d), -1)
        xn = np.asarray(d.next_observations, dtype=np.float64).reshape(len(d), -1)
        w = d.weights
        alive = self._alive
        seed = int(self.rng.integers(2**31 - 1))
        if self.model == "joint":
            groups = [np.arange(len(d))]
            inputs = np.hstack([x, np.eye(self.n_actions)[d.actions]])
        else:
            groups = [np.flatnonzero(d.actions == a) for a in range(self.n_actions)]
            inputs = x
            empty = [a for a, g in enumerate(groups) if g.size == 0]
            if empty:
                raise DataError(
                    f"FQISolver: expected transitions of every action for model='per_action', "
                    f"got none of action {empty[0]} (use model='joint')"
                )
        xn_alive = xn[alive]

        def fit(y: np.ndarray, n_trees: int, grown: int) -> list[Any]:
            models = []
            for a, g in enumerate(groups):
                m = ExtraTreesRegressor(
                    n_estimators=n_trees, min_samples_leaf=self.min_samples_leaf,
                    max_features=1.0, n_jobs=1, random_state=(seed + 7919 * grown + a) % 2**31,
                )  # fmt: skip
                m.fit(inputs[g], y[g], sample_weight=None if w is None else w[g])
                models.append(m)
            self.n_grown_ += 1
            return models

        # the inputs of every action at every live next state, one block per action
        queries = [self._inputs(xn_alive, a) for a in range(self.n_actions)]

        def next_values(predict: Callable[[int], np.ndarray]) -> np.ndarray:
            q = np.column_stack([predict(a) for a in range(self.n_actions)])
            out = np.zeros(len(d))
            out[alive] = q.max(axis=1)
            return out

        def change_of(y_new: np.ndarray, y: np.ndarray) -> float:
            spread = float(y_new.max() - y_new.min())
            return float(np.abs(y_new - y).mean()) / spread if spread > 0 else 0.0

        self.history_, self.n_grown_ = [], 0
        if self.structure == "frozen":
            models = self._solve_frozen(r, fit, groups, inputs, w, queries, next_values, change_of)
        else:
            models = self._solve_regrown(r, fit, queries, next_values, change_of)
        return TreeQPolicy.from_sklearn(
            models, n_actions=self.n_actions, n_inputs=x.shape[1], mode=self.model
        )

    def _predictor(self, models: list[Any], queries: list[np.ndarray]) -> Callable:
        if self.model == "joint":
            return lambda a: models[0].predict(queries[a])
        return lambda a: models[a].predict(queries[a][:, : -self.n_actions])

    def _solve_regrown(self, r, fit, queries, next_values, change_of) -> list[Any]:
        y = r.copy()
        final_left = None  # regressions left at full size
        for it in range(self.max_iter):
            if final_left is None and it >= self.max_iter - self.full_iter:
                final_left = self.max_iter - it
            n_trees = self.early_estimators if final_left is None else self.n_estimators
            models = fit(y, n_trees, 0)
            if final_left is not None:
                final_left -= 1
                if final_left == 0:
                    break
            y_new = r + self.gamma * next_values(self._predictor(models, queries))
            change = change_of(y_new, y)
            self.history_.append(change)
            y = y_new
            if final_left is None and change <= 10 * self.tol:  # nearly settled: full size
                final_left = self.max_iter - it - 1
            elif final_left is not None and change <= self.tol:  # settled: one last full fit
                final_left = 1
        return models

    def _solve_frozen(self, r, fit, groups, inputs, w, queries, next_values, change_of):
        y = r.copy()
        grow_at = {2**j - 1 for j in range(self.grows)}  # after 0, 1, 3, 7, ... backups
        leaves: list[_Leaves] = []
        models: list[Any] = []

        def grow(y: np.ndarray) -> None:
            nonlocal models, leaves
            models = fit(y, self.n_estimators, self.n_grown_)
            leaves = [
                _Leaves(m, inputs[g], None if w is None else w[g],
                        queries if self.model == "joint" else [queries[a][:, : -self.n_actions]])
                for a, (m, g) in enumerate(zip(models, groups, strict=True))
            ]  # fmt: skip

        def predict(a: int) -> np.ndarray:
            return leaves[0].predict(a) if self.model == "joint" else leaves[a].predict(0)

        grows_left = self.grows
        for it in range(self.max_iter):
            if grows_left and it in grow_at:
                grow(y)
                grows_left -= 1
            else:
                for lv, g in zip(leaves, groups, strict=True):
                    lv.refresh(y[g])
            y_new = r + self.gamma * next_values(predict)
            change = change_of(y_new, y)
            self.history_.append(change)
            y = y_new
            if change <= self.tol:
                if not grows_left:
                    break
                grows_left = 1  # settled early: one last grow on the settled targets
                grow_at.add(it + 1)
        for lv, g in zip(leaves, groups, strict=True):  # Q fitted to the last targets
            lv.refresh(y[g])
            lv.write_back()
        return models


def _candidates(value: Any, name: str, check: Callable[[Any, str], Any]) -> tuple[Any, ...]:
    values = tuple(value) if isinstance(value, (list, tuple)) else (value,)
    if not values:
        raise DataError(f"{name}: expected at least one value, got none")
    return tuple(check(v, name) for v in values)


def _check_bandwidth(value: Any, name: str) -> float:
    if value is None or (isinstance(value, str) and value == "inf"):
        return float("inf")
    return _check_positive(value, name)


@registry.register("solver", "kernel")
@dataclass(eq=False)
class KernelSolver(_BatchSolver):
    """Kernel-based RL on the batch's own transitions (Ormoneit & Sen 2002).

    The unknowns are ``q_t ~ Q(s_t, a_t)``, one per transition; ``Q(x, a) = sum_j
    K_a(x, j) q_j`` averages over the cell ``N_a(x)`` of ``(x, a)``, and value iteration
    solves ``q_t = r_t + gamma alive_t max_a Q(s'_t, a)`` (a ``gamma``-contraction: the
    cells' weights are non-negative and sum to one). Cells:

    - integer states of shape ``(n,)`` (``tabular="auto"``): every ``j`` with ``s_j = x``,
      ``a_j = a`` (:func:`lstdmu.td.averagers.exact_averages`), so the answer is the exact
      optimal policy of the batch's empirical MDP (finished by policy iteration, each
      policy evaluated by one sparse solve); a :class:`~lstdmu.policies.TabularPolicy`;
    - otherwise the ``k`` nearest transitions with ``a_j = a`` on standardised states,
      weighted ``exp(-(d / (bandwidth d_k))^2 / 2)`` (``d_k`` the k-th distance; ``None``
      = the plain average); a :class:`~lstdmu.policies.nonparametric.KernelQPolicy`.

    ``k`` and ``bandwidth`` may be lists of candidates: each is solved on a random
    ``1 - validation`` of the transitions and scored by its mean squared Bellman residual
    on the rest (``Q(s_t, a_t)`` against ``r_t + gamma alive_t max_a Q(s'_t, a)``, both
    from the training cells); the best is solved on the whole batch (``validation_``
    holds the table, ``k_`` and ``bandwidth_`` the choice).

    Measured (``benchmarks/solvers.py``: CartPole, true reward, 10 expert episodes +
    5,000 random transitions, gamma 0.9, two batches): 197 / 217 at ``k = 50``, 104 / 89
    with ``k`` and ``bandwidth`` chosen by the held-out Bellman residual (it picks
    ``k = 20 / 10``, bandwidth 0.3: the residual does not track the return there), where
    LSPI ``rbf:4`` gets 243 / 388 and FQI 420-500. Translating the neighbours'
    transitions to the query state (``s + s'_j - s_j``, values interpolated) did not
    help (68 at ``k = 10``). Its place is tabular data, where it is exact.
    """

    data: Transitions
    n_actions: int
    _: KW_ONLY
    gamma: float
    k: int | Sequence[int] = 10
    bandwidth: float | Sequence[float] | None = None
    tabular: bool | str = "auto"
    n_states: int | None = None
    validation: float = 0.2
    tol: float = 1e-8
    max_iter: int = 100_000
    rng: Any = 0
    truncation_as_terminal: bool = False
    validation_: list[dict[str, float]] = field(default_factory=list, init=False, repr=False)

    def __post_init__(self) -> None:
        who = "KernelSolver"
        self.data = _check_batch(self.data, who)
        self.n_actions = _n_actions(self.data, self.n_actions, who)
        self.gamma = _check_gamma(self.gamma, who)
        self._ks = _candidates(self.k, f"{who}.k", lambda v, n: _check_int(v, n, 1))
        self._bws = _candidates(self.bandwidth, f"{who}.bandwidth", _check_bandwidth)
        self.max_iter = _check_int(self.max_iter, f"{who}.max_iter", 1)
        self.tol = float(self.tol)
        if not (np.isfinite(self.tol) and self.tol >= 0):
            raise DataError(f"{who}.tol: expected a number >= 0, got {self.tol}")
        v = float(self.validation)
        if not 0.0 < v < 1.0:
            raise DataError(f"{who}.validation: expected a fraction in (0, 1), got {v}")
        self.rng = _generator(self.rng, who)
        obs = np.asarray(self.data.observations)
        integer = obs.ndim == 1 and obs.dtype.kind in "iu"
        if self.tabular == "auto":
            self.tabular = bool(integer)
        elif self.tabular not in (True, False):
            raise DataError(f"{who}.tabular: expected True, False or 'auto', got {self.tabular!r}")
        if self.tabular and not integer:
            raise DataError(f"{who}: expected integer states of shape (n,) with tabular=True")
        if self.tabular:
            top = int(max(obs.max(), np.asarray(self.data.next_observations).max())) + 1
            self.n_states = (
                top if self.n_states is None else _check_int(self.n_states, f"{who}.n_states", top)
            )
        self.k_, self.bandwidth_ = self._ks[0], self._bws[0]

    # ------------------------------------------------------------------ the finite MDP
    def _iterate(self, r, alive, cells: Averages, q0=None) -> np.ndarray:
        """Value iteration on ``q = r + gamma alive max_a (M q)[index[:, a]]``."""
        m, index = cells.matrix, cells.index
        has = index >= 0
        dead_end = alive & ~has.any(axis=1)
        if dead_end.any():
            t = int(np.flatnonzero(dead_end)[0])
            raise DataError(
                f"KernelSolver: transition {t} bootstraps from a next state where the data "
                "have no action (the empirical model is undefined there); expected data from "
                "every non-absorbing next state (or truncation_as_terminal=True)"
            )
        safe = np.where(has, index, 0)
        g = self.gamma
        q = r.copy() if q0 is None else q0.copy()
        scale = max(float(np.abs(r).max()) / (1.0 - g), 1e-300)
        stop = self.tol * scale * (1.0 - g) / max(g, 1e-300)
        for _ in range(self.max_iter):
            qc = m @ q
            v = np.where(has, qc[safe], -np.inf).max(axis=1)
            new = r + g * np.where(alive, v, 0.0)
            delta = float(np.abs(new - q).max())
            q = new
            if delta <= stop:
                break
        return q

    def _greedy(self, q: np.ndarray, cells: Averages) -> np.ndarray:
        has = cells.index >= 0
        qc = cells.matrix @ q
        vals = np.where(has, qc[np.where(has, cells.index, 0)], np.inf)
        # an action without data is never chosen (a state without any: action 0)
        low = np.where(has.any(axis=1), vals.min(axis=1), 0.0)
        return greedy_actions(np.where(has, vals, (low - 1.0 - np.abs(low))[:, None]))

    def _policy_iteration(self, r, alive, cells: Averages, q: np.ndarray) -> np.ndarray:
        """Finish exactly: evaluate the greedy policy by one sparse solve, improve, repeat
        until the policy is stable (then it is optimal for this finite MDP)."""
        pi = self._greedy(q, cells)
        for _ in range(1000):
            onehot = np.eye(self.n_actions)[pi]
            op = policy_operator(cells, onehot, alive)
            mu, _ = averager_fixed_point(r[:, None], op, cells.matrix, self.gamma, solver="lu")
            q = mu[:, 0]
            new = self._greedy(q, cells)
            if np.array_equal(new, pi):
                break
            pi = new
        return q

    # ------------------------------------------------------------------ cells
    def _standardiser(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mean, scale = x.mean(axis=0), x.std(axis=0)
        scale[scale == 0] = 1.0
        return mean, scale

    def _knn_cells(self, z, acts, queries, k, bw, w) -> Averages:
        from scipy.spatial import cKDTree

        members = [np.flatnonzero(acts == a) for a in range(self.n_actions)]
        missing = [a for a, mem in enumerate(members) if mem.size == 0]
        if missing:
            raise DataError(
                f"KernelSolver: expected transitions of every action, none of {missing[0]}"
            )
        trees = [cKDTree(z[mem]) for mem in members]
        nb, wt = kernel_cells(trees, members, queries, k, bw, w)
        m = len(queries)
        rows, cols, vals = [], [], []
        index = np.empty((m, self.n_actions), dtype=np.int64)
        for a in range(self.n_actions):
            kk = nb[a].shape[1]
            rows.append(np.repeat(np.arange(a * m, (a + 1) * m), kk))
            cols.append(nb[a].ravel())
            vals.append(wt[a].ravel())
            index[:, a] = np.arange(a * m, (a + 1) * m)
        matrix = sp.csr_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(m * self.n_actions, len(z)),
        )
        return Averages(matrix, index, ("",) * self.n_actions)

    def _solve_knn(self, z, acts, zn, r, alive, k, bw, w) -> np.ndarray:
        cells = self._knn_cells(z, acts, zn, k, bw, w)
        q = self._iterate(r, alive, cells)
        if min(len(r), cells.matrix.shape[0]) <= LU_MAX_ROWS // 5:
            q = self._policy_iteration(r, alive, cells, q)
        return q

    def _validate(self, z, acts, zn, r, alive, w) -> tuple[int, float]:
        n = len(r)
        test = np.zeros(n, dtype=bool)
        test[self.rng.permutation(n)[: max(1, int(round(self.validation * n)))]] = True
        tr = np.flatnonzero(~test)
        te = np.flatnonzero(test)
        w_tr = None if w is None else w[tr]
        self.validation_ = []
        best, best_score = (self._ks[0], self._bws[0]), np.inf
        for k, bw in itertools.product(self._ks, self._bws):
            q = self._solve_knn(z[tr], acts[tr], zn[tr], r[tr], alive[tr], k, bw, w_tr)
            here = self._knn_cells(z[tr], acts[tr], z[te], k, bw, w_tr)
            there = self._knn_cells(z[tr], acts[tr], zn[te], k, bw, w_tr)
            q_here = (here.matrix @ q)[here.index[np.arange(len(te)), acts[te]]]
            v_there = (there.matrix @ q)[there.index].max(axis=1)
            resid = q_here - (r[te] + self.gamma * np.where(alive[te], v_there, 0.0))
            wt = np.ones(len(te)) if w is None else w[te]
            score = float(np.sum(wt * resid**2) / wt.sum())
            self.validation_.append({"k": k, "bandwidth": bw, "bellman_mse": score})
            if score < best_score:
                best, best_score = (k, bw), score
        return best

    def solve_rewards(self, rewards: np.ndarray) -> Any:
        d = self.data
        r = np.asarray(rewards, dtype=np.float64)
        if r.shape != (len(d),) or not np.all(np.isfinite(r)):
            raise DataError(f"rewards: expected {len(d)} finite values, got shape {r.shape}")
        alive, w = self._alive, d.weights
        if self.tabular:
            s = np.asarray(d.observations).astype(np.int64)
            cells = exact_averages(s, d.actions, d.next_observations, n_actions=self.n_actions,
                                   weights=w)  # fmt: skip
            q = self._policy_iteration(r, alive, cells, self._iterate(r, alive, cells))
            states = exact_averages(s, d.actions, np.arange(self.n_states),
                                    n_actions=self.n_actions, weights=w)  # fmt: skip
            return TabularPolicy(self._greedy(q, states), n_actions=self.n_actions)
        x = np.asarray(d.observations, dtype=np.float64).reshape(len(d), -1)
        xn = np.asarray(d.next_observations, dtype=np.float64).reshape(len(d), -1)
        mean, scale = self._standardiser(x)
        z, zn = (x - mean) / scale, (xn - mean) / scale
        acts = np.asarray(d.actions).astype(np.int64)
        if len(self._ks) * len(self._bws) > 1:
            self.k_, self.bandwidth_ = self._validate(z, acts, zn, r, alive, w)
        q = self._solve_knn(z, acts, zn, r, alive, self.k_, self.bandwidth_, w)
        return KernelQPolicy(x, acts, q, mean, scale, n_actions=self.n_actions, k=self.k_,
                             bandwidth=self.bandwidth_, weights=w)  # fmt: skip


# ----------------------------------------------------------------------------- by name
# the solvers by name: a live view of the registry's "solver" kind (a class registered
# with @lstdmu.registry.register("solver", NAME) and a from_batch classmethod joins it)
SOLVERS = registry.table("solver")
_GIVEN = ("data", "psi_sa", "n_actions", "gamma", "truncation_as_terminal")


def solver_options(name: str) -> tuple[str, ...] | None:
    """The options :func:`make_solver` takes for solver ``name`` (a dataclass's fields, or
    ``from_batch``'s keyword arguments); None when ``from_batch`` takes any (``**options``)."""
    cls = _solver_class(name)
    if dataclasses.is_dataclass(cls):
        return tuple(f.name for f in dataclasses.fields(cls) if f.init and f.name not in _GIVEN)
    params = inspect.signature(cls.from_batch).parameters.values()
    if any(p.kind is p.VAR_KEYWORD for p in params):
        return None
    return tuple(p.name for p in params if p.kind is p.KEYWORD_ONLY and p.name not in _GIVEN)


def batch_solvers() -> list[str]:
    """The names :func:`make_solver` builds from a batch (a ``from_batch``), sorted."""
    return sorted(n for n, c in SOLVERS.items() if callable(getattr(c, "from_batch", None)))


def _solver_class(name: str) -> type:
    cls = SOLVERS.get(name) if isinstance(name, str) else None
    if cls is None or not callable(getattr(cls, "from_batch", None)):
        if cls is ValueIterationSolver:
            hint = " (value iteration needs a finite MDP's exact model; 'kernel' solves the batch's"
            hint += " empirical MDP)"
        elif cls is None:
            hint = " (a solver of one's own is known once the module that registers it is "
            hint += "imported: --import MODULE on the command line)"
        else:
            hint = f" ({cls.__name__} has no from_batch classmethod)"
        raise DataError(f"solver: expected one of {batch_solvers()}, got {name!r:.80}{hint}")
    return cls


def check_solver_options(name: str, options: Any) -> type:
    """The class of solver ``name``; a :class:`DataError` naming the choices if the name
    or one of the ``options`` (their names) is unknown."""
    cls = _solver_class(name)
    allowed = solver_options(name)
    unknown = [] if allowed is None else sorted(set(options) - set(allowed))
    if unknown:
        raise DataError(
            f"solver {name!r}: expected options among {list(allowed)}, got {unknown[0]!r}"
        )
    return cls


def make_solver(
    name: str,
    data: Transitions | PreparedData,
    *,
    psi_sa: StateAction,
    gamma: float,
    truncation_as_terminal: bool = False,
    **options: Any,
) -> Any:
    """The solver ``name`` (a key of ``SOLVERS``) on ``data``, with its ``options``:
    ``cls.from_batch(data, psi_sa=, gamma=, truncation_as_terminal=, **options)``.

    ``psi_sa`` is LSPI's basis (its ``n_actions`` gives the others' actions). Options:
    ``lspi``: ridge, eps, max_iter; ``fqi``: n_estimators, early_estimators, full_iter, max_iter,
    tol, min_samples_leaf, model, rng; ``kernel``: k, bandwidth, tabular, n_states,
    validation, tol, max_iter, rng. An unknown name or option is a :class:`DataError`.
    """
    cls = check_solver_options(name, options)
    return cls.from_batch(
        data, psi_sa=psi_sa, gamma=gamma, truncation_as_terminal=truncation_as_terminal, **options
    )
