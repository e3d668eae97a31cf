"""The output folder of a fit or a solve: one module owns its layout.

A folder holds (each policy and reward file with its ``.npz`` arrays,
:mod:`lstdmu.policies.serialize`):

- ``policy.json``: the learnt (or solved) policy; ``reward.json``: its reward (the one
  solved, for a solve; none for a learner that learns no reward, such as behaviour
  cloning);
- ``mixture.json``: Abbeel & Ng's mixed policy (apprenticeship learning only);
- ``summary.json``: the settings used and what the run found;
- ``checkpoint.json`` and ``policies/iter-NNN.json``: every finished step
  (:mod:`lstdmu.irl.checkpoint`), from which a stopped run resumes.

:class:`OutputFolder` checks the paths before any work, holds the folder for the whole
run (:func:`lstdmu._lock.folder_lock`: a second process on it is refused), writes every
file atomically, and removes the folders it made when a run is refused before it wrote
anything.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError

__all__ = ["CHECKPOINT", "POLICIES", "SUMMARY", "OutputFolder", "learner_options"]

CHECKPOINT = "checkpoint.json"
SUMMARY = "summary.json"
POLICIES = "policies"
_REWARD_ARRAYS = re.compile(r"reward\.[0-9a-f]{16}\.npz")


def write_json(path: Path, obj: Any) -> None:
    """``obj`` as indented JSON at ``path``, atomically (a reader never sees half a file)."""
    from .._atomic import atomic_open

    with atomic_open(path) as fh:
        json.dump(obj, fh, indent=2)
        fh.write("\n")


def plain_list(x: Any) -> Any:
    """An array as a JSON list (None stays None)."""
    return None if x is None else np.asarray(x).tolist()


def estimator_name(estimator: Any) -> str:
    """The name of ``estimator`` in ``lstdmu.irl.ESTIMATORS`` (else its class name)."""
    from .estimators import ESTIMATORS

    return next(
        (name for name, cls in ESTIMATORS.items() if type(estimator) is cls),
        type(estimator).__name__,
    )


def learner_options(obj: Any, depth: int = 1) -> dict[str, Any]:
    """The resolved settings of a learner (and of its estimator and solver): its plain
    attributes, and the class of every other one (as ``summary.json`` records them)."""
    options: dict[str, Any] = {}
    for name, value in vars(obj).items():
        if name.startswith("_") or name.endswith("_"):
            continue  # private, or fitted
        if value is None or isinstance(value, bool | int | str):
            options[name] = value
        elif isinstance(value, float):
            options[name] = value if math.isfinite(value) else str(value)
        elif isinstance(value, tuple | list) and all(
            isinstance(v, bool | int | float | str) for v in value
        ):
            options[name] = list(value)
        elif depth > 0 and name in ("estimator", "solver"):
            options[name] = {"class": type(value).__name__, **learner_options(value, depth - 1)}
        else:
            options[name] = type(value).__name__
    return options


def fitted_scalars(learner: Any) -> dict[str, Any]:
    """A fitted learner's scalar results (``C_`` of behaviour cloning, ``value_`` of
    LPAL, ...), by their names without the trailing underscore."""
    out = {}
    for name, value in vars(learner).items():
        if not name.endswith("_") or name.startswith("_"):
            continue
        if isinstance(value, np.generic):
            value = value.item()
        if isinstance(value, bool | int) or (isinstance(value, float) and math.isfinite(value)):
            out[name[:-1]] = value
    return out


class OutputFolder:
    """The output folder of one run (module docstring): checked, held, written."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"OutputFolder({str(self.path)!r})"

    @property
    def policies(self) -> Path:
        return self.path / POLICIES

    def check(self) -> None:
        """A :class:`DataError` unless the folder is (or can be made) a writable folder
        whose ``policies/`` is a folder if it exists: checked before any work."""
        path = self.path
        if path.exists() and not path.is_dir():
            raise DataError(f"{path}: expected a folder, got the file {path}")
        probe = path
        while not probe.exists():  # the nearest existing ancestor decides
            probe = probe.parent
        if not probe.is_dir():
            raise DataError(f"{path}: expected a folder, got the file {probe}")
        if not os.access(probe, os.W_OK | os.X_OK):
            raise DataError(f"{path}: expected a writable folder, got {probe} (not writable)")
        if self.policies.exists() and not self.policies.is_dir():
            raise DataError(f"{path}: expected {self.policies} to be a folder, got a file")

    @contextlib.contextmanager
    def held(
        self,
        command: str,
        settings: Mapping[str, Any] | None = None,
        *,
        notify: Callable[[str], None] | None = None,
    ) -> Iterator[OutputFolder]:
        """Check the folder, then hold it while the block runs (``.lstdmu.lock``, naming
        ``command`` and ``settings``). Folders made for it are removed again if the block
        fails before writing anything into them."""
        from .._lock import folder_lock

        self.check()
        made = [p for p in (self.path, *self.path.parents) if not p.exists()]  # innermost first
        try:
            with folder_lock(self.path, {"command": command, **(settings or {})}, notify=notify):
                yield self
        except BaseException:
            for folder in made:  # rmdir: only those still empty
                with contextlib.suppress(OSError):
                    folder.rmdir()
            raise

    # ---------------------------------------------------------------- files
    def write_json(self, name: str, obj: Any) -> Path:
        path = self.path / name
        write_json(path, obj)
        return path

    def save_policy(self, policy: Any, name: str) -> Path:
        """``name.json`` (and its arrays) in the folder, e.g. ``"policy"``,
        ``"policies/iter-003"``."""
        from ..policies.serialize import save_policy

        return save_policy(policy, self.path / name)

    def save_reward(self, reward: Any) -> Path:
        from ..policies.serialize import save_reward

        return save_reward(reward, self.path / "reward")

    def remove_reward(self) -> None:
        """An earlier run's reward goes: it would pass for this policy's."""
        for stale in [self.path / "reward.json", *self.path.glob("reward.*.npz")]:
            if stale.name == "reward.json" or _REWARD_ARRAYS.fullmatch(stale.name):
                stale.unlink(missing_ok=True)

    def write_fit(self, learner: Any, summary: Mapping[str, Any] | None = None) -> list[str]:
        """A fitted learner's files: ``policy.json``, ``reward.json`` (or none, an earlier
        one removed), ``mixture.json`` and the iterations (apprenticeship learning), and
        ``summary.json`` (``summary`` and what the fit found). Returns the names written."""
        from .abbeel_ng import ApprenticeshipResult

        out = dict(summary or {})
        self.save_policy(learner.policy_, "policy")
        written = ["policy.json"]
        reward = getattr(learner, "reward_", None)
        if reward is not None:
            self.save_reward(reward)
            written.append("reward.json")
        else:
            self.remove_reward()
            out["reward"] = None
            out["note"] = (
                f"{out.get('algorithm', type(learner).__name__)} learns a policy only: there "
                "is no reward (no reward.json)"
            )
        result = getattr(learner, "result_", None)
        if isinstance(result, ApprenticeshipResult):
            rule = result.selected or "estimate"
            mixture = result.mixture()
            self.save_policy(mixture, "mixture")
            written.append("mixture.json")
            out.update(
                {
                    "converged": result.converged,
                    "final_t": result.final_t,
                    "mu_expert": result.mu_expert.tolist(),
                    "chosen_iteration": result.picks.get(rule, result.best_by_estimate.iteration),
                    "chosen_by": rule,
                    "picks": result.picks,
                    "pick_errors": result.pick_errors,
                    "mixture_weights": mixture.weights.tolist(),
                    "iterations": [
                        {
                            "iteration": r.iteration,
                            "policy_file": f"{POLICIES}/iter-{r.iteration:03d}.json",
                            "t": None if np.isnan(r.t) else r.t,
                            "estimated_error": r.estimated_error,
                            "theta": plain_list(r.theta),
                        }
                        for r in result.records
                    ],
                }
            )
        final = getattr(learner, "final_", None)
        if final is not None:  # the final re-solve's decision (lstdmu.irl.final.keep_final)
            out["final"] = {k: v if isinstance(v, str) else float(v) for k, v in final.items()}
        self.write_json(SUMMARY, out)
        written.append(SUMMARY)
        return written

    def write_solve(
        self, result: Any, reward: Any, summary: Mapping[str, Any] | None = None
    ) -> list[str]:
        """A solve's files (:func:`lstdmu.solve`): ``policy.json``, ``reward.json`` (the
        reward solved, so the folder says what its policy maximises) and ``summary.json``
        (``summary`` and what the solver reported). Returns the names written."""
        self.save_policy(result.policy, "policy")
        self.save_reward(reward)
        out = {
            **dict(summary or {}),
            "reward_type": type(reward).__name__,
            "terminal": getattr(reward, "terminal", None),
            "n_iterations": result.n_iterations,
            "converged": result.converged,
            "history": list(result.history),
        }
        self.write_json(SUMMARY, out)
        return ["policy.json", "reward.json", SUMMARY]
