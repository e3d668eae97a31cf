"""Apprenticeship learning via inverse reinforcement learning (Abbeel & Ng 2004).

The loop (Klein et al. 2011, section 2): start from ``pi^(0)``; at step ``j`` find
reward weights ``theta^(j)`` and a margin ``t^(j)`` from the expert's feature
expectation ``mu_E`` and those of the policies so far; stop when ``t^(j)`` is small;
otherwise solve the MDP for ``R = theta^(j) . phi`` and estimate the new policy's
``mu^(j)``. Two steps for ``theta``:

- projection: ``mubar_0 = mu^(0)``; ``mubar_j = mubar_{j-1} + [(mu^(j) - mubar_{j-1}).(mu_E -
  mubar_{j-1}) / ||mu^(j) - mubar_{j-1}||^2] (mu^(j) - mubar_{j-1})``;
  ``theta = (mu_E - mubar) / ||mu_E - mubar||``, ``t = ||mu_E - mubar||``.
- max-margin: ``max t`` s.t. ``theta . mu_E >= theta . mu^(k) + t`` for all k,
  ``||theta||_2 <= 1`` (a second-order cone program, solved by Clarabel through cvxpy).

Stopping rules (``stop``):

- ``"relative"`` (the default): ``t^(j) <= eps * ||mu_E||_2``. Scale-free: ``mu`` (and so
  ``t``) grows with the features' scale and as ``1 / (1 - gamma)`` with the discount, and
  the same ``eps`` stops after the same iterations at every scale.
- ``"absolute"``: ``t^(j) <= eps``, in the units of ``mu`` (SPEC 2, the paper's rule; the
  reproduction's experiments pass it, :data:`lstdmu.experiments.base.IRL_STOP`).

Feature expectations come from a pluggable estimator (:mod:`lstdmu.irl.estimators`)
and the MDP from a pluggable solver (:mod:`lstdmu.irl.solvers`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._params import progress, short_repr
from ..data import Transitions
from ..errors import DataError
from ..features.maps import FeatureMap, Tabular, as_feature_map, known_n_features
from ..policies.base import ConstantPolicy, MixturePolicy, feature_observation_shape
from ..policies.rewards import LinearReward
from ..registry import register
from ..threads import blas_threads_for
from .base import BatchProblem
from .final import DEFAULT_FINAL_RULE
from .learner import LearnerMixin, shows_progress

__all__ = [
    "ApprenticeshipLearner",
    "ApprenticeshipResult",
    "IterationRecord",
    "attach_truth",
    "max_margin_step",
    "mixture_weights",
    "projection_step",
    "resolve_estimator",
    "run_apprenticeship",
    "run_apprenticeship_batch",
    "stop_threshold",
]

#: The stopping rules of the loop (see the module docstring).
STOP_RULES = ("relative", "absolute")


def stop_threshold(stop: str, eps: float, mu_expert: np.ndarray) -> float:
    """The loop stops when ``t <= stop_threshold(stop, eps, mu_E)``: ``eps * ||mu_E||_2``
    (``"relative"``) or ``eps`` (``"absolute"``)."""
    if stop not in STOP_RULES:
        raise DataError(f"stop: expected one of {STOP_RULES}, got {stop!r}")
    if stop == "absolute":
        return float(eps)
    return float(eps) * float(np.linalg.norm(mu_expert))


def _zero_policy(solver: Any) -> ConstantPolicy:
    """``pi^(0)``: action 0 everywhere, told the observation shape of the solver's features
    (when it has any), so that the saved policy takes one observation as one."""
    psi_sa = getattr(solver, "psi_sa", None)
    if psi_sa is None:
        return ConstantPolicy(0)
    return ConstantPolicy(
        0, psi_sa.n_actions, observation_shape=feature_observation_shape(psi_sa.base)
    )


def projection_step(
    mu_new: np.ndarray, mubar_prev: np.ndarray | None, mu_expert: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float]:
    """One projection step: ``(mubar_j, theta_{j+1}, t_{j+1})``.

    With ``mubar_prev=None`` (the first policy) ``mubar_0 = mu^(0)``. When
    ``mu_E = mubar`` exactly, ``theta`` is zero and ``t = 0``.
    """
    mu_new, mu_e = np.asarray(mu_new, float), np.asarray(mu_expert, float)
    if mubar_prev is None:
        mubar = mu_new.copy()
    else:
        d = mu_new - mubar_prev
        dd = float(d @ d)
        mubar = mubar_prev + (float(d @ (mu_e - mubar_prev)) / dd) * d if dd > 0 else mubar_prev
    gap = mu_e - mubar
    t = float(np.linalg.norm(gap))
    theta = gap / t if t > 0 else np.zeros_like(gap)
    return mubar, theta, t


def _solve_cvx(problem: Any) -> None:
    import cvxpy as cp

    try:
        problem.solve(solver=cp.CLARABEL)
    except cp.error.SolverError:  # rare numerical trouble: let cvxpy pick another
        problem.solve()
    if problem.status not in ("optimal", "optimal_inaccurate"):
        raise DataError(f"cone program: expected an optimal solution, got status {problem.status}")


def max_margin_step(mus: np.ndarray, mu_expert: np.ndarray) -> tuple[np.ndarray, float]:
    """Abbeel & Ng's max-margin step: ``(theta, t)`` of the SOCP.

    ``max_{t, ||theta||_2 <= 1} t`` subject to ``theta . (mu_E - mu^(k)) >= t`` for every
    row ``mu^(k)`` of ``mus`` (shape ``(k, p)``). When ``mu_E`` lies outside the convex
    hull of the ``mu^(k)``, ``t`` is its distance to the hull and ``||theta|| = 1``.
    """
    import cvxpy as cp

    m = np.atleast_2d(np.asarray(mus, dtype=np.float64))
    mu_e = np.asarray(mu_expert, dtype=np.float64)
    if m.shape[1:] != mu_e.shape:
        raise DataError(
            f"max_margin_step: expected mus of shape (k, {mu_e.shape[0]}), got {m.shape}"
        )
    theta, t = cp.Variable(mu_e.shape[0]), cp.Variable()
    prob = cp.Problem(cp.Maximize(t), [(mu_e[None, :] - m) @ theta >= t, cp.norm(theta, 2) <= 1])
    _solve_cvx(prob)
    return np.asarray(theta.value, dtype=np.float64), float(t.value)


def mixture_weights(mus: np.ndarray, mu_expert: np.ndarray) -> np.ndarray:
    """``lambda = argmin_{lambda in simplex} ||mu_E - sum_j lambda_j mu^(j)||_2``.

    ``mus`` has shape ``(k, p)``; returns ``lambda`` of shape ``(k,)`` (Abbeel & Ng 2004,
    section 3): the weights of the minimum-norm point of the convex hull of the rows of
    ``Q = mus - mu_E``, by Wolfe's (1976) algorithm in numpy. From the nearest ``mu^(j)``,
    each major cycle adds the point that most violates optimality (``min_j q_j . x >=
    x . x``); each minor cycle solves the KKT system of the affine minimum-norm problem on
    the support ``S``, ``[[Q_S Q_S^T, 1], [1^T, 0]] [a; nu] = [0; 1]``, and drops the
    weights that turn negative. The weights are exact to rounding (a vertex gives a unit
    vector, an interior point its barycentric weights).
    """
    m = np.atleast_2d(np.asarray(mus, dtype=np.float64))
    mu_e = np.asarray(mu_expert, dtype=np.float64)
    if m.shape[1:] != mu_e.shape:
        raise DataError(
            f"mixture_weights: expected mus of shape (k, {mu_e.shape[0]}), got {m.shape}"
        )
    if not (np.all(np.isfinite(m)) and np.all(np.isfinite(mu_e))):
        raise DataError("mixture_weights: expected finite mus and mu_expert, got a NaN or inf")
    if len(m) == 1:
        return np.ones(1)
    q = m - mu_e
    lam = _min_norm_weights(q)
    # the affine minimiser of the support in index order: the weights do not depend on the
    # order the cycles met the points (and equal those of the QP + polish this replaced)
    support = np.flatnonzero(lam > 0)
    a = _affine_min_norm(q[support])
    if a is not None and np.all(a > 0):
        exact = np.zeros_like(lam)
        exact[support] = a
        if np.linalg.norm(exact @ q) <= np.linalg.norm(lam @ q):
            lam = exact
    return lam / lam.sum()


def _affine_min_norm(q: np.ndarray) -> np.ndarray | None:
    """Weights ``a`` (summing to 1) of the minimum-norm point of the affine hull of the rows
    of ``q``: the KKT system ``[[q q^T, 1], [1^T, 0]] [a; nu] = [0; 1]`` (least squares when
    the rows are affinely dependent)."""
    k = len(q)
    kkt = np.zeros((k + 1, k + 1))
    kkt[:k, :k] = q @ q.T
    kkt[:k, k] = kkt[k, :k] = 1.0
    rhs = np.zeros(k + 1)
    rhs[k] = 1.0
    sol = np.linalg.lstsq(kkt, rhs, rcond=None)[0]
    a = sol[:k]
    if not np.all(np.isfinite(a)) or abs(a.sum() - 1.0) > 1e-9:
        return None
    return a


def _min_norm_weights(q: np.ndarray, max_iter: int = 1000) -> np.ndarray:
    """Wolfe's minimum-norm-point algorithm on the rows of ``q`` (shape ``(k, p)``): the
    simplex weights of the point of ``conv(q)`` nearest the origin. Should the cycles not
    settle (rounding at the optimum), the best weights seen are returned."""
    k = len(q)
    sq = np.einsum("ij,ij->i", q, q)
    tol = 1e-12 * max(float(sq.max()), 1e-300)
    first = int(np.argmin(sq))
    support = [first]
    lam = np.zeros(k)
    lam[first] = 1.0
    best, best_norm = lam.copy(), float(sq[first])
    for _ in range(max_iter):
        x = lam @ q
        norm = float(x @ x)
        if norm < best_norm:
            best, best_norm = lam.copy(), norm
        # major cycle: stop when no point lies strictly beyond the supporting plane at x
        scores = q @ x
        j = int(np.argmin(scores))
        if scores[j] >= norm - tol or j in support:
            return best
        support.append(j)
        # minor cycles: the affine minimiser of the support, kept inside the simplex
        for _ in range(k + 1):
            a = _affine_min_norm(q[support])
            if a is None:
                return best
            if np.all(a > 0):
                lam[:] = 0.0
                lam[support] = a
                break
            cur = lam[support]
            neg = a <= 0
            step = float(np.min(cur[neg] / (cur[neg] - a[neg])))
            new = (1 - step) * cur + step * a
            lam[:] = 0.0
            lam[support] = new
            support = [j for j, v in zip(support, new, strict=True) if v > 1e-15]
            lam[support] /= lam[support].sum()
    return best


def resolve_estimator(estimator: Any, expert_data: Transitions | None) -> Any:
    """``estimator.for_expert(expert_data)`` where the estimator has it, else itself."""
    for_expert = getattr(estimator, "for_expert", None)
    return for_expert(expert_data) if callable(for_expert) else estimator


@dataclass
class IterationRecord:
    """One policy of the loop. ``iteration`` 0 is ``pi^(0)``; ``theta``/``t`` are those
    that produced the policy (none for ``pi^(0)``)."""

    __repr__ = short_repr

    iteration: int
    policy: Any
    mu: np.ndarray
    estimated_error: float
    theta: np.ndarray | None = None
    t: float = float("nan")
    true_mu: np.ndarray | None = None
    true_error: float = float("nan")
    true_value: float = float("nan")


@dataclass
class ApprenticeshipResult:
    """Everything the loop saw; ``records[j]`` is policy ``pi^(j)``.

    ``picks`` (filled by :class:`ApprenticeshipLearner`): every selection rule's pick,
    name -> iteration (:mod:`lstdmu.irl.selection`); ``pick_errors``: name -> why a rule
    could not pick (what the data lacked); ``selected``: the name of the rule whose
    policy the learner kept.
    """

    __repr__ = short_repr

    mu_expert: np.ndarray
    records: list[IterationRecord]
    converged: bool
    final_t: float
    threshold: float = float("nan")  # the loop stopped when t <= threshold (its rule's eps)
    true_mu_expert: np.ndarray | None = None
    true_value_expert: float = float("nan")
    picks: dict[str, int] = field(default_factory=dict)
    pick_errors: dict[str, str] = field(default_factory=dict)
    selected: str | None = None
    _mixture: tuple[Any, np.ndarray] | None = field(
        default=None, init=False, repr=False, compare=False
    )

    @property
    def policies(self) -> list[Any]:
        return [r.policy for r in self.records]

    @property
    def best_by_estimate(self) -> IterationRecord:
        """Lowest estimated ``||mu_hat^(j) - mu_hat_E||`` (ties: earliest)."""
        return min(self.records, key=lambda r: (r.estimated_error, r.iteration))

    @property
    def best_by_true_error(self) -> IterationRecord:
        """Lowest true ``||mu^(j) - mu_E||`` (needs an evaluator)."""
        if self.true_mu_expert is None:
            raise DataError("best_by_true_error: the loop ran without an evaluator")
        return min(self.records, key=lambda r: (r.true_error, r.iteration))

    def mixture_weights(self) -> np.ndarray:
        """Abbeel & Ng's ``lambda`` over all policies, from the estimated ``mu`` (solved on
        first request, then reused while the records and ``mu_expert`` are the same)."""
        mus = np.stack([r.mu for r in self.records])
        key = (mus.tobytes(), mus.shape, np.asarray(self.mu_expert).tobytes())
        if self._mixture is None or self._mixture[0] != key:
            self._mixture = (key, mixture_weights(mus, self.mu_expert))
        return self._mixture[1].copy()

    def mixture(self) -> MixturePolicy:
        """Abbeel & Ng's mixed policy over all policies, weights from the estimated ``mu``."""
        return MixturePolicy(self.policies, self.mixture_weights())


def _theta_t(method: str, records: list[IterationRecord], mubar, mu_e):
    if method == "projection":
        return projection_step(records[-1].mu, mubar, mu_e)
    theta, t = max_margin_step(np.stack([r.mu for r in records]), mu_e)
    return mubar, theta, t


def run_apprenticeship_batch(
    mu_experts: Sequence[np.ndarray],
    estimate_many: Callable[[list[Any]], Sequence[np.ndarray]],
    solvers: Sequence[Callable[[LinearReward], Any]],
    phi: FeatureMap,
    *,
    method: str = "projection",
    eps: float = 0.1,
    max_iter: int = 40,
    stop: str = "relative",
    initial_policies: Sequence[Any] | None = None,
    callback: Callable[[int, IterationRecord], None] | None = None,
) -> list[ApprenticeshipResult]:
    """Independent loops run in lockstep (see the module docstring for one loop).

    Loop ``i`` has its expert ``mu_experts[i]`` and its solver ``solvers[i]``; at
    each iteration the new policies of all unfinished loops are estimated in one call
    ``estimate_many(policies) -> one mu_hat(s0) per policy``, so that a Monte-Carlo
    estimator can simulate them together. ``callback(i, record)`` is called as each
    loop's record is made (``pi^(0)`` included), e.g. to show progress or save it.
    Loop ``i`` stops when ``t <= stop_threshold(stop, eps, mu_experts[i])``.
    """
    if method not in ("projection", "max_margin"):
        raise DataError(f"method: expected 'projection' or 'max_margin', got {method!r}")
    if int(max_iter) < 0 or not np.isfinite(eps):
        raise DataError(f"expected max_iter >= 0 and finite eps, got {max_iter}, {eps}")
    if len(solvers) != len(mu_experts):
        raise DataError(f"expected one solver per loop ({len(mu_experts)}), got {len(solvers)}")
    mu_es = [np.asarray(m, dtype=np.float64) for m in mu_experts]
    if eps < 0:
        raise DataError(f"eps: expected >= 0, got {eps}")
    limits = [stop_threshold(stop, eps, m) for m in mu_es]
    n = len(mu_es)
    pi0s = (
        [_zero_policy(solver) for solver in solvers]
        if initial_policies is None
        else list(initial_policies)
    )

    def estimates(policies: list[Any]) -> list[np.ndarray]:
        out = [np.asarray(m, dtype=np.float64) for m in estimate_many(policies)]
        if len(out) != len(policies):
            raise DataError(f"estimate_many: expected {len(policies)} estimates, got {len(out)}")
        return out

    records = [
        [IterationRecord(0, pi, mu, float(np.linalg.norm(mu - mu_e)))]
        for pi, mu, mu_e in zip(pi0s, estimates(pi0s), mu_es, strict=True)
    ]
    if callback is not None:
        for i in range(n):
            callback(i, records[i][0])
    mubar: list[np.ndarray | None] = [None] * n
    t = [float("nan")] * n
    converged = [False] * n
    for j in range(1, int(max_iter) + 1):
        new = []
        for i in range(n):
            if converged[i]:
                continue
            mubar[i], theta, t[i] = _theta_t(method, records[i], mubar[i], mu_es[i])
            if t[i] <= limits[i]:
                converged[i] = True
            else:
                new.append((i, solvers[i](LinearReward(theta, phi)), theta))
        if not new:
            break
        for (i, policy, theta), mu in zip(new, estimates([p for _, p, _ in new]), strict=True):
            err = float(np.linalg.norm(mu - mu_es[i]))
            records[i].append(IterationRecord(j, policy, mu, err, theta, t[i]))
            if callback is not None:
                callback(i, records[i][-1])
    for i in range(n):
        if not converged[i]:  # the criterion after the last policy
            _, _, t[i] = _theta_t(method, records[i], mubar[i], mu_es[i])
            converged[i] = t[i] <= limits[i]
    return [
        ApprenticeshipResult(mu_es[i], records[i], converged[i], float(t[i]), limits[i])
        for i in range(n)
    ]


def run_apprenticeship(
    mu_expert: np.ndarray,
    estimate: Callable[[Any], np.ndarray],
    solve: Callable[[LinearReward], Any],
    phi: FeatureMap,
    *,
    method: str = "projection",
    eps: float = 0.1,
    max_iter: int = 40,
    stop: str = "relative",
    initial_policy: Any = None,
    evaluate: Callable[[Any], np.ndarray] | None = None,
    true_mu_expert: np.ndarray | None = None,
    true_theta: np.ndarray | None = None,
    callback: Callable[[IterationRecord], None] | None = None,
) -> ApprenticeshipResult:
    """One loop on plain callables (see the module docstring).

    ``estimate(policy) -> mu_hat(s0)``, ``solve(reward) -> policy``; an optional
    ``evaluate(policy) -> true mu(s0)`` records true errors (and true values when
    ``true_theta`` is given) without influencing the loop.
    """
    (result,) = run_apprenticeship_batch(
        [mu_expert],
        lambda policies: [estimate(p) for p in policies],
        [solve],
        phi,
        method=method,
        eps=eps,
        max_iter=max_iter,
        stop=stop,
        initial_policies=None if initial_policy is None else [initial_policy],
        callback=None if callback is None else (lambda _, record: callback(record)),
    )
    if evaluate is not None and true_mu_expert is not None:
        attach_truth(result, evaluate, true_mu_expert, true_theta)
    return result


def attach_truth(
    result: ApprenticeshipResult,
    evaluate: Callable[[Any], np.ndarray],
    true_mu_expert: np.ndarray,
    true_theta: np.ndarray | None = None,
) -> ApprenticeshipResult:
    """Record true feature expectations, errors and values of every policy of a result."""
    result.true_mu_expert = np.asarray(true_mu_expert, dtype=np.float64)
    for rec in result.records:
        rec.true_mu = np.asarray(evaluate(rec.policy), dtype=np.float64)
        rec.true_error = float(np.linalg.norm(rec.true_mu - result.true_mu_expert))
        if true_theta is not None:
            rec.true_value = float(true_theta @ rec.true_mu)
    if true_theta is not None:
        result.true_value_expert = float(true_theta @ result.true_mu_expert)
    return result


DEFAULT_SELECT = "agreement"  # the measured best rule (benchmarks/SELECTION.md)
# tabular features (from_problem): LSTD-mu + its own estimate, 0.40 / 0.40 / 0.32 on the
# quality benchmark's GridWorld (1 / 5 / 10 expert episodes) where agreement gets 0.30 /
# 0.32 / 0.25 (docs/quality/results.csv, 10 seeds)
TABULAR_SELECT = "estimate"
# tabular features (from_problem) with fewer than TABULAR_MAX_MARGIN_BELOW iterations:
# the max-margin step. The projection loop's policies alternate between good ones and
# ones that stay in a cell whose learnt reward beats the way to the goal; under a
# 10-iteration cap whether a good one comes up is chance. Quality benchmark's GridWorld
# (10 seeds, 1 / 5 / 10 expert episodes, LSTD-mu + estimate), 10 iterations: projection
# 0.396 / 0.395 / 0.323, max-margin 0.393 / 0.394 / 0.396; 20 iterations: 0.397 / 0.393 /
# 0.395 against 0.395 / 0.392 / 0.396; learn's 40 (eps 0.1): 0.399 / 0.397 / 0.396 against
# 0.397 / 0.394 / 0.397, and on Taxi-v4 (40 iterations) projection 56% deliveries against
# 40% (benchmarks/GRID21.md): with the iterations, projection stays
TABULAR_METHOD = "max_margin"
TABULAR_MAX_MARGIN_BELOW = 20


@register("algorithm", "abbeel-ng")
class ApprenticeshipLearner(LearnerMixin):
    """Abbeel & Ng's apprenticeship learning with pluggable estimator and solver.

    Parameters
    ----------
    estimator : LSTDEstimator, MonteCarloEstimator, ExactEstimator or any object
        with ``expert(expert_data, expert_policy)`` and ``policy(policy)``.
    solver : LSPISolver, ValueIterationSolver or any object with ``solve(reward)``.
    phi : feature map
        Reward features (``R = theta . phi``).
    method : "projection" or "max_margin"
    eps : float
        Stop when ``t^(j) <= eps * ||mu_E||`` (``stop="relative"``) or ``t^(j) <= eps``
        (``stop="absolute"``, SPEC 2's rule in the units of ``mu``).
    stop : {"relative", "absolute"}
        The stopping rule (module docstring); relative is scale-free: ``mu`` grows with the
        features and as ``1 / (1 - gamma)``.
    max_iter : int
        At most this many policies after ``pi^(0)``.
    initial_policy : policy, optional
        ``pi^(0)``; default action 0 everywhere (greedy in zero weights).
    select : str or rule object
        Which policy ``policy_`` is: a name of :data:`lstdmu.irl.selection.SELECTION_RULES`
        (``first``, ``estimate``, ``agreement``, ``ope``, ``mixture``) or an object with
        ``name`` and ``pick(result, context)``. Default (None): ``DEFAULT_SELECT``
        (``"agreement"``, the measured best: ``benchmarks/SELECTION.md``), or
        ``"estimate"`` when ``fit`` gets no expert transitions (``result_.selected``
        says which).
    record_picks : bool
        Also compute every other registered rule's pick into ``result_.picks``.
    evaluator : estimator, optional
        Computes true feature expectations (a simulator or the exact model) to
        record true errors; never used by the loop's decisions.
    true_theta : ndarray, optional
        The true reward's weights, to record true values ``V^(j)(s0)``.
    verbose : bool or None
        A progress bar on stderr during ``fit``, shown on a terminal (or in Jupyter) only.
        None (the default): on, unless ``fit`` gets a ``callback``, another live display
        is running, or it runs in a worker (:func:`lstdmu.irl.learner.shows_progress`).
    final_solver : object with ``solve(reward)``, optional
        Solves the picked reward once more after the loop; ``policy_`` is its policy
        if ``final_rule`` keeps it (:mod:`lstdmu.irl.final`: a fast solver in the loop,
        a strong one at the end).
    final_rule : {"agreement", "estimate", "always"}
        :func:`lstdmu.irl.final.keep_final`'s rule (``final_`` records its decision);
        default ``"estimate"`` (:data:`lstdmu.irl.final.DEFAULT_FINAL_RULE`).

    Attributes (after ``fit``)
    --------------------------
    result_ : ApprenticeshipResult (with ``picks`` of every rule)
    policy_ : the selected policy (a ``MixturePolicy`` for ``select="mixture"``), or
        ``final_solver``'s for ``reward_``
    loop_policy_ : the loop's selected policy (``policy_`` without a final solver)
    final_ : dict or None, the final solver's decision (:func:`lstdmu.irl.final.keep_final`)
    reward_ : LinearReward of the picked policy's ``theta`` (``pi^(0)``: the first ``theta``)
    """

    def __init__(
        self,
        estimator: Any,
        solver: Any,
        phi: Any,
        *,
        method: str = "projection",
        eps: float = 0.1,
        max_iter: int = 40,
        stop: str = "relative",
        initial_policy: Any = None,
        select: Any = None,
        record_picks: bool = True,
        evaluator: Any = None,
        true_theta: np.ndarray | None = None,
        verbose: bool | None = None,
        final_solver: Any = None,
        final_rule: str = DEFAULT_FINAL_RULE,
    ) -> None:
        self.estimator, self.solver, self.phi = estimator, solver, phi
        self.verbose, self.final_solver, self.final_rule = verbose, final_solver, final_rule
        self.method, self.eps, self.max_iter, self.stop = method, eps, max_iter, stop
        self.initial_policy, self.evaluator, self.true_theta = initial_policy, evaluator, true_theta
        self.select, self.record_picks = select, record_picks

    @classmethod
    def from_problem(
        cls,
        problem: BatchProblem,
        *,
        method: str | None = None,
        eps: float = 0.1,
        max_iter: int = 40,
        stop: str = "relative",
        estimator: str | None = None,
        select: Any = None,
        record_picks: bool = True,
        verbose: bool | None = None,
        final_solver: str | None = None,
        final_solver_options: Any = None,
        final_rule: str = DEFAULT_FINAL_RULE,
    ) -> ApprenticeshipLearner:
        """Batch apprenticeship learning on ``problem`` (Klein et al. 2011): every MDP by
        LSPI on ``problem.data``, every policy's ``mu`` by the batch estimator ``estimator``
        (a name of ``ESTIMATORS``: ``"lstd"``, the paper's state-action LSTD-mu, on the same
        prepared data; ``"averager"``, the bounded kNN averager, the default except for
        tabular features, where LSTD-mu is the regularised empirical model), and the
        policy kept by the rule ``select`` (default ``DEFAULT_SELECT``; ``TABULAR_SELECT``,
        the loop's own estimate, for tabular features), with the step ``method``
        (default ``"projection"``; ``TABULAR_METHOD``, max-margin, for tabular features
        with ``max_iter`` below ``TABULAR_MAX_MARGIN_BELOW``, 20: it needs fewer
        iterations there, projection is as good given more). ``final_solver`` (a name of
        :data:`lstdmu.irl.final.FINAL_SOLVERS`, with ``final_solver_options``) re-solves
        the picked reward on ``problem.data`` (default None: no re-solve), kept by
        ``final_rule``."""
        from .estimators import DEFAULT_ESTIMATOR, make_estimator
        from .final import make_final_solver

        # tabular features: LSTD-mu with its ridge is the empirical model, regularised where
        # the data lack an action (where the averager is undefined)
        default = "lstd" if isinstance(problem.phi, Tabular) else DEFAULT_ESTIMATOR
        name = default if estimator is None else estimator
        if select is None and isinstance(problem.phi, Tabular):
            select = TABULAR_SELECT
        if method is None:
            few = int(max_iter) < TABULAR_MAX_MARGIN_BELOW
            method = TABULAR_METHOD if isinstance(problem.phi, Tabular) and few else "projection"
        prepared = problem.prepared()
        mu_estimator = make_estimator(
            name,
            phi=problem.phi,
            psi=problem.phi,
            psi_sa=problem.psi_sa,
            gamma=problem.gamma,
            data=prepared if name == "lstd" else problem.data,
            ridge=problem.ridge,
            truncation_as_terminal=problem.truncation_as_terminal,
        )
        solver = problem.mdp_solver(prepared)
        return cls(
            mu_estimator,
            solver,
            problem.phi,
            method=method,
            eps=eps,
            max_iter=max_iter,
            stop=stop,
            select=select,
            record_picks=record_picks,
            verbose=verbose,
            final_solver=make_final_solver(problem, final_solver, final_solver_options),
            final_rule=final_rule,
        )

    def fit(
        self,
        expert_data: Transitions | None,
        *,
        expert_policy: Any = None,
        callback: Callable[[IterationRecord], None] | None = None,
    ) -> ApprenticeshipLearner:
        """Run the loop on the expert's transitions; returns ``self``.

        ``callback(record)`` is called with each new :class:`IterationRecord`.
        """
        # BLAS threads chosen once for the whole loop (setting them costs up to a
        # millisecond on a busy machine): by the solver's unknowns where it has them
        psi_sa = getattr(self.solver, "psi_sa", None)
        with blas_threads_for(known_n_features(psi_sa) if psi_sa is not None else None):
            return self._fit(expert_data, expert_policy, callback)

    def _fit(self, expert_data, expert_policy, callback) -> ApprenticeshipLearner:
        from .selection import SELECTION_RULES, SelectionContext, get_rule

        if self.select is not None:
            rule = get_rule(self.select)
        else:  # the default needs the expert's transitions; without them (a simulator's or
            # the exact model's expert) the loop's own estimate is what there is
            rule = get_rule(DEFAULT_SELECT if expert_data is not None else "estimate")
        phi = as_feature_map(self.phi)
        estimator = resolve_estimator(self.estimator, expert_data)
        mu_e = estimator.expert(expert_data, expert_policy)
        true_mu_e = None
        if self.evaluator is not None and expert_policy is not None:
            true_mu_e = self.evaluator.policy(expert_policy)
        shown = shows_progress(self.verbose, callback)
        with progress(shown, type(self).__name__, int(self.max_iter) + 1) as advance:

            def on_record(record: IterationRecord) -> None:
                advance(1, error=record.estimated_error, t=record.t)
                if callback is not None:
                    callback(record)

            self.result_ = run_apprenticeship(
                mu_e,
                estimator.policy,
                self.solver.solve,
                phi,
                method=self.method,
                eps=self.eps,
                max_iter=self.max_iter,
                stop=self.stop,
                initial_policy=self.initial_policy,
                evaluate=None if self.evaluator is None else self.evaluator.policy,
                true_mu_expert=true_mu_e,
                true_theta=self.true_theta,
                callback=on_record,
            )
        result = self.result_
        context = SelectionContext(expert_data, estimator, records_from_estimator=True)
        result.picks[rule.name] = int(rule.pick(result, context))  # its errors propagate
        result.selected = rule.name
        if self.record_picks:
            for name, cls in SELECTION_RULES.items():
                if name == rule.name:
                    continue
                try:
                    result.picks[name] = int(cls().pick(result, context))
                except DataError as exc:  # recorded, not dropped: the data lacked something
                    result.pick_errors[name] = str(exc)
        best = result.records[result.picks[rule.name]]
        # a rule that keeps a record's policy (all but the mixture) is not asked again
        keeps = getattr(rule, "keeps_record", False)
        self.policy_ = best.policy if keeps else rule.policy(result, context)
        theta = best.theta
        if theta is None:
            theta = next((r.theta for r in self.result_.records if r.theta is not None), None)
        if theta is None:
            theta = np.zeros_like(mu_e)
        gamma = getattr(self.solver, "gamma", getattr(self.estimator, "gamma", None))
        self.reward_ = LinearReward(theta, phi, gamma=gamma)  # SPEC's terminal convention
        self.loop_policy_, self.final_ = self.policy_, None
        if self.final_solver is not None:
            from .final import keep_final

            final = self.final_solver.solve(self.reward_)
            self.final_ = keep_final(self.loop_policy_, final, expert_data, self.final_rule,
                                     estimator=estimator, mu_expert=mu_e)  # fmt: skip
            self.final_["solver"] = type(self.final_solver).__name__
            if self.final_["kept"] == "final":
                self.policy_ = final
        return self
