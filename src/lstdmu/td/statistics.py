"""The LSTD engine: the sums over transitions behind every LSTD system, and their solve.

:func:`lstd_statistics` is the one implementation of ``A`` and ``B`` (see
:mod:`lstdmu.td.lstd` for the equations) behind the serial estimators, streaming
over chunks, :func:`lstdmu.lspi` and :mod:`lstdmu.td.distributed`. The machinery for
speed lives here, apart from the maths: policy-independent parts of the state-action
system computed once (:func:`prepare`, :class:`PreparedData`), large chunks cut into
cache-sized row blocks (:func:`row_blocks`), greedy policies on the same basis reusing
the next states' features.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sla

from .._params import short_repr
from ..data import Transitions, iter_chunks
from ..errors import DataError, IllConditionedWarning, RidgeDominatesWarning, SingularSystemError
from ..features.design import Blocks, Dense, OneHot, cross, matmul
from ..features.maps import FeatureMap, StateAction, Tabular, as_feature_map, known_n_features
from ..policies.base import GreedyPolicy, check_actions, greedy_actions
from ..policies.rewards import LinearReward
from ..threads import blas_threads_for

__all__ = [
    "LSTDStatistics",
    "RelativeRidge",
    "Ridge",
    "PreparedData",
    "QChunk",
    "Reward",
    "Source",
    "check_params",
    "check_state_action",
    "feature_targets",
    "lstd_statistics",
    "next_design",
    "prepare",
    "q_chunks",
    "q_system",
    "reward_targets",
    "row_blocks",
    "solve_system",
    "state_map",
    "state_system",
]

Source = Transitions | Iterable[Transitions]
Reward = Callable[[np.ndarray], np.ndarray] | None


@dataclass(frozen=True)
class RelativeRidge:
    """A ridge scaled to the data: ``scale`` times the mean diagonal of the Gram matrix
    ``sum_t w_t psi_t psi_t^T`` (its mean eigenvalue), so that it means the same whatever
    the features' scale and the number of transitions. Pass it as ``ridge=``."""

    scale: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.scale) and self.scale >= 0):
            raise DataError(f"RelativeRidge: expected a finite scale >= 0, got {self.scale}")

    def value(self, gram_diagonal: np.ndarray | None) -> float:
        if gram_diagonal is None:
            raise DataError("RelativeRidge: expected statistics with the Gram's diagonal")
        return float(self.scale * np.mean(gram_diagonal))


Ridge = float | RelativeRidge


def check_params(gamma: float, ridge: Ridge) -> tuple[float, Ridge]:
    """Validate ``0 <= gamma < 1`` and ``ridge >= 0`` (a number or a :class:`RelativeRidge`)."""
    g = float(gamma)
    if not 0.0 <= g < 1.0:
        raise DataError(f"gamma: expected a discount in [0, 1), got {gamma}")
    if isinstance(ridge, RelativeRidge):
        return g, ridge
    try:
        r = float(ridge)
    except (TypeError, ValueError):
        r = float("nan")
    if not (np.isfinite(r) and r >= 0.0):
        raise DataError(
            f"ridge: expected a finite non-negative number or RelativeRidge, got {ridge!r}"
        )
    return g, r


RIDGE_EFFECT_WARNING = 0.1  # warn when ||ridge X|| is above this share of ||B||
DIGITS_WARNING = 1e14  # warn when the condition number may leave fewer than ~2 correct digits
UNDERFLOW = 1e-200  # a Gram diagonal entry this small but non-zero: features underflowed


def _singular_cause(gram_diagonal: np.ndarray | None) -> str:
    if gram_diagonal is None:
        return "some features are never visited by the data, or are scaled to almost zero"
    d = np.asarray(gram_diagonal)
    unvisited = np.flatnonzero(d == 0)
    tiny = np.flatnonzero((d > 0) & (d < UNDERFLOW * max(float(d.max()), 1.0)))
    parts = []
    if unvisited.size:
        parts.append(
            f"{unvisited.size} features are zero on every transition: never visited by the "
            f"data, or below about 1e-154 so that their squares underflow to 0 (the first: "
            f"{unvisited[:5].tolist()})"
        )
    if tiny.size:
        parts.append(
            f"{tiny.size} features are visited but so small that their squares underflow "
            f"(the first: {tiny[:5].tolist()}; rescale them)"
        )
    return "; ".join(parts) or "the features are linearly dependent on the data"


def solve_system(
    a: np.ndarray,
    b: np.ndarray,
    *,
    ridge: float = 0.0,
    gram_diagonal: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """Solve ``A X = B`` with one LU factorisation for all right-hand sides.

    Returns the solution and the (1-norm) condition number of ``A``; raises
    :class:`SingularSystemError` when ``A`` is singular to working precision, saying
    whether features were never visited or underflowed (from ``gram_diagonal``).
    ``A`` already holds ``ridge`` on its diagonal: the solution solves the unridged
    system up to the residual ``ridge X``, and a :class:`~lstdmu.errors.RidgeDominatesWarning`
    says when that residual is above :data:`RIDGE_EFFECT_WARNING` of ``||B||`` (features
    scaled to almost nothing, too few transitions for the ridge); an
    :class:`~lstdmu.errors.IllConditionedWarning` when few correct digits remain.
    """
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise SingularSystemError("LSTD system: expected finite statistics, got NaN or infinity")
    q = a.shape[0]
    with blas_threads_for(q):
        lu, piv, info = sla.lapack.dgetrf(a)
    rcond = 0.0
    a_norm = np.abs(a).sum(axis=0).max()
    if info == 0:
        rcond, _ = sla.lapack.dgecon(lu, a_norm, norm="1")
    if info != 0 or rcond < np.finfo(float).eps:
        cond = np.inf if rcond == 0 else 1.0 / rcond
        raise SingularSystemError(
            f"LSTD system: expected a non-singular {q}x{q} matrix A, got one with condition "
            f"number {cond:.3g}; {_singular_cause(gram_diagonal)}: add ridge > 0 (or "
            f"lstdmu.RelativeRidge) or data that covers them"
        )
    with blas_threads_for(q):
        x = sla.lu_solve((lu, piv), b, check_finite=False)
    b_norm = np.linalg.norm(b)
    if ridge > 0 and b_norm > 0 and ridge * np.linalg.norm(x) > RIDGE_EFFECT_WARNING * b_norm:
        warnings.warn(
            "LSTD system: the ridge term ridge * X is more than a tenth of B (A X = B - ridge "
            "X): the ridge, not the data, decides much of the estimate. Use a smaller ridge, "
            "lstdmu.RelativeRidge (scaled to the features), or more data",
            RidgeDominatesWarning,
            stacklevel=_caller_level(),
        )
    if 1.0 / rcond > DIGITS_WARNING:
        warnings.warn(
            "LSTD system: condition number above 1e14, as few as 2 correct digits in the worst "
            "case (a discount close to 1 makes A = sum psi (psi - gamma psi')^T nearly "
            "singular, as do features the data hardly cover); a ridge or fewer, "
            "better-covered features help",
            IllConditionedWarning,
            stacklevel=_caller_level(),
        )
    return x, 1.0 / rcond


def _caller_level() -> int:
    """The stack level of the first frame outside lstdmu (the user's call)."""
    import sys

    frame, level = sys._getframe(1), 1
    while frame is not None and frame.f_globals.get("__name__", "").startswith("lstdmu"):
        frame, level = frame.f_back, level + 1
    return level


# --------------------------------------------------------------------- systems
@dataclass(frozen=True, eq=False)
class LSTDStatistics:
    """The sums over transitions that an LSTD system is made of (what :func:`lstd_statistics`
    returns for one chunk, and what chunks, files or Dask partitions add up to).

    Attributes
    ----------
    a : ndarray of shape (q, q)
        ``sum_t w_t psi_t (psi_t - gamma c_t psi'_t)^T``, without the ridge.
    b : ndarray of shape (q, p)
        ``sum_t w_t psi_t (phi(s_t) + gamma term_t phi(s'_t))^T`` (``p = 0`` when not asked for).
    n : int
        Number of transitions.
    start_observations : ndarray or None
        The first observations of the episodes, in data order (None if there are none).
    """

    __repr__ = short_repr

    a: np.ndarray
    b: np.ndarray
    n: int
    start_observations: np.ndarray | None
    gram_diagonal: np.ndarray | None = None

    @staticmethod
    def total(parts: Iterable[LSTDStatistics]) -> LSTDStatistics:
        """The sum of statistics in order (start observations concatenated in that order)."""
        a = b = diag = None
        n = 0
        starts: list[np.ndarray] = []
        with_diag = True
        for part in parts:
            if a is None:
                a, b = part.a.copy(), part.b.copy()
            else:
                a += part.a
                b += part.b
            if part.gram_diagonal is None:
                with_diag = False
            elif with_diag:
                diag = part.gram_diagonal.copy() if diag is None else diag + part.gram_diagonal
            n += part.n
            if part.start_observations is not None and len(part.start_observations):
                starts.append(part.start_observations)
        if a is None or n == 0:
            raise DataError("data: expected at least one transition, got none")
        return LSTDStatistics(
            a, b, n, np.concatenate(starts) if starts else None, diag if with_diag else None
        )

    def __add__(self, other: LSTDStatistics) -> LSTDStatistics:
        return LSTDStatistics.total([self, other])

    def ridge_value(self, ridge: Ridge) -> float:
        """The absolute ridge (a :class:`RelativeRidge` resolved on these statistics)."""
        return ridge.value(self.gram_diagonal) if isinstance(ridge, RelativeRidge) else ridge

    def system(self, ridge: Ridge) -> tuple[np.ndarray, np.ndarray]:
        """``(A + ridge I, B)``."""
        return self.a + self.ridge_value(ridge) * np.eye(self.a.shape[0]), self.b

    def solve(self, ridge: Ridge) -> tuple[np.ndarray, float]:
        """``Xi = (A + ridge I)^{-1} B`` and the condition number (see :func:`solve_system`)."""
        a, b = self.system(ridge)
        return solve_system(a, b, ridge=self.ridge_value(ridge), gram_diagonal=self.gram_diagonal)


def _absorbing(chunk: Transitions, truncation_as_terminal: bool) -> np.ndarray:
    if truncation_as_terminal:
        return chunk.terminations | chunk.truncations
    return chunk.terminations


def _target_parts(
    chunk: Transitions,
    x: Any,
    targets: FeatureMap | None,
    w: np.ndarray | None,
    gamma: float,
    own: tuple[Any, Any, Any] | None = None,
) -> np.ndarray:
    """``sum_t w_t psi_t (phi(s_t) + gamma term_t phi(s'_t))^T`` (or ``r_t`` if no map).

    ``own = (feature map, its design on chunk.observations, a function of no argument
    giving X^T diag(w) that design)``: when ``targets`` is that map (``phi`` is ``psi``, or
    the base of the state-action basis), the first term comes from the Gram matrix already
    computed instead of evaluating the features and multiplying again; when ``targets`` is
    a linear reward on that map (LSPI's ``theta . phi``), the rewards come from its design.
    """
    if targets is None:
        if chunk.rewards is None:
            raise DataError("reward=None: expected recorded rewards in the data, got none")
        return cross(x, Dense(chunk.rewards[:, None]), w)
    if own is not None and own[0] is targets and own[1] is not None:
        out = own[2]()
    elif own is not None and own[1] is not None and isinstance(targets, _RewardFeature):
        out = cross(x, targets.on_design(own[0], own[1], chunk.observations), w)
    else:
        out = cross(x, targets.design(chunk.observations), w)
    term = np.flatnonzero(chunk.terminations)
    if term.size:
        out += gamma * cross(x, targets.design(chunk.next_observations[term]), w, rows=term)
    return out


class _RewardFeature(FeatureMap):
    """A scalar reward ``R(s)`` as a single feature."""

    def __init__(self, reward: Callable[[np.ndarray], np.ndarray]) -> None:
        self.reward, self.n_features = reward, 1

    def _dense(self, observations: np.ndarray) -> np.ndarray:
        return self._checked(self.reward(observations), observations)

    def on_design(self, fmap: FeatureMap, design: Any, observations: np.ndarray) -> Dense:
        """The rewards of ``observations`` as a design, from ``design = fmap(observations)``
        when the reward is a plain :class:`LinearReward` on ``fmap`` (the same products as
        its call, without evaluating the features again)."""
        reward = self.reward
        if (
            type(reward) is LinearReward
            and reward.phi is fmap
            and design.size == reward.theta.shape[0]
        ):
            return Dense(self._checked(matmul(design, reward.theta), observations))
        return self.design(observations)

    def _checked(self, r: Any, observations: np.ndarray) -> np.ndarray:
        r = np.asarray(r, dtype=np.float64)
        if r.shape not in {(len(observations),), (len(observations), 1)}:
            raise DataError(f"reward: expected shape ({len(observations)},), got {r.shape}")
        if not np.all(np.isfinite(r)):
            raise DataError("reward: expected finite rewards, got NaN or infinity")
        return r.reshape(-1, 1)


def state_map(name: str, fmap: Any) -> FeatureMap:
    """A state feature map; a ``StateAction`` basis is a mistake here (it needs actions)."""
    if isinstance(fmap, StateAction):
        raise DataError(
            f"{name}: expected state features obs -> (n, k), got {fmap!r} (state-action "
            "features: use lstd_mu_q / lstd_q, or pass its base)"
        )
    return as_feature_map(fmap)


def feature_targets(phi: Any) -> FeatureMap:
    if phi is None:
        raise DataError("phi: expected a feature map, got None")
    return state_map("phi", phi)


def reward_targets(reward: Reward) -> FeatureMap | None:
    if reward is None:
        return None
    if not callable(reward):
        raise DataError(
            f"reward: expected a callable obs -> (n,) or None, got {type(reward).__name__}"
        )
    return _RewardFeature(reward)


def _state_chunk(
    chunk: Transitions,
    psi: FeatureMap,
    targets: FeatureMap | None,
    gamma: float,
    truncation_as_terminal: bool,
    with_b: bool = True,
) -> LSTDStatistics:
    """One chunk's state-form statistics (``w=None``: unit weights, no array of ones)."""
    w = chunk.weights
    x = psi.design(chunk.observations)
    gram = cross(x, x, w)
    a = gram.copy()
    alive = np.flatnonzero(~_absorbing(chunk, truncation_as_terminal))
    if alive.size == len(chunk):  # nothing absorbing: no subset to gather
        a -= gamma * cross(x, psi.design(chunk.next_observations), w)
    elif alive.size:
        xn = psi.design(chunk.next_observations[alive])
        a -= gamma * cross(x, xn, w, rows=alive)
    if with_b:
        b = _target_parts(chunk, x, targets, w, gamma, own=(psi, x, gram.copy))
    else:
        b = np.zeros((x.size, 0))
    return LSTDStatistics(a, b, len(chunk), chunk.start_observations, np.diag(gram).copy())


_BLOCK_ROWS = 1 << 14  # large chunks are processed in pieces of at least this many rows


def row_blocks(source: Source, psi: Any) -> Iterator[Transitions]:
    """The chunks of ``source``, a large one cut into consecutive pieces (views, no copy).

    Statistics are sums, so the pieces give the same system; but the dense features
    and products of a piece of ``max(2**14, 8 q^2)`` rows stay in the CPU cache, which
    makes a large in-memory batch about twice as fast as in one piece (``q`` features
    of ``psi``, a feature map or a StateAction; the ``8 q^2`` keeps the per-piece
    ``q x q`` work small). Tabular features are never cut: they have no dense arrays.
    """
    rows = _block_rows(psi)
    for chunk in iter_chunks(source):
        if rows is None or len(chunk) <= 2 * rows:
            yield chunk
        else:
            for lo in range(0, len(chunk), rows):
                yield _Rows(chunk, lo, lo + rows)


class _Rows:
    """Rows ``lo:hi`` of a validated ``Transitions``, as views: what the estimators read of
    a chunk, without validating the same values a second time (``Transitions[lo:hi]``
    would check them again, a fifth of the cost of the products for the pendulum)."""

    __slots__ = (
        "actions",
        "episode_starts",
        "next_observations",
        "observations",
        "rewards",
        "terminations",
        "truncations",
        "weights",
    )

    def __init__(self, t: Transitions, lo: int, hi: int) -> None:
        for name in self.__slots__:
            value = getattr(t, name)
            setattr(self, name, None if value is None else value[lo:hi])

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def start_observations(self) -> np.ndarray:
        return self.observations[self.episode_starts]

    def check_actions(self, n_actions: int) -> None:
        Transitions.check_actions(self, n_actions)  # type: ignore[arg-type]


def _block_rows(psi: Any) -> int | None:
    base, n_actions = (psi.base, psi.n_actions) if isinstance(psi, StateAction) else (psi, 1)
    k = known_n_features(base)  # None: a callable not evaluated yet
    if isinstance(base, Tabular) or not k:
        return None
    return max(_BLOCK_ROWS, 8 * (int(k) * n_actions) ** 2)


def state_system(
    source: Source,
    psi: FeatureMap,
    targets: FeatureMap | None,
    gamma: float,
    truncation_as_terminal: bool,
) -> LSTDStatistics:
    return LSTDStatistics.total(
        _state_chunk(chunk, psi, targets, gamma, truncation_as_terminal)
        for chunk in row_blocks(source, psi)
    )


def next_design(psi_sa: StateAction, policy: Any, next_obs: np.ndarray) -> Blocks:
    """``psi(s', pi(s'))``, or its expectation under a stochastic ``pi``."""
    probs_fn = getattr(policy, "probabilities", None)
    if callable(probs_fn):
        p = np.asarray(probs_fn(next_obs), dtype=np.float64)
        if p.shape != (len(next_obs), psi_sa.n_actions) or np.any(p < 0):
            raise DataError(
                "policy.probabilities: expected non-negative "
                f"({len(next_obs)}, {psi_sa.n_actions}) "
                f"probabilities, got shape {p.shape}"
            )
        if not np.allclose(p.sum(axis=1), 1.0, atol=1e-8):
            sums = p.sum(axis=1)
            raise DataError(
                "policy.probabilities: expected rows summing to 1, got row sums in "
                f"[{sums.min():.6g}, {sums.max():.6g}]"
            )
        return psi_sa.design(next_obs, probs=p)
    if not callable(policy):
        raise DataError(f"policy: expected a callable on observations, got {type(policy).__name__}")
    actions = check_actions(policy(next_obs), len(next_obs), psi_sa.n_actions)
    return psi_sa.design(next_obs, actions=actions)


@dataclass
class QChunk:
    """What one chunk contributes to an LSTD-Q system that does not depend on the policy."""

    x: Any  # psi(s_t, a_t)
    w: np.ndarray | None  # None: unit weights
    alive: np.ndarray  # indices of non-absorbing transitions
    next_obs: np.ndarray  # s'_t of the alive transitions
    gram: np.ndarray  # sum w psi psi^T
    chunk: Transitions
    next_base: Any = None  # base features of next_obs, filled on first greedy use
    base: Any = None  # base features of the observations (reused when phi is the base)
    starts: np.ndarray | None = None  # the chunk's start observations, computed once
    x_alive: Any = None  # (x, w) on the alive rows, for one-hot x (cheap to keep)
    # greedy next actions (bytes) -> their bootstrap product, the latest used last
    bootstraps: dict[bytes, np.ndarray] = field(default_factory=dict, repr=False)

    @property
    def alive_rows(self) -> np.ndarray | None:
        """``alive``, or None when every transition bootstraps (no subset to gather)."""
        return None if self.alive.size == len(self.chunk) else self.alive

    @property
    def start_observations(self) -> np.ndarray:
        if self.starts is None:
            self.starts = self.chunk.start_observations
        return self.starts


def prepare_q_chunk(
    chunk: Transitions, psi_sa: StateAction, truncation_as_terminal: bool
) -> QChunk:
    chunk.check_actions(psi_sa.n_actions)
    blocks = psi_sa.design(chunk.observations, actions=chunk.actions)
    x = blocks.simplify()
    w = chunk.weights
    alive = np.flatnonzero(~_absorbing(chunk, truncation_as_terminal))
    next_obs = chunk.next_observations
    if alive.size < len(chunk):
        next_obs = next_obs[alive]
    return QChunk(x, w, alive, next_obs, cross(x, x, w), chunk, base=blocks.base)


_GREEDY_ROWS = 1 << 14  # rows per block of Q values (kept in cache)


def _greedy_rows(base: Any, w_by_action: np.ndarray) -> np.ndarray:
    """``greedy_actions(base @ w_by_action)`` without the ``(n, n_actions)`` array of Q values:
    once per state for one-hot features, else in cache-sized blocks of rows."""
    if isinstance(base, OneHot):
        return greedy_actions(w_by_action)[base.index]
    n = base.n_rows
    out = np.empty(n, dtype=np.int64)
    for lo in range(0, n, _GREEDY_ROWS):
        block = base.take(slice(lo, lo + _GREEDY_ROWS))
        out[lo : lo + _GREEDY_ROWS] = greedy_actions(matmul(block, w_by_action))
    return out


def q_chunk_bootstrap(qc: QChunk, psi_sa: StateAction, policy: Any) -> np.ndarray:
    """``sum_t w_t c_t psi(s_t, a_t) psi(s'_t, pi(s'_t))^T`` for one chunk."""
    if qc.alive.size == 0:
        return np.zeros_like(qc.gram)
    if isinstance(policy, GreedyPolicy) and policy.psi_sa is psi_sa:
        # greedy on the same basis: reuse the next states' base features
        if qc.next_base is None:
            qc.next_base = psi_sa.base.design(qc.next_obs)
        actions = _greedy_rows(qc.next_base, policy.weights.reshape(psi_sa.n_actions, -1).T)
        key = actions.astype(np.uint8 if psi_sa.n_actions <= 256 else np.int64).tobytes()
        known = qc.bootstraps.get(key)
        if known is not None:
            _remember(qc.bootstraps, key, known)
            return known
        xn = Blocks(qc.next_base, psi_sa.n_actions, actions=actions)
        out = _bootstrap_product(qc, xn)
        _remember(qc.bootstraps, key, out)
        return out
    return _bootstrap_product(qc, next_design(psi_sa, policy, qc.next_obs))


#: Bootstrap products kept per prepared chunk: at most this many and bytes (at least one).
_BOOTSTRAP_CACHE_ENTRIES = 16
_BOOTSTRAP_CACHE_BYTES = 1 << 26


def _remember(cache: dict[bytes, np.ndarray], key: bytes, value: np.ndarray) -> None:
    """Keep ``value`` as the latest used; drop the least recently used beyond the budget.

    LSPI starts every call from zero weights (action 0 everywhere), and the
    apprenticeship loop's calls on one batch meet the same greedy policies again: on
    Fig. 6's batches 24-86% of the bootstrap products repeat one already made. The
    product is a function of the actions alone (the chunk's features are fixed), so a
    repeat is the same array, bit for bit."""
    value.flags.writeable = False
    cache.pop(key, None)
    cache[key] = value
    # list(...) and next(iter(...)) are single C calls: safe with threads sharing the data
    while len(kept := list(cache.values())) > 1 and (
        len(kept) > _BOOTSTRAP_CACHE_ENTRIES or sum(v.nbytes for v in kept) > _BOOTSTRAP_CACHE_BYTES
    ):
        cache.pop(next(iter(cache), None), None)


def _bootstrap_product(qc: QChunk, xn: Any) -> np.ndarray:
    rows = qc.alive_rows
    if rows is not None and isinstance(qc.x, OneHot):  # keep the alive rows' pair index
        if qc.x_alive is None:
            qc.x_alive = (qc.x.take(rows), None if qc.w is None else qc.w[rows])
        x_alive, w_alive = qc.x_alive
        return cross(x_alive, xn, w_alive)
    return cross(qc.x, xn, qc.w, rows=rows)


@dataclass(frozen=True, eq=False)
class PreparedData:
    """In-memory transitions with their policy-independent LSTD-Q statistics computed once.

    Pass it in place of ``data`` to :func:`lstd_q`, :func:`lstd_mu_q` and
    :func:`lstdmu.lspi` when the same data are used many times (the
    apprenticeship loop). Its chunks also keep the bootstrap products of the last
    greedy policies met (by their actions on the next states; see ``_remember``).
    """

    __repr__ = short_repr

    chunks: list[QChunk]
    psi_sa: StateAction
    truncation_as_terminal: bool
    #: the in-memory batch it was prepared from (a reference, not a copy), or None for a
    #: streamed source: what a consumer needing the rows themselves (the ``ope`` rule) reads
    source: Any = None

    def __len__(self) -> int:
        return sum(len(c.chunk) for c in self.chunks)


def prepare(
    data: Source, psi_sa: StateAction, *, truncation_as_terminal: bool = False
) -> PreparedData:
    """Compute once what every LSTD-Q system on ``data`` with ``psi_sa`` shares."""
    psi_sa = check_state_action(psi_sa)
    with blas_threads_for(known_n_features(psi_sa)):
        chunks = [
            prepare_q_chunk(c, psi_sa, truncation_as_terminal) for c in row_blocks(data, psi_sa)
        ]
    kept = data if isinstance(data, Transitions) else None
    return PreparedData(chunks, psi_sa, bool(truncation_as_terminal), kept)


def check_state_action(psi_sa: Any) -> StateAction:
    if not isinstance(psi_sa, StateAction):
        raise DataError(
            "psi_sa: expected lstdmu.features.StateAction(base, n_actions), "
            f"got {type(psi_sa).__name__}"
        )
    return psi_sa


def q_chunks(source: Source | PreparedData, psi_sa: StateAction, truncation_as_terminal: bool):
    """Prepared chunks of a source (passed through when already prepared)."""
    if isinstance(source, PreparedData):
        if source.psi_sa is not psi_sa or source.truncation_as_terminal != truncation_as_terminal:
            raise DataError(
                "prepared data: expected the psi_sa object and truncation_as_terminal it was "
                f"prepared with ({source.psi_sa!r} at {id(source.psi_sa):#x}, "
                f"{source.truncation_as_terminal}), got ({psi_sa!r} at {id(psi_sa):#x}, "
                f"{truncation_as_terminal})"
            )
        yield from source.chunks
        return
    for chunk in row_blocks(source, psi_sa):
        yield prepare_q_chunk(chunk, psi_sa, truncation_as_terminal)


def _diagonal_blocks(gram: np.ndarray, n_actions: int) -> np.ndarray:
    """``psi(s, a)^T diag(w) base(s)`` from the Gram matrix of ``psi(s, a) = e_a (x) base(s)``:
    its ``a``-th row block is the ``(a, a)`` diagonal block of the Gram matrix."""
    k = gram.shape[0] // n_actions
    blocks = [gram[a * k : (a + 1) * k, a * k : (a + 1) * k] for a in range(n_actions)]
    return np.concatenate(blocks)


def q_chunk_statistics(
    qc: QChunk,
    psi_sa: StateAction,
    policy: Any,
    targets: FeatureMap | None,
    gamma: float,
    with_b: bool = True,
) -> LSTDStatistics:
    """One prepared chunk's state-action statistics for ``policy``."""
    a = qc.gram - gamma * q_chunk_bootstrap(qc, psi_sa, policy)
    if with_b:
        own = (psi_sa.base, qc.base, lambda: _diagonal_blocks(qc.gram, psi_sa.n_actions))
        b = _target_parts(qc.chunk, qc.x, targets, qc.w, gamma, own=own)
    else:
        b = np.zeros((a.shape[0], 0))
    return LSTDStatistics(a, b, len(qc.chunk), qc.start_observations, np.diag(qc.gram).copy())


def q_system(
    source: Source | PreparedData,
    psi_sa: StateAction,
    policy: Any,
    targets: FeatureMap | None,
    gamma: float,
    truncation_as_terminal: bool,
) -> LSTDStatistics:
    with blas_threads_for(known_n_features(psi_sa)):
        return LSTDStatistics.total(
            q_chunk_statistics(qc, psi_sa, policy, targets, gamma)
            for qc in q_chunks(source, psi_sa, truncation_as_terminal)
        )


def lstd_statistics(
    data: Source | PreparedData,
    phi: FeatureMap | Callable[[np.ndarray], np.ndarray] | None,
    psi: FeatureMap | StateAction | Callable[[np.ndarray], np.ndarray],
    *,
    gamma: float,
    policy: Any = None,
    truncation_as_terminal: bool = False,
    with_b: bool = True,
) -> LSTDStatistics:
    """The sums ``A`` (without ridge) and ``B`` of an LSTD system over ``data``.

    The one implementation behind :func:`lstdmu.lstd_mu`, :func:`lstdmu.lstd`,
    :func:`lstdmu.lstd_mu_q`, :func:`lstdmu.lstd_q`, streaming and :mod:`lstdmu.td.distributed`:
    statistics of disjoint pieces of data add up (:meth:`LSTDStatistics.total`, ``+``) to
    those of the whole, and ``LSTDStatistics.solve(ridge)`` gives ``Xi``.

    Parameters
    ----------
    data : Transitions, iterable of Transitions, or PreparedData (state-action form)
    phi : feature map ``(n, p)``, a scalar reward ``obs -> (n,)`` (``p = 1``), or None for
        the recorded transition rewards
    psi : feature map (state form, as :func:`lstd_mu`) or StateAction (with ``policy``,
        as :func:`lstd_mu_q`)
    gamma : float in [0, 1)
    policy : the target policy of the state-action form
    truncation_as_terminal : bool
    with_b : bool
        False: ``B`` is left out (shape ``(q, 0)``), as LSPI needs only ``A`` after its
        first iteration.
    """
    with blas_threads_for(known_n_features(psi)):
        return _lstd_statistics(data, phi, psi, gamma, policy, truncation_as_terminal, with_b)


def _lstd_statistics(data, phi, psi, gamma, policy, truncation_as_terminal, with_b):
    gamma, _ = check_params(gamma, 0.0)
    targets = None if phi is None else as_feature_map(phi)
    if isinstance(psi, StateAction):
        if policy is None:
            raise DataError("lstd_statistics: a StateAction psi needs the target policy")
        return LSTDStatistics.total(
            q_chunk_statistics(qc, psi, policy, targets, gamma, with_b)
            for qc in q_chunks(data, psi, truncation_as_terminal)
        )
    if policy is not None:
        raise DataError(
            "lstd_statistics: a policy is for the state-action form; expected psi to be a "
            f"StateAction, got {type(psi).__name__}"
        )
    psi = as_feature_map(psi)
    return LSTDStatistics.total(
        _state_chunk(chunk, psi, targets, gamma, truncation_as_terminal, with_b)
        for chunk in row_blocks(data, psi)
    )
