"""Re-solving a learnt reward: the reward and a batch of (possibly new) dynamics, no expert.

A reward learnt by any algorithm of :mod:`lstdmu.irl` (as ``lstdmu learn`` writes it,
``reward.json``) is optimised again on a batch of any behaviour, in the terminal
convention it was learnt under (:func:`lstdmu.policies.rewards.transition_rewards`), by
LSPI or another batch solver of :mod:`lstdmu.irl.solvers` (``SOLVERS``): what to do when
the world changes and the expert's actions no longer fit.

With ``checkpoint_dir``, :func:`solve` works as a resumable fit does
(:mod:`lstdmu.irl.checkpoint`) in the same output folder
(:class:`~lstdmu.irl.output.OutputFolder`): the folder is held while it runs, and a
solve run again there with the same reward, data and settings goes on from what is
saved. LSPI saves each iteration's weights as it finishes (``policies/iter-NNN.json``,
greedy in ``w_{i+1}``, and its change in ``checkpoint.json``); a stopped LSPI solve
resumes from the last saved weights, and since LSPI's next iteration depends only on
them and the data, it ends bit-identical to an uninterrupted solve. FQI and the kernel
solver are one step: their policy is saved when it exists, and a stopped solve starts
over. A finished solve is given back without solving again. ``policy.json``,
``reward.json`` (the reward solved) and ``summary.json`` are written at the end.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import registry
from ..data import Transitions
from ..errors import DataError
from ..features.maps import StateAction
from ..policies.base import GreedyPolicy
from ..policies.rewards import is_state_action, transition_rewards
from ..td.lspi import LSPIResult, lspi, relative_change, stop_rule_holds

__all__ = ["SOLVERS", "SolveResult", "check_options", "reward_gamma", "solve"]

#: The solvers :func:`solve` takes: the registry's "solver" kind, a live view (as
#: :data:`lstdmu.irl.solvers.SOLVERS`; importing :mod:`lstdmu.irl` registers the library's).
SOLVERS = registry.table("solver")
_LSPI_ONLY = ("ridge", "eps", "max_iter")


@dataclass(frozen=True)
class SolveResult:
    """What :func:`solve` returns.

    Attributes
    ----------
    policy
        The solved policy (``save_policy`` writes it): greedy in LSPI's weights, or
        the FQI / kernel solver's greedy policy.
    solver : str
    n_iterations : int or None
        LSPI's iterations (FQI's regressions; None where the solver counts none).
    converged : bool or None
        LSPI's stopping rule held (None for the other solvers).
    history : list of float
        LSPI's ``||w_{k+1} - w_k||`` per iteration (empty for the others).
    replayed : bool
        Given back from ``checkpoint_dir`` without solving again.
    resumed : int
        LSPI's iterations taken from ``checkpoint_dir`` (the solve went on after them).
    """

    policy: Any
    solver: str
    n_iterations: int | None = None
    converged: bool | None = None
    history: list[float] = field(default_factory=list)
    replayed: bool = False
    resumed: int = 0


def reward_gamma(reward: Any, gamma: float | None) -> float:
    """The discount to use: ``gamma`` if given, else the one the reward records."""
    recorded = getattr(reward, "gamma", None)
    if gamma is None:
        if recorded is None:
            raise DataError(
                "gamma: expected a discount (the reward records none, as files written before "
                "the convention field), got None"
            )
        return float(recorded)
    return float(gamma)


def default_basis(reward: Any, n_actions: int) -> StateAction:
    """LSPI's basis when none is given: the reward's own features, one block per action."""
    if is_state_action(reward):
        if reward.psi_sa.n_actions != n_actions:
            raise DataError(
                f"n_actions: expected {reward.psi_sa.n_actions} (as the reward's psi_sa), got "
                f"{n_actions}"
            )
        return reward.psi_sa
    return StateAction(reward.phi, n_actions)


def solve(
    reward: Any,
    data: Transitions,
    *,
    psi_sa: StateAction | None = None,
    n_actions: int | None = None,
    gamma: float | None = None,
    ridge: float = 0.1,
    eps: float = 0.1,
    max_iter: int = 20,
    solver: str = "lspi",
    solver_options: Mapping[str, Any] | None = None,
    truncation_as_terminal: bool = False,
    checkpoint_dir: str | os.PathLike[str] | Any = None,
    fresh: bool = False,
    on_step: Callable[[Any], None] | None = None,
    summary: Mapping[str, Any] | None = None,
) -> SolveResult:
    """The policy that maximises a learnt reward, from a batch of transitions.

    Parameters
    ----------
    reward : LinearReward, LinearStateActionReward, or a path to a reward file
        ``R(s)`` or ``R(s, a)``; its ``terminal`` convention decides what a terminal
        state is worth (:mod:`lstdmu.policies.rewards`).
    data : Transitions
        Any behaviour in the dynamics to solve in (its recorded rewards are ignored).
    psi_sa : StateAction, optional
        LSPI's basis (the others' actions); default the reward's features, one block
        per action.
    n_actions : int, optional
        Default: ``psi_sa``'s, else the data's largest action + 1.
    gamma : float, optional
        Default the discount the reward was learnt with (recorded in its file).
    ridge, eps, max_iter, truncation_as_terminal
        As in :func:`lstdmu.lspi` (``ridge``, ``eps``, ``max_iter``: LSPI's only).
    solver : "lspi", "fqi", "kernel" or a user's (``SOLVERS``)
    solver_options : mapping, optional
        The FQI or kernel solver's options (:func:`lstdmu.irl.make_solver`), or LSPI's
        ``stop``; JSON values (a seed, not a Generator) with ``checkpoint_dir``.
    checkpoint_dir : path or OutputFolder, optional
        The output folder (module docstring): the solve is saved there, and one run
        again with the same reward, data and settings is given back from it.
    fresh : bool
        Discard ``checkpoint_dir``'s checkpoint and solve again.
    on_step : callable, optional
        Called with a :class:`~lstdmu.irl.checkpoint.FitStep` after each LSPI iteration
        (``total`` ``max_iter``, ``change`` its ``||w_i - w_{i-1}||``), or once when the
        FQI or kernel solve is done; ``replayed`` for a step from the checkpoint. An
        exception it raises stops the solve (the iterations done stay saved).
    summary : mapping, optional
        Extra fields of ``summary.json`` (with ``checkpoint_dir``).

    Returns
    -------
    SolveResult
    """
    if isinstance(reward, (str, os.PathLike)):
        from ..policies.serialize import load_reward

        reward = load_reward(reward)
    options = check_options(solver, solver_options)  # the name too
    if not isinstance(data, Transitions):
        raise DataError(f"data: expected Transitions, got {type(data).__name__}")
    if not (callable(reward) and (is_state_action(reward) or hasattr(reward, "phi"))):
        raise DataError(
            "reward: expected a LinearReward, a LinearStateActionReward or a reward file, got "
            f"{type(reward).__name__}"
        )
    if getattr(reward, "theta", None) is None:  # the checkpoint knows a reward by theta
        raise DataError(
            f"reward: expected a linear reward (with theta), got {type(reward).__name__}: "
            "a kernel reward (CSI's regressor='svr') is solved by lstdmu learn, not solve"
        )
    g = reward_gamma(reward, gamma)
    if n_actions is None:
        n_actions = psi_sa.n_actions if psi_sa is not None else int(data.actions.max()) + 1
    basis = default_basis(reward, int(n_actions)) if psi_sa is None else psi_sa
    settings = {
        "solver": solver,
        "solver_options": options,
        "gamma": g,
        "truncation_as_terminal": truncation_as_terminal,
    }
    if solver == "lspi":
        settings.update(ridge=ridge, lspi_eps=eps, lspi_max_iter=max_iter)

    def run(on_iteration=None, start=None) -> SolveResult:
        return _solve(reward, data, basis, g, settings, ridge, eps, max_iter,
                      on_iteration=on_iteration, start=start)  # fmt: skip

    if checkpoint_dir is None:
        from .checkpoint import FitStep

        if solver == "lspi":

            def reported(i: int, w: np.ndarray, change: float) -> None:
                if on_step is not None:
                    on_step(FitStep(i - 1, max_iter, False, change=change))

            return run(reported)
        result = run()
        if on_step is not None:
            on_step(FitStep(0, 1, False))
        return result
    _check_json(options)
    return _resumable(reward, data, basis, settings, run, checkpoint_dir, fresh, on_step, summary)


def check_options(solver: str, options: Mapping[str, Any] | None) -> dict[str, Any]:
    """``solver_options`` of :func:`solve` as a dict; a :class:`DataError` naming the
    solver's options for an unknown one (LSPI's ridge, eps and max_iter are solve's own)."""
    from .solvers import check_solver_options, solver_options

    options = dict(options or {})
    if solver == "lspi":
        taken = [k for k in options if k in _LSPI_ONLY]
        if taken:
            raise DataError(
                f"solver_options {taken[0]!r}: expected LSPI's {taken[0]} as solve's own "
                f"argument ({', '.join(_LSPI_ONLY)}), got it in solver_options"
            )
        allowed = [k for k in solver_options("lspi") or () if k not in _LSPI_ONLY]
        unknown = [k for k in options if k not in allowed]
        if unknown:
            raise DataError(f"solver 'lspi': expected options among {allowed}, got {unknown[0]!r}")
    check_solver_options(solver, options)
    return options


def _check_json(options: Mapping[str, Any]) -> None:
    for key, value in options.items():
        try:
            json.dumps(value, allow_nan=False)
        except (TypeError, ValueError):
            raise DataError(
                f"solver_options {key!r}: expected a JSON value to name a checkpointed solve "
                f"(a seed, not a Generator), got {type(value).__name__}"
            ) from None


def _solve(
    reward, data, basis, g, settings, ridge, eps, max_iter, *, on_iteration=None, start=None
) -> SolveResult:
    r = transition_rewards(
        reward,
        data.observations,
        data.actions,
        data.next_observations,
        data.terminations,
        gamma=g,
    )
    if not np.all(np.isfinite(r)):
        raise DataError("reward: expected finite rewards on the data, got NaN or infinity")
    name, options = settings["solver"], settings["solver_options"]
    tat = settings["truncation_as_terminal"]
    if name == "lspi":
        res = lspi(data.replace(rewards=r), None, basis, gamma=g, ridge=ridge, eps=eps,
                   max_iter=max_iter, truncation_as_terminal=tat, on_iteration=on_iteration,
                   start=start, **options)  # fmt: skip
        return SolveResult(res.policy, name, res.n_iterations, res.converged, list(res.history))
    from .solvers import make_solver

    batch = make_solver(name, data, psi_sa=basis, gamma=g, truncation_as_terminal=tat, **options)
    # a user's solver without solve_rewards (one reward per transition) gets the reward
    policy = batch.solve_rewards(r) if hasattr(batch, "solve_rewards") else batch.solve(reward)
    n = getattr(batch, "n_iterations_", None)
    history = [float(h) for h in getattr(batch, "history_", None) or []]  # FQI's
    return SolveResult(policy, name, n if isinstance(n, int) else None, None, history)


def _reward_identity(reward: Any) -> dict[str, Any]:
    """What names a reward in a solve's digest: its type, weights, convention, features."""
    from .checkpoint import _flat_description

    features = reward.psi_sa if is_state_action(reward) else reward.phi
    return {
        "type": type(reward).__name__,
        "theta": np.asarray(reward.theta, dtype=np.float64).tolist(),
        "terminal": getattr(reward, "terminal", None),
        "gamma": getattr(reward, "gamma", None),
        "features": _flat_description(features),
    }


def _resumable(reward, data, basis, settings, run, out, fresh, on_step, summary) -> SolveResult:
    from .checkpoint import Checkpoint, CheckpointError, FitStep, settings_digest
    from .output import CHECKPOINT, OutputFolder

    folder = out if isinstance(out, OutputFolder) else OutputFolder(out)
    identity = {"command": "solve", **settings, "reward": _reward_identity(reward)}
    theta = np.asarray(reward.theta, dtype=np.float64).reshape(-1)
    with folder.held("solve", {k: v for k, v in settings.items() if k != "solver_options"}):
        checkpoint = Checkpoint(
            folder.path, settings_digest(None, data, basis, identity), theta.size
        )
        if fresh:
            checkpoint.discard()
        saved = checkpoint.load()
        if saved is None:
            raise CheckpointError(
                f"{folder.path}: holds a run of another reward, data or settings ({CHECKPOINT}); "
                "use another folder, or --fresh (fresh=True) to start over there"
            )
        if settings["solver"] == "lspi" and (not saved or "change" in saved[0]):
            result = _lspi_iterations(saved, checkpoint, theta, basis, settings, run, on_step)
            folder.write_solve(result, reward, {**dict(summary or {}), **settings})
            return result
        rec = saved[0] if saved else None  # one step (an LSPI solve of an earlier version)
        if rec is not None and np.array_equal(rec.get("theta"), theta):
            result = SolveResult(rec["policy"], settings["solver"], rec.get("n_iterations"),
                                 rec.get("converged"), list(rec.get("history") or []),
                                 replayed=True)  # fmt: skip
        else:
            checkpoint.truncate(0)
            result = run()
            checkpoint.add(
                result.policy,
                theta,
                n_iterations=result.n_iterations,
                converged=result.converged,
                history=result.history,
            )
        if on_step is not None:
            on_step(FitStep(0, 1, result.replayed))
        folder.write_solve(result, reward, {**dict(summary or {}), **settings})
    return result


def _lspi_iterations(saved, checkpoint, theta, basis, settings, run, on_step) -> SolveResult:
    """An LSPI solve saved iteration by iteration: the saved ones replayed, the solve
    finished from the last saved weights (or given back if it was finished)."""
    from .checkpoint import CheckpointError, FitStep

    eps, max_iter = settings["lspi_eps"], int(settings["lspi_max_iter"])
    stop = settings["solver_options"].get("stop", "relative")
    history, relative, weights = [], [], None
    for i, rec in enumerate(saved):
        weights = getattr(rec["policy"], "weights", None)
        change = rec.get("change")
        if (
            not np.array_equal(rec.get("theta"), theta)
            or weights is None
            or weights.shape != (basis.n_features,)
            or not isinstance(change, float)
        ):
            raise CheckpointError(
                f"{checkpoint.out}: iteration {i}: expected LSPI's weights ({basis.n_features}) "
                "and change for this reward; use --fresh (fresh=True) to start over"
            )
        history.append(change)
        relative.append(relative_change(change, float(np.linalg.norm(weights))))
    k = len(saved)
    for i in range(min(k, max_iter)):
        if on_step is not None:
            on_step(FitStep(i, max_iter, True, change=history[i]))
    done = k > 0 and stop_rule_holds(stop, eps, history[-1], relative[-1])
    if done or k >= max_iter:
        return SolveResult(saved[-1]["policy"], "lspi", k, done, history, replayed=True)
    checkpoint.truncate(k)

    def save(i: int, w: np.ndarray, change: float) -> None:
        checkpoint.add(GreedyPolicy(w, basis), theta, change=change)
        if on_step is not None:
            on_step(FitStep(i - 1, max_iter, False, change=change))

    start = None
    if k:  # condition numbers are not saved: those of the saved iterations are NaN
        start = LSPIResult(saved[-1]["policy"], weights, history, False, [np.nan] * k, relative)
    result = run(save, start)
    return SolveResult(result.policy, "lspi", result.n_iterations, result.converged,
                       result.history, resumed=k)  # fmt: skip
