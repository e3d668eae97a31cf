"""Selection rules: which policy of an apprenticeship run to keep, from the batch only.

The loop (:mod:`.abbeel_ng`) returns policies ``pi^(0), pi^(1), ...``; Abbeel & Ng keep
their mixture, Klein et al. the one of lowest true error (which needs a simulator).
Each rule here is a small object with ``pick(result, context) -> iteration`` and
``policy(result, context) -> policy``, computed from what a user has: the expert's
transitions and the batch. ``SELECTION_RULES`` maps each name to its class.

- ``first`` (:class:`FirstRule`): ``pi^(1)``, the first policy learnt.
- ``estimate`` (:class:`EstimateRule`): the lowest estimated error
  ``||mu_hat^(j) - mu_hat_E||`` (the loop's own numbers; Klein et al.'s without a
  simulator).
- ``agreement`` (:class:`AgreementRule`): the largest share of expert transitions
  where ``pi^(j)`` takes the expert's action; ties broken by the log-likelihood of the
  expert's actions under a softmax of the policy's ``q_values``.
- ``ope`` (:class:`OPERule`): the lowest ``||mu_avg^(j) - mu_hat_E||`` with ``mu_avg``
  from the bounded averager (:class:`.estimators.AveragerEstimator`) on the batch.
- ``mixture`` (:class:`MixtureRule`): Abbeel & Ng's mixed policy, weights ``lambda``
  minimising ``||mu_hat_E - sum_j lambda_j mu_hat^(j)||`` over the simplex (its pick is
  the component of largest weight).

Ties go to the earliest iteration. A rule that needs what the data lacks raises
:class:`lstdmu.DataError` saying so.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .. import registry
from .._params import short_repr
from ..data import Transitions
from ..errors import DataError
from ..policies.base import MixturePolicy, check_actions
from ..td.statistics import PreparedData

__all__ = [
    "SELECTION_RULES",
    "AgreementRule",
    "EstimateRule",
    "FirstRule",
    "MixtureRule",
    "OPERule",
    "SelectionContext",
    "SelectionRule",
    "action_agreement",
    "get_rule",
]


@dataclass(frozen=True, eq=False)
class SelectionContext:
    """What a rule may look at besides the result: the expert's transitions and the
    loop's estimator (whose ``data`` is the batch)."""

    __repr__ = short_repr

    expert_data: Transitions | None
    estimator: Any = None
    #: every record's ``mu`` was estimated by ``estimator`` (the learner's own loop), so a
    #: rule evaluating with that estimator may take them as they are
    records_from_estimator: bool = False


@runtime_checkable
class SelectionRule(Protocol):
    """``pick(result, context) -> int`` (an iteration of ``result.records``) and
    ``policy(result, context)`` (the policy to use; usually that record's)."""

    name: str

    def pick(self, result: Any, context: SelectionContext) -> int: ...

    def policy(self, result: Any, context: SelectionContext) -> Any: ...


class _Rule:
    name = ""
    keeps_record = True  # policy() is the picked record's policy

    def pick(self, result: Any, context: SelectionContext) -> int:  # pragma: no cover
        raise NotImplementedError

    def policy(self, result: Any, context: SelectionContext) -> Any:
        return result.records[self.pick(result, context)].policy

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


@registry.register("rule", "first")
class FirstRule(_Rule):
    """``pi^(1)``, the first learnt policy (``pi^(0)`` if the loop stopped before it)."""

    name = "first"

    def pick(self, result: Any, context: SelectionContext) -> int:
        return result.records[1].iteration if len(result.records) > 1 else 0


@registry.register("rule", "estimate")
class EstimateRule(_Rule):
    """The lowest estimated error ``||mu_hat^(j) - mu_hat_E||`` (ties: earliest)."""

    name = "estimate"

    def pick(self, result: Any, context: SelectionContext) -> int:
        return result.best_by_estimate.iteration


def action_hits(policy: Any, data: Transitions) -> tuple[np.ndarray, bool]:
    """``(hits, stochastic)``: per expert transition, 1 where ``policy`` takes the expert's
    action and 0 elsewhere, or its probability of that action for a stochastic policy
    (one with ``probabilities``; then ``stochastic`` is True)."""
    obs, a = data.observations, data.actions
    probs_fn = getattr(policy, "probabilities", None)
    if callable(probs_fn):
        p = np.asarray(probs_fn(obs), dtype=np.float64)
        if p.ndim != 2 or p.shape[0] != len(a) or p.shape[1] <= a.max():
            raise DataError(
                f"policy.probabilities: expected shape ({len(a)}, > {a.max()}), got {p.shape}"
            )
        return p[np.arange(len(a)), a], True
    return (check_actions(policy(obs), len(a), None) == a).astype(np.float64), False


def action_agreement(policy: Any, data: Transitions, temperature: float = 1.0):
    """``(agreement, log-likelihood)`` of a policy on expert transitions.

    ``agreement = sum_t w_t 1[pi(s_t) = a_t] / sum_t w_t`` (for a stochastic policy
    ``pi(a_t | s_t)`` in place of the indicator); ``log-likelihood = sum_t w_t log
    softmax(Q(s_t) / temperature)[a_t] / sum_t w_t`` for a policy with ``q_values``
    (its ``probabilities`` for a stochastic one), NaN for one with neither.
    """
    obs, a = data.observations, data.actions
    w = data.sample_weights
    total = float(w.sum())
    if total <= 0:
        raise DataError("expert data: expected a positive total weight, got 0")
    rows = np.arange(len(a))
    hit, stochastic = action_hits(policy, data)
    if stochastic:
        with np.errstate(divide="ignore"):
            ll = float(w @ np.log(hit)) / total
        return float(w @ hit) / total, ll
    agree = float(w @ hit) / total
    q_fn = getattr(policy, "q_values", None)
    if not callable(q_fn):
        return agree, float("nan")
    q = np.asarray(q_fn(obs), dtype=np.float64) / float(temperature)
    if q.ndim != 2 or q.shape[0] != len(a) or q.shape[1] <= a.max():
        raise DataError(f"policy.q_values: expected shape ({len(a)}, > {a.max()}), got {q.shape}")
    z = q - q.max(axis=1, keepdims=True)
    logp = z - np.log(np.exp(z).sum(axis=1, keepdims=True))
    return agree, float(w @ logp[rows, a]) / total


@registry.register("rule", "agreement")
@dataclass(frozen=True)
class AgreementRule(_Rule):
    """The policy that acts most often as the expert did on the expert's transitions
    (:func:`action_agreement`); ties by the log-likelihood of a softmax of its learnt Q
    (at ``temperature``), then the earliest iteration."""

    temperature: float = 1.0
    name = "agreement"

    def scores(self, result: Any, context: SelectionContext) -> np.ndarray:
        """``(agreement, log-likelihood)`` per record, shape ``(n_records, 2)``."""
        data = context.expert_data
        if data is None:
            raise DataError("agreement: expected the expert's transitions, got None")
        return np.array([action_agreement(r.policy, data, self.temperature) for r in
                         result.records])  # fmt: skip

    def pick(self, result: Any, context: SelectionContext) -> int:
        s = self.scores(result, context)
        ll = np.where(np.isnan(s[:, 1]), -np.inf, s[:, 1])
        best = max(range(len(s)), key=lambda i: (s[i, 0], ll[i], -i))
        return result.records[best].iteration


@registry.register("rule", "ope")
@dataclass(frozen=True)
class OPERule(_Rule):
    """The lowest ``||mu_avg^(j) - mu_hat_E||``: every candidate evaluated off-policy by
    the bounded averager on the loop estimator's batch (the loop's own averager when it
    is one), against the loop's ``mu_hat_E``."""

    k: int = 5
    name = "ope"

    def averager(self, context: SelectionContext) -> Any:
        from .estimators import AveragerEstimator

        est = context.estimator
        inner = getattr(est, "estimator", None)  # a wrapper (learn's checkpoint replay)
        if isinstance(inner, AveragerEstimator):
            est = inner
        if isinstance(est, AveragerEstimator):  # its cells are built once, for both uses
            return est if est.k == self.k else replace(est, k=self.k)
        data = getattr(est, "data", None)
        if isinstance(data, PreparedData) and data.source is not None:
            data = data.source  # from_problem's LSTD-mu shares the solver's prepared batch
        if not isinstance(data, Transitions):
            raise DataError(
                "ope: expected the loop's estimator to hold a batch of Transitions as `data` "
                f"(to evaluate the candidates on), got {type(data).__name__}"
            )
        psi_sa = getattr(est, "psi_sa", None)
        return AveragerEstimator(
            est.phi,
            gamma=est.gamma,
            data=data,
            n_actions=None if psi_sa is None else psi_sa.n_actions,
            k=self.k,
            start_observations=getattr(est, "start_observations", None),
            truncation_as_terminal=getattr(est, "truncation_as_terminal", False),
        )

    def scores(self, result: Any, context: SelectionContext) -> np.ndarray:
        """``||mu_avg^(j) - mu_hat_E||`` per record, shape ``(n_records,)``."""
        avg = self.averager(context)
        est = context.estimator
        # the records' mu made by this very averager (the loop's): not computed again
        own = context.records_from_estimator and (
            avg is est or avg is getattr(est, "estimator", None)
        )
        mus = [r.mu if own else avg.policy(r.policy) for r in result.records]
        return np.array([np.linalg.norm(mu - result.mu_expert) for mu in mus])

    def pick(self, result: Any, context: SelectionContext) -> int:
        return result.records[int(np.argmin(self.scores(result, context)))].iteration


@registry.register("rule", "mixture")
class MixtureRule(_Rule):
    """Abbeel & Ng's mixed policy (one component drawn per episode); its pick is the
    component of largest weight."""

    name = "mixture"
    keeps_record = False

    def weights(self, result: Any) -> np.ndarray:
        return result.mixture_weights()

    def pick(self, result: Any, context: SelectionContext) -> int:
        return result.records[int(np.argmax(self.weights(result)))].iteration

    def policy(self, result: Any, context: SelectionContext) -> MixturePolicy:
        return result.mixture()


# a live view of the registry's "rule" kind
SELECTION_RULES = registry.table("rule")


def get_rule(select: Any) -> Any:
    """A rule object from a name of ``SELECTION_RULES`` or a rule object itself."""
    if isinstance(select, str):
        if select not in SELECTION_RULES:
            raise DataError(f"select: expected one of {sorted(SELECTION_RULES)}, got {select!r}")
        return SELECTION_RULES[select]()
    if callable(getattr(select, "pick", None)) and isinstance(getattr(select, "name", None), str):
        return select
    raise DataError(
        f"select: expected a rule name among {sorted(SELECTION_RULES)} or an object with "
        f"name and pick(result, context), got {type(select).__name__}"
    )
