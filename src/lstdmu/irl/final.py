"""The final re-solve: the loop's chosen reward solved once more by a stronger solver.

The projection loop solves one MDP per iteration, so it runs with a fast solver (LSPI);
the reward its rule picks can then be solved again by ``final_solver`` and that policy
handed over (``ApprenticeshipLearner.policy_``; the loop's own pick stays in
``loop_policy_``) when :func:`keep_final` says so: by default (``final_rule=
"estimate"``, :data:`DEFAULT_FINAL_RULE`) only if its feature expectation, by the loop's
own estimator, is at least as near the expert's as the loop's pick (no simulator). The
policy handed over always comes from solving the learnt reward, never from the expert's
actions. ``lstdmu learn --option final_solver=NAME`` chooses the solver; ``"auto"`` is
:func:`default_final_solver`: fitted Q-iteration for vector states, none for tabular
features (where LSPI on the indicator features is already the empirical model's
solution).

Measured (``benchmarks/QUALITY21.md``: the quality benchmark, CartPole-v1 and Acrobot-v1,
1 / 5 / 10 expert episodes, 3 seeds): the default's reward re-solved by FQI and kept by
``"estimate"`` is never below the loop's pick in the mean (CartPole: the loop's pick kept
on every batch; Acrobot: -129 / -98 / -90 against -237 / -110 / -110), where
``"agreement"`` refused better re-solves and kept a worse one. No re-solve stays the
default (:data:`DEFAULT_FINAL_SOLVER`): on CartPole it changes nothing, and one FQI solve
on 49,000 CartPole transitions takes about 60 s of CPU, half of ``learn``'s budget.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ..errors import DataError
from ..features import FeatureMap, Tabular

__all__ = [
    "DEFAULT_FINAL_RULE",
    "DEFAULT_FINAL_SOLVER",
    "FINAL_RULES",
    "FINAL_SOLVERS",
    "default_final_solver",
    "keep_final",
    "make_final_solver",
    "resolve_final_solver",
]

FINAL_SOLVERS = ("auto", "none", "lspi", "fqi", "kernel")
FINAL_RULES = ("agreement", "estimate", "always")
DEFAULT_FINAL_SOLVER = "none"  # lstdmu learn --option final_solver (measured: the module docstring)
DEFAULT_FINAL_RULE = "estimate"


def default_final_solver(phi: FeatureMap) -> str | None:
    """``"fqi"`` for vector states, None (no re-solve) for :class:`Tabular` features."""
    return None if isinstance(phi, Tabular) else "fqi"


def resolve_final_solver(name: str | None, phi: FeatureMap) -> str | None:
    """The solver's name for ``name`` (``"auto"``: :func:`default_final_solver`;
    ``"none"`` or None: no re-solve)."""
    if name is not None and name not in FINAL_SOLVERS:
        raise DataError(f"final_solver: expected one of {list(FINAL_SOLVERS)}, got {name!r}")
    if name == "auto":
        return default_final_solver(phi)
    return None if name in (None, "none") else name


def make_final_solver(
    problem: Any, name: str | None, options: Mapping[str, Any] | None = None
) -> Any:
    """The final solver ``name`` on ``problem.data`` (a :class:`~lstdmu.irl.BatchProblem`),
    with ``options`` (:func:`lstdmu.irl.make_solver`'s); None for no re-solve. LSPI
    takes the problem's ridge and stopping rule unless ``options`` say otherwise."""
    from .solvers import make_solver

    solver = resolve_final_solver(name, problem.phi)
    if solver is None:
        if options:
            raise DataError(f"final_solver_options: expected none without a final solver, "
                            f"got {sorted(options)}")  # fmt: skip
        return None
    opts = dict(options or {})
    if solver == "lspi":
        opts = {"ridge": problem.ridge, "eps": problem.lspi_eps,
                "max_iter": problem.lspi_max_iter, **opts}  # fmt: skip
    return make_solver(
        solver, problem.data, psi_sa=problem.psi_sa, gamma=problem.gamma,
        truncation_as_terminal=problem.truncation_as_terminal, **opts,
    )  # fmt: skip


def keep_final(
    loop_policy: Any,
    final_policy: Any,
    expert_data: Any,
    rule: str = DEFAULT_FINAL_RULE,
    *,
    estimator: Any = None,
    mu_expert: Any = None,
) -> dict[str, Any]:
    """Which policy to hand over: ``{"kept": "final" or "loop", "rule", and each
    policy's score}``; ties go to the final one.

    - ``"always"``: the final one;
    - ``"agreement"``: the one that takes the expert's action more often on
      ``expert_data`` (the final one without expert transitions);
    - ``"estimate"``: the one whose feature expectation, by the loop's ``estimator``,
      is nearer ``mu_expert`` (the projection loop's own criterion: ``error_loop``,
      ``error_final``).
    """
    import numpy as np

    from .selection import action_agreement

    if rule not in FINAL_RULES:
        raise DataError(f"final_rule: expected one of {list(FINAL_RULES)}, got {rule!r}")
    if rule == "estimate":
        if estimator is None or mu_expert is None:
            raise DataError("final_rule 'estimate': expected the loop's estimator and mu_E")
        mu_e = np.asarray(mu_expert, dtype=np.float64)
        loop = float(np.linalg.norm(mu_e - estimator.policy(loop_policy)))
        final = float(np.linalg.norm(mu_e - estimator.policy(final_policy)))
        return {"kept": "final" if final <= loop else "loop", "rule": rule,
                "error_loop": loop, "error_final": final}  # fmt: skip
    if rule == "always" or expert_data is None or len(expert_data) == 0:
        return {"kept": "final", "rule": rule}
    loop = float(action_agreement(loop_policy, expert_data)[0])
    final = float(action_agreement(final_policy, expert_data)[0])
    return {"kept": "final" if final >= loop else "loop", "rule": rule,
            "agreement_loop": loop, "agreement_final": final}  # fmt: skip
