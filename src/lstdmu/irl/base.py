"""The contracts of the IRL package's three axes: estimators, solvers and algorithms.

Every feature-expectation algorithm of :mod:`lstdmu.irl` is built from two pluggable
parts, and a new variant of any axis is one new file that satisfies one of these.

- :class:`FeatureExpectationEstimator` gives ``mu(s0)``, an array of shape ``(p,)``
  (``p`` = the number of reward features), of the expert and of any policy.
- :class:`MDPSolver` gives a (near-)optimal policy for a linear state reward
  ``R(s) = theta . phi(s)``.
- :class:`Algorithm` learns a reward (and a policy) from expert transitions.

Implementations do no work in their constructors (they store parameters; data are
prepared on first use and cached), and ``expert()`` and ``policy()`` may be called
in any order.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .._params import short_repr
from ..data import Transitions
from ..features.maps import FeatureMap, StateAction
from ..policies.rewards import LinearReward

__all__ = [
    "Algorithm",
    "BatchProblem",
    "FeatureExpectationEstimator",
    "MDPSolver",
    "algorithm_options",
    "check_algorithm_options",
    "learner_from_problem",
    "solves_mdp",
]


@runtime_checkable
class FeatureExpectationEstimator(Protocol):
    """Feature expectations at the start states, each an ndarray of shape ``(p,)``.

    ``expert(expert_data, expert_policy=None)``: ``mu_E(s0)`` from the expert's
    transitions (``Transitions``), or from the expert policy where the estimator
    simulates or solves a model. ``policy(policy)``: ``mu^pi(s0)`` of any policy.

    Optional: ``policies(list) -> ndarray of shape (k, p)`` (many at once) and
    ``for_expert(expert_data) -> estimator`` (a copy whose defaults, such as the start
    states, are taken from the expert's data; the learners call it before use).
    """

    def expert(self, expert_data: Transitions | None, expert_policy: Any = None) -> np.ndarray:
        """``mu_E(s0)``, shape ``(p,)``."""
        ...

    def policy(self, policy: Any) -> np.ndarray:
        """``mu^pi(s0)``, shape ``(p,)``."""
        ...


@runtime_checkable
class MDPSolver(Protocol):
    """``solve(reward)``: a policy (``obs -> (n,) int``) near-optimal for ``reward``."""

    def solve(self, reward: LinearReward) -> Any:
        """A policy for the state reward ``R(s) = reward.theta . phi(s)``."""
        ...


@dataclass(frozen=True, kw_only=True, eq=False)
class BatchProblem:
    """A batch apprenticeship-learning problem, as a user with only data has it.

    Attributes
    ----------
    expert : Transitions
        The expert's transitions ``D_E``.
    data : Transitions
        Every transition available for solving MDPs and evaluating policies
        (``D_E`` and any other behaviour's).
    phi : FeatureMap
        Reward features (``R = theta . phi``), ``p`` of them.
    psi_sa : StateAction
        State-action features for LSTD-Q / LSPI and state-action LSTD-mu.
    gamma, ridge : float
        Discount and the ridge of every LSTD system.
    lspi_eps, lspi_max_iter, lspi_stop
        LSPI's stopping rule (``lspi_stop``: ``"relative"``, scale-free, or
        ``"absolute"``, SPEC 2; see :func:`lstdmu.lspi`).
    truncation_as_terminal : bool
        Treat time-limit truncation as termination (the authors' code).
    solver : str
        The MDP solver of the algorithms built from this problem (a key of
        ``lstdmu.irl.SOLVERS``: ``"lspi"``, ``"fqi"``, ``"kernel"`` or a user's own, built
        by its ``from_batch``), see :meth:`mdp_solver`.
    solver_options : mapping, optional
        Its options (:func:`lstdmu.irl.make_solver`); LSPI's default to ``ridge``,
        ``lspi_eps`` and ``lspi_max_iter``.
    """

    __repr__ = short_repr

    expert: Transitions
    data: Transitions
    phi: FeatureMap
    psi_sa: StateAction
    gamma: float
    ridge: float = 0.1
    lspi_eps: float = 0.01
    lspi_max_iter: int = 20
    lspi_stop: str = "relative"
    truncation_as_terminal: bool = False
    solver: str = "lspi"
    solver_options: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        from .solvers import check_solver_options

        check_solver_options(self.solver, self.solver_options or {})

    def mdp_solver(self, data: Any = None) -> Any:
        """The problem's MDP solver (``solver``, ``solver_options``) on ``data`` (default
        ``self.data``): :meth:`lspi_solver` for ``"lspi"`` (a prepared copy is shared);
        the others need the transitions themselves, so a prepared copy stands for
        ``self.data``."""
        from ..td.statistics import PreparedData
        from .solvers import make_solver

        options = dict(self.solver_options or {})
        if self.solver == "lspi":
            if not options:
                return self.lspi_solver(data)
            options = {"ridge": self.ridge, "eps": self.lspi_eps,
                       "max_iter": self.lspi_max_iter, **options}  # fmt: skip
        elif data is None or isinstance(data, PreparedData):
            data = self.data
        return make_solver(
            self.solver,
            self.data if data is None else data,
            psi_sa=self.psi_sa,
            gamma=self.gamma,
            truncation_as_terminal=self.truncation_as_terminal,
            **options,
        )

    def prepared(self) -> Any:
        """``data`` prepared for the state-action systems (:func:`lstdmu.td.statistics.prepare`);
        prepare it once and pass it to both :meth:`lspi_solver` and :meth:`lstd_estimator`."""
        from ..td.statistics import prepare

        return prepare(self.data, self.psi_sa, truncation_as_terminal=self.truncation_as_terminal)

    def lspi_solver(self, data: Any = None) -> Any:
        """An :class:`~lstdmu.irl.LSPISolver` with this problem's settings on ``data``
        (default ``self.data``; a prepared copy from :meth:`prepared` is shared)."""
        from .solvers import LSPISolver

        return LSPISolver(
            self.data if data is None else data,
            self.psi_sa,
            gamma=self.gamma,
            ridge=self.ridge,
            eps=self.lspi_eps,
            max_iter=self.lspi_max_iter,
            truncation_as_terminal=self.truncation_as_terminal,
            stop=self.lspi_stop,
        )

    def lstd_estimator(self, data: Any = None) -> Any:
        """An :class:`~lstdmu.irl.LSTDEstimator` (``psi = phi``) on ``data`` (default
        ``self.data``), with this problem's settings."""
        from .estimators import LSTDEstimator

        return LSTDEstimator(
            self.phi,
            self.phi,
            self.psi_sa,
            gamma=self.gamma,
            data=self.data if data is None else data,
            ridge=self.ridge,
            truncation_as_terminal=self.truncation_as_terminal,
        )


@runtime_checkable
class Algorithm(Protocol):
    """An IRL algorithm: ``fit(expert_data, *, expert_policy=None)`` returns ``self``
    with ``reward_`` (a :class:`lstdmu.LinearReward`) and ``policy_`` set.

    Registered algorithms (``lstdmu.irl.ALGORITHMS``) also build themselves from a
    :class:`BatchProblem`: ``from_problem(problem, **options)`` (``options`` are the
    algorithm's own keyword parameters), which is how ``lstdmu learn --algorithm``
    and the benchmarks construct them. One that solves no MDP (behaviour cloning) says
    so with a class attribute ``solves_mdp = False``: the problem's discount, ridge and
    solver are then no options of it (:func:`solves_mdp`).
    """

    def fit(self, expert_data: Transitions | None, *, expert_policy: Any = None) -> Algorithm:
        """Learn from the expert's transitions; returns ``self``."""
        ...


# ------------------------------------------------------------------ options by name
_SCALAR_TYPES = frozenset({"bool", "int", "float", "str", "None"})


def _scalar_annotation(annotation: Any) -> bool:
    """An annotation of JSON scalars only (``int``, ``str | None``, ...)."""
    text = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", "")
    parts = [p.strip() for p in str(text).split("|")]
    return bool(parts) and all(p in _SCALAR_TYPES for p in parts)


def _given_by_from_problem(cls: type) -> set[str]:
    """The keywords ``cls.from_problem`` passes to ``cls(...)`` itself (from its source),
    which its ``**options`` therefore may not repeat."""
    import ast
    import inspect
    import textwrap

    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls.from_problem)))
    except (OSError, TypeError, SyntaxError):
        return set()
    given: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "cls":
            given.update(k.arg for k in node.keywords if k.arg is not None)
    return given


def _option_parameters(cls: type) -> dict[str, Any]:
    """The parameters behind :func:`algorithm_options`, by name."""
    import inspect

    def keywords(fn: Any, skip: set[str]) -> dict[str, inspect.Parameter]:
        params = list(inspect.signature(fn).parameters.values())
        return {
            p.name: p for p in params[1:]  # self / cls, or the problem
            if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)
            and p.default is not p.empty and p.name not in skip
        }  # fmt: skip

    from_problem = getattr(cls, "from_problem", None)
    if from_problem is not None:
        own = inspect.signature(from_problem).parameters.values()
        if not any(p.kind is p.VAR_KEYWORD for p in own):
            return keywords(from_problem, {"verbose"})
        skip = {"verbose", *_given_by_from_problem(cls)}
    else:
        skip = {"verbose", "n_actions"}
    found = keywords(cls.__init__, skip)
    return {name: p for name, p in found.items() if _plain(p)}


def _plain(param: Any) -> bool:
    """An option the command line can give: of plain type, or with a plain default (an
    ``int | grid`` such as behaviour cloning's ``Cs`` takes an int there)."""
    default = param.default
    plain_default = default is not None and isinstance(default, bool | int | float | str)
    return _scalar_annotation(param.annotation) or plain_default


def algorithm_options(cls: type) -> dict[str, Any]:
    """The options ``cls.from_problem(problem, **options)`` takes, name -> default: its
    own keyword parameters, or (when it passes ``**options`` on to the constructor) the
    constructor's keyword parameters of plain types (``bool``, ``int``, ``float``,
    ``str``, None) that ``from_problem`` does not set itself. ``verbose`` is left out
    (progress is the caller's); so is a parameter of another type unless its default is
    plain (behaviour cloning's ``Cs``, an int or a grid, is an option; its default's
    type is what the command line may give). A learner without ``from_problem``: its
    constructor's, after the features and ``n_actions``."""
    return {name: p.default for name, p in _option_parameters(cls).items()}


def _accepted(param: Any) -> tuple[str, ...] | None:
    """The JSON scalar types an option takes (its annotation's, else its default's);
    None: any value (the learner checks it)."""
    text = param.annotation if isinstance(param.annotation, str) else None
    if text is None:
        text = getattr(param.annotation, "__name__", "")
    parts = tuple(p.strip() for p in str(text).split("|"))
    if not all(p in _SCALAR_TYPES for p in parts):
        default = param.default
        if default is None:
            return None
        parts = (type(default).__name__,)
        if parts[0] not in _SCALAR_TYPES:
            return None
    return parts


def _type_name(value: Any) -> str:
    return "None" if value is None else type(value).__name__


def check_algorithm_options(name: str, cls: type, options: Mapping[str, Any]) -> None:
    """A :class:`~lstdmu.errors.DataError` naming the first unknown option and listing
    the algorithm's (:func:`algorithm_options`), or the first of a type the option does
    not take (a whole number passes for a ``float``, not ``True`` for an ``int``):
    checked before any work."""
    from ..errors import DataError

    params = _option_parameters(cls)
    unknown = [key for key in options if key not in params]
    if unknown:
        raise DataError(
            f"option {unknown[0]!r}: expected one of {name}'s options {sorted(params)}, got "
            f"{unknown[0]!r}"
        )
    for key, value in options.items():
        accepted = _accepted(params[key])
        if accepted is None:
            continue
        given = _type_name(value)
        if given in accepted or (given == "int" and "float" in accepted):
            continue
        raise DataError(
            f"option {key!r} of {name}: expected {' or '.join(accepted)}, got {value!r} ({given})"
        )


def solves_mdp(cls: type) -> bool:
    """Whether the algorithm solves MDPs (its class attribute ``solves_mdp``, True unless
    it says otherwise): one that does not takes no discount, ridge or solver."""
    return bool(getattr(cls, "solves_mdp", True))


def learner_from_problem(cls: type, problem: BatchProblem, **options: Any) -> Any:
    """``cls.from_problem(problem, **options)``; a learner without it is built on the
    problem's reward features and actions (``cls(phi, n_actions=..., **options)``)."""
    from_problem = getattr(cls, "from_problem", None)
    if from_problem is not None:
        return from_problem(problem, **options)
    return cls(problem.phi, n_actions=problem.psi_sa.n_actions, **options)
