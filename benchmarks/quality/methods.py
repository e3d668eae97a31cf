"""The methods of the quality benchmark, run on one batch, and how their rows are made.

A *batch* is what a user without a simulator has (:class:`lstdmu.irl.BatchProblem`:
the expert's transitions ``D_E``, every transition ``data``, the features). On it:

- ``expert`` and ``random``: the task's expert policy and uniformly random actions
  (references; they learn nothing);
- ``bc``: behaviour cloning (:class:`lstdmu.irl.bc.BehaviourCloning`, its defaults:
  logistic regression on the reward features, ``C`` by cross-validation on ``D_E``);
- ``abbeel-ng:<estimator>:<rule>``: the batch LSTD variant of Abbeel & Ng's projection
  loop (Klein et al. 2011) with each batch estimator of ``lstdmu.irl.ESTIMATORS`` and
  LSPI on ``data``; one loop per estimator gives every selection rule's pick at once
  (``result_.picks``), ``mixture`` is Abbeel & Ng's mixed policy (its metric is the
  exact expectation ``sum_j lambda_j metric_j``: one component per episode);
- ``abbeel-ng:<estimator>:oracle``: the candidate of best *true* metric (needs a
  simulator: the ceiling of every rule), where the task can afford to evaluate all;
- ``abbeel-ng:mc:estimate``: the Monte-Carlo variant (every ``mu`` by rollouts in the
  simulator), labelled as needing one;
- ``scirl``, ``csi``, ``mwal``, ``lpal``: the other registered algorithms
  (``lstdmu.irl.ALGORITHMS[name].from_problem(problem)``), LPAL only on finite MDPs.

Every candidate policy is evaluated once per (task, setting, seed) with the same
evaluation seed, so every method meets the same start states.
"""

from __future__ import annotations

import time
import traceback
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lstdmu.errors import DataError
from lstdmu.irl import (
    ALGORITHMS,
    DEFAULT_ESTIMATOR,
    DEFAULT_SELECT,
    ESTIMATORS,
    SELECTION_RULES,
    ApprenticeshipLearner,
    ApprenticeshipResult,
    AveragerEstimator,
    BatchProblem,
    LSPISolver,
    SelectionContext,
    UnboundedEstimateWarning,
    make_estimator,
    resolve_estimator,
)
from lstdmu.irl.bc import BehaviourCloning, ClonedPolicy
from lstdmu.policies import MixturePolicy, greedy_actions

RULES = tuple(SELECTION_RULES)
ESTIMATOR_NAMES = tuple(ESTIMATORS)
SIMULATOR_SUFFIX = " (needs a simulator)"


def abbeel_ng(estimator: str, rule: str) -> str:
    """The method id of the LSTD variant with one estimator and one rule."""
    return f"abbeel-ng:{estimator}:{rule}"


DEFAULT_METHOD = abbeel_ng(DEFAULT_ESTIMATOR, DEFAULT_SELECT)
MC_METHOD = "abbeel-ng:mc:estimate"
# the solver / reward decomposition (issue 21): the true reward re-solved by LSPI and by
# fitted Q-iteration (they know the reward: references, not methods), and the default's
# reward re-solved by FQI (lstdmu learn --final-solver fqi)
TRUE_REWARD = "reward:true"
TRUE_FQI = "reward:true:fqi"
FINAL_METHOD = DEFAULT_METHOD + "+fqi"  # kept by the learner's DEFAULT_FINAL_RULE
FINAL_ALWAYS = FINAL_METHOD + ":always"  # the re-solve handed over unguarded
FINAL_AGREEMENT = FINAL_METHOD + ":agreement"  # kept by final_rule="agreement"


def knows_reward(method: str) -> bool:
    """The true reward re-solved: a solver's ceiling, not a method a user can run."""
    return method.startswith(TRUE_REWARD)


def needs_simulator(method: str) -> bool:
    """Methods whose choices use the simulator (not available to a batch-only user)."""
    return method == MC_METHOD or method.endswith(":oracle") or method.startswith("expert")


def label(method: str) -> str:
    """A method's name in the report (the default and the simulator users marked)."""
    text = method
    if method == DEFAULT_METHOD:
        text += " (default)"
    if method == MC_METHOD or method.endswith(":oracle"):
        text += SIMULATOR_SUFFIX
    return text


# ----------------------------------------------------------------------------- policies
class FastClone:
    """A :class:`lstdmu.irl.bc.ClonedPolicy` acting by numpy alone.

    The same actions (``argmax_a log p(a | s)`` = argmax of the linear scores of the
    standardised features; binary: the sign of the one score), without scikit-learn's
    per-call overhead, which dominates 3000-step rollouts. ``q_values`` are the
    clone's (for the agreement rule they are not needed).
    """

    def __init__(self, clone: ClonedPolicy) -> None:
        model = clone.model  # a lstdmu.irl.bc.LogisticModel: arrays
        self.clone, self.features, self.n_actions = clone, clone.features, clone.n_actions
        self.mean, self.scale = model.mean, model.scale
        coef, icpt = model.coef, model.intercept
        if coef.shape[0] == 1:  # binary: scores (0, s) for the two classes
            coef = np.vstack([np.zeros_like(coef), coef])
            icpt = np.concatenate([[0.0], icpt])
        self.coef, self.intercept = coef, icpt
        self.classes = clone.classes

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        x = (self.features(observations) - self.mean) / self.scale
        scores = x @ self.coef.T + self.intercept
        return self.classes[greedy_actions(scores)]

    def q_values(self, observations: np.ndarray) -> np.ndarray:
        return self.clone.q_values(observations)


def behaviour_cloning(phi: Any, expert: Any, n_actions: int) -> FastClone:
    """BC's policy with the library's defaults (cross-validated ``C``)."""
    return FastClone(BehaviourCloning(phi, n_actions=n_actions).fit(expert).policy_)


@dataclass
class Choice:
    """A method's policy: one policy (weight 1) or a mixture of candidates."""

    policies: list[Any]
    weights: np.ndarray
    note: str = ""


def single(policy: Any) -> Choice:
    """One policy; a mixture (MWAL's output) as its components and weights."""
    if isinstance(policy, MixturePolicy):
        return Choice(list(policy.components), np.asarray(policy.weights, dtype=np.float64))
    return Choice([policy], np.ones(1))


@dataclass
class Learnt:
    """The outcome of the methods on one batch: each method's choice, failures, loops."""

    choices: dict[str, Choice] = field(default_factory=dict)
    failures: dict[str, str] = field(default_factory=dict)
    results: dict[str, ApprenticeshipResult] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    estimators: dict[str, Any] = field(default_factory=dict)  # each loop's, by name


def _quiet(fn: Callable[[], Any]) -> Any:
    with warnings.catch_warnings():
        # the LSTD bound check fires on most off-policy loops: its effect is what is measured
        warnings.simplefilter("ignore", UnboundedEstimateWarning)
        warnings.simplefilter("ignore", RuntimeWarning)
        warnings.simplefilter("ignore", UserWarning)
        return fn()


def run_loop(
    problem: BatchProblem,
    estimator: Any,
    *,
    irl_eps: float,
    irl_max_iter: int,
    solver: Any = None,
    start_observations: np.ndarray | None = None,
) -> ApprenticeshipResult:
    """One projection loop of Abbeel & Ng with ``estimator``; every rule's pick recorded in
    ``result.picks`` (errors in ``result.pick_errors``), as ``ApprenticeshipLearner`` does,
    except that the ``ope`` rule's averager solves its systems by sparse LU
    (``solver="lu"``): the same numbers, and at gamma 0.99 on 10^4 transitions ten times
    faster than the iteration ``"auto"`` picks above 5000 rows."""
    if solver is None:
        solver = LSPISolver(
            problem.data, problem.psi_sa, gamma=problem.gamma, ridge=problem.ridge,
            eps=problem.lspi_eps, max_iter=problem.lspi_max_iter,
            truncation_as_terminal=problem.truncation_as_terminal,
        )  # fmt: skip
    learner = ApprenticeshipLearner(
        estimator, solver, problem.phi, method="projection", eps=irl_eps, max_iter=irl_max_iter,
        stop="absolute", select="first", record_picks=False,
    )  # fmt: skip
    result = _quiet(lambda: learner.fit(problem.expert)).result_
    est = resolve_estimator(estimator, problem.expert)
    for name, cls in SELECTION_RULES.items():
        context = SelectionContext(problem.expert, est)
        if name == "ope" and hasattr(est, "psi_sa"):  # the rule's own averager, by LU
            context = SelectionContext(problem.expert, AveragerEstimator(
                problem.phi, gamma=problem.gamma, data=problem.data,
                n_actions=problem.psi_sa.n_actions,
                start_observations=est.start_observations, solver="lu",
                truncation_as_terminal=problem.truncation_as_terminal,
            ))  # fmt: skip
        try:
            result.picks[name] = int(_quiet(lambda c=cls, x=context: c().pick(result, x)))
        except DataError as exc:
            result.pick_errors[name] = str(exc)
    return result


def rule_choices(result: ApprenticeshipResult, estimator: str) -> dict[str, Choice]:
    """Every rule's choice of one loop (``mixture``: the weights over all candidates)."""
    out = {}
    for rule in RULES:
        if rule == "mixture":
            mix = result.mixture()
            out[abbeel_ng(estimator, rule)] = Choice(list(mix.components), mix.weights)
        elif rule in result.picks:
            out[abbeel_ng(estimator, rule)] = single(result.records[result.picks[rule]].policy)
    return out


# the averager by sparse LU (see run_loop); everything else the library's defaults
_ESTIMATOR_DEFAULTS: dict[str, dict[str, Any]] = {"averager": {"solver": "lu"}}


def learn_all(
    problem: BatchProblem,
    *,
    n_actions: int,
    irl_eps: float,
    irl_max_iter: int,
    start_observations: np.ndarray | None = None,
    algorithms: Sequence[str] = ("scirl", "csi", "mwal"),
    algorithm_options: dict[str, dict[str, Any]] | None = None,
    mc_estimator: Any = None,
    mc_data: Any = None,
    bc: Any = None,
    estimator_options: dict[str, dict[str, Any]] | None = None,
) -> Learnt:
    """Every learning method on one batch (see the module docstring).

    ``mc_estimator``: a :class:`lstdmu.irl.MonteCarloEstimator` for the MC variant (LSPI
    on ``mc_data``, default ``problem.data``). A method that raises is recorded in
    ``failures`` with its message, not dropped.
    """
    out = Learnt()
    t0 = time.perf_counter()
    try:
        if bc is None:
            bc = behaviour_cloning(problem.phi, problem.expert, n_actions)
        if isinstance(bc, DataError):
            raise bc
        out.choices["bc"] = single(bc)
    except DataError as exc:  # e.g. a single action in D_E: an error, not a constant policy
        out.failures["bc"] = str(exc)
    out.seconds["bc"] = time.perf_counter() - t0
    for name in ESTIMATOR_NAMES:
        t0 = time.perf_counter()
        try:
            est = make_estimator(
                name, phi=problem.phi, psi_sa=problem.psi_sa, gamma=problem.gamma,
                data=problem.data, ridge=problem.ridge, start_observations=start_observations,
                truncation_as_terminal=problem.truncation_as_terminal,
                **{**_ESTIMATOR_DEFAULTS.get(name, {}), **(estimator_options or {}).get(name, {})},
            )  # fmt: skip
            res = run_loop(problem, est, irl_eps=irl_eps, irl_max_iter=irl_max_iter)
        except (DataError, np.linalg.LinAlgError) as exc:
            for rule in RULES:
                out.failures[abbeel_ng(name, rule)] = f"{type(exc).__name__}: {exc}"
            continue
        out.results[name], out.estimators[name] = res, est
        out.choices.update(rule_choices(res, name))
        for rule, why in res.pick_errors.items():
            out.failures[abbeel_ng(name, rule)] = why
        out.seconds[f"abbeel-ng:{name}"] = time.perf_counter() - t0
    if mc_estimator is not None:
        t0 = time.perf_counter()
        mc_problem = problem if mc_data is None else _with_data(problem, mc_data)
        res = run_loop(mc_problem, mc_estimator, irl_eps=irl_eps, irl_max_iter=irl_max_iter)
        out.results["mc"] = res
        out.choices[MC_METHOD] = single(res.best_by_estimate.policy)
        out.seconds["abbeel-ng:mc"] = time.perf_counter() - t0
    for name in algorithms:
        t0 = time.perf_counter()
        try:
            opts = (algorithm_options or {}).get(name, {})
            algo = ALGORITHMS[name].from_problem(problem, **opts)
            policy = _quiet(lambda a=algo: a.fit(problem.expert)).policy_
            out.choices[name] = single(policy)
        except Exception as exc:  # noqa: BLE001 - every failure is reported, with its message
            out.failures[name] = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
            if not isinstance(exc, DataError | np.linalg.LinAlgError | ValueError):
                out.failures[name] += " | " + traceback.format_exc(limit=2).splitlines()[-1]
        out.seconds[name] = time.perf_counter() - t0
    return out


def _with_data(problem: BatchProblem, data: Any) -> BatchProblem:
    from dataclasses import replace

    return replace(problem, data=data)


# ----------------------------------------------------------------------------- rows
@dataclass
class Evaluator:
    """Evaluates policies on a task: ``fn(policy) -> {metric: value}`` (the same evaluation
    seed inside for every policy), or ``many(policies) -> [{metric: value}, ...]`` for a
    batch at once where the task can; results cached by policy identity."""

    fn: Callable[[Any], dict[str, float]]
    many: Callable[[list[Any]], list[dict[str, float]]] | None = None
    cache: dict[int, dict[str, float]] = field(default_factory=dict)
    keep: list[Any] = field(default_factory=list)  # ids stay valid while cached

    def prefetch(self, policies: Sequence[Any]) -> None:
        """Evaluate every policy not yet evaluated (in one batch where ``many`` is given)."""
        todo = list({id(p): p for p in policies if id(p) not in self.cache}.values())
        if not todo:
            return
        values = self.many(todo) if self.many is not None else [self.fn(p) for p in todo]
        for p, v in zip(todo, values, strict=True):
            self.cache[id(p)] = v
            self.keep.append(p)

    def __call__(self, policy: Any) -> dict[str, float]:
        self.prefetch([policy])
        return self.cache[id(policy)]

    def choice(self, choice: Choice) -> dict[str, float]:
        """A choice's metrics: for a mixture the expectation over its components."""
        vals = [self(p) if w > 0 else None for p, w in zip(choice.policies, choice.weights,
                                                            strict=True)]  # fmt: skip
        metrics = next(v for v in vals if v is not None)
        return {
            m: float(sum(w * v[m] for w, v in zip(choice.weights, vals, strict=True) if w > 0))
            for m in metrics
        }


def rows_for(
    task: str,
    setting: str,
    seed: int,
    choices: dict[str, Choice],
    evaluator: Evaluator,
    *,
    failures: dict[str, str] | None = None,
    seconds: dict[str, float] | None = None,
) -> list[dict[str, Any]]:
    """Long-form rows ``{task, setting, method, seed, metric, value}``; a failed method
    gets one row with metric ``failed`` (value NaN) and its message in ``note``;
    ``seconds`` (learning time per method or per loop ``abbeel-ng:<estimator>``, which
    every rule of that loop shares) gives rows of metric ``fit_seconds``."""
    evaluator.prefetch(
        [p for c in choices.values() for p, w in zip(c.policies, c.weights, strict=True) if w > 0]
    )
    rows = []
    for method, choice in choices.items():
        for metric, value in evaluator.choice(choice).items():
            rows.append(dict(task=task, setting=setting, method=method, seed=seed,
                             metric=metric, value=float(value), note=choice.note))  # fmt: skip
    for method in choices:
        key = method.rsplit(":", 1)[0] if method.startswith("abbeel-ng:") else method
        if seconds and key in seconds:
            rows.append(dict(task=task, setting=setting, method=method, seed=seed,
                             metric="fit_seconds", value=float(seconds[key]), note=""))  # fmt: skip
    for method, why in (failures or {}).items():
        rows.append(dict(task=task, setting=setting, method=method, seed=seed, metric="failed",
                         value=float("nan"), note=why))  # fmt: skip
    return rows


def oracle_choices(
    learnt: Learnt, evaluator: Evaluator, metrics: Sequence[str]
) -> dict[str, Choice]:
    """Per estimator, the candidate of best true ``metrics`` (the first, ties by the next;
    every candidate evaluated: this needs a simulator)."""
    out = {}
    for name, res in learnt.results.items():
        if name == "mc":
            continue
        evaluator.prefetch(res.policies)
        keys = [tuple(evaluator(p)[m] for m in metrics) for p in res.policies]
        best = max(range(len(keys)), key=lambda i: (keys[i], -i))
        out[abbeel_ng(name, "oracle")] = single(res.policies[best])
    return out
