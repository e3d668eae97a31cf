"""Resumable fitting: every finished step of a fit on disk, and a stopped fit resumed.

:func:`fit_resumable` (or :class:`ResumableFit`) runs any learner of :mod:`lstdmu.irl`
(``from_problem``) with its output folder (:class:`~lstdmu.irl.output.OutputFolder`):

- every MDP the learner solves is saved as it is solved (``policies/iter-NNN.json``
  and a record in ``checkpoint.json``); a learner whose ``fit`` takes a ``callback``
  (apprenticeship learning) records its iterations there instead, ``pi^(0)`` and the
  estimated ``mu`` of each policy included;
- run again on the same folder, data and settings, the fit replays the saved steps:
  the fit is deterministic, so it asks for the same rewards in the same order, and
  while a requested reward's ``theta`` equals the saved one bit for bit the saved policy
  is returned instead of solving again; from the first difference on the solver works
  and the later records are replaced. The result is bit-identical to an uninterrupted
  fit's.

The solver is replayed through a subclass of its own class (so the learners' type
checks and ``dataclasses.replace`` keep working); its ``solve``, ``solve_self_loop``
and ``solve_state_action`` are replayed where the reward has a ``theta``. Learners
that solve without their solver's ``solve`` (SCIRL and CSI with an
:class:`~lstdmu.irl.LSPISolver` build their own LSPI batch) or solve nothing (LPAL,
behaviour cloning) are fitted again in full, to the same result.

``checkpoint.json`` (format ``"lstdmu learn checkpoint"``, version 2, as ``lstdmu learn``
has written since its digests) records ``settings_sha256`` (the data and the settings,
:func:`settings_digest`), per step the plain name of its policy file and that file's
SHA-256, and ``content_sha256``, the SHA-256 of all the rest. :meth:`Checkpoint.load`
refuses (:class:`CheckpointError`) a checkpoint whose content or policy files changed
after lstdmu wrote them, one without its digests, or one naming a file outside
``policies/``; ``fresh=True`` discards it.
"""

from __future__ import annotations

import copy
import hashlib
import inspect
import json
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError
from .learner import bookkeeping
from .output import CHECKPOINT, POLICIES, OutputFolder, learner_options, plain_list

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "Checkpoint",
    "CheckpointError",
    "FitStep",
    "ResumableFit",
    "fit",
    "fit_resumable",
    "settings_digest",
]

CHECKPOINT_FORMAT = "lstdmu learn checkpoint"
CHECKPOINT_VERSION = 2  # 1 (no content digest, policy paths) is refused: start over (fresh)
#: Settings that only decide where a loop stops or which of its policies is kept: a run
#: may be resumed further, or with another rule, so they are not part of its identity.
RESUME_NEUTRAL = ("eps", "max_iter", "select", "record_picks", "verbose")
_DIGEST_FIELDS = (
    "observations",
    "actions",
    "next_observations",
    "terminations",
    "truncations",
    "episode_starts",
    "weights",
)
_ITERATION_FILE = re.compile(r"iter-(\d{3,})(?:\.json|\.[0-9a-f]{16}\.npz)")
_REPLAYED = ("solve", "solve_self_loop", "solve_state_action")


def _sha256_json(obj: Any) -> str:
    return hashlib.sha256(
        json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()
    ).hexdigest()


def settings_digest(expert: Any, data: Any, psi_sa: Any, settings: Mapping[str, Any]) -> str:
    """SHA-256 of the data (every array of ``expert`` and ``data``), the settings (minus
    :data:`RESUME_NEUTRAL`) and ``psi_sa``'s description: a checkpoint's identity."""
    kept = {k: v for k, v in settings.items() if k not in RESUME_NEUTRAL}
    if isinstance(kept.get("options"), Mapping):
        kept["options"] = {k: v for k, v in kept["options"].items() if k not in RESUME_NEUTRAL}
    h = hashlib.sha256()
    for t in (expert, data):
        if t is None:  # a solve has no expert
            continue
        for name in _DIGEST_FIELDS:
            value = getattr(t, name)
            if value is not None:
                h.update(name.encode())
                h.update(np.ascontiguousarray(value).tobytes())
    h.update(json.dumps(kept, sort_keys=True, default=_unnamed).encode())
    h.update(json.dumps(_flat_description(psi_sa), sort_keys=True).encode())
    return h.hexdigest()


def _unnamed(value: Any) -> Any:
    """A setting JSON cannot write cannot name a checkpoint (a Generator's state is no
    seed): refused rather than hashed by its type alone."""
    raise DataError(
        f"settings: expected JSON values to name a checkpointed run (a seed, not a "
        f"Generator), got a {type(value).__name__}"
    )


def _flat_description(features: Any) -> Any:
    """``features.describe()`` in the flat form earlier versions hashed, so that their
    checkpoints keep their digests when descriptions take the ``{"type", "params"}`` form."""
    from .. import registry

    desc = features.describe()
    flat_form = getattr(registry, "flat_form", None)
    return desc if flat_form is None else flat_form(desc)


class CheckpointError(DataError):
    """A checkpoint that is not the one lstdmu wrote, or another run's."""


class Checkpoint:
    """Every finished step on disk: ``checkpoint.json`` and ``policies/iter-NNN`` (module
    docstring). Record 0 may be a policy no solve made (``pi^(0)``, no ``theta``)."""

    def __init__(self, out: str | Path, digest: str, n_features: int) -> None:
        self.out, self.digest, self.n_features = Path(out), digest, n_features
        self.folder = self.out / POLICIES
        self.records: list[dict[str, Any]] = []

    def policy_path(self, rec: dict[str, Any], i: int) -> Path:
        """The policy file of record ``i``: a plain name, inside ``policies/``."""
        name = rec.get("policy_file")
        expected = f"iter-{i:03d}.json"
        if name != expected:  # a plain name: no folder, no "..", not absolute
            raise CheckpointError(
                f"iteration {i}: policy_file: expected {expected!r} (a plain name in "
                f"policies/), got {name!r}"
            )
        path = (self.folder / name).resolve()
        if path.parent != self.out.resolve() / POLICIES:
            raise CheckpointError(
                f"iteration {i}: policy_file {name!r} resolves to {path}, outside "
                f"{self.out.resolve() / POLICIES}"
            )
        return path

    def load(self) -> list[dict[str, Any]] | None:
        """The saved steps (``[]`` if none; each with its ``policy`` loaded); None for
        another run's checkpoint. A :class:`CheckpointError` for one lstdmu did not write."""
        from .._json import read_json

        path = self.out / CHECKPOINT
        if not path.exists():
            return []
        try:
            state = read_json(path, str(path))
            saved = self._verify(state)
        except (OSError, ValueError, KeyError, TypeError, DataError) as exc:
            raise CheckpointError(
                f"{path}: expected the checkpoint lstdmu learn wrote, got {exc}; rerun with "
                "--fresh (fresh=True) to discard it (and policies/iter-*) and start over"
            ) from None
        if saved is not None:
            self.records = [dict(raw) for raw in state["iterations"]]
        return saved

    def _verify(self, state: Any) -> list[dict[str, Any]] | None:
        from .._atomic import read_regular
        from ..policies.serialize import load_policy

        if not isinstance(state, dict):
            raise CheckpointError(f"a JSON {type(state).__name__}, not an object")
        if "content_sha256" not in state:
            raise CheckpointError("no content_sha256 (written by an older lstdmu, or edited)")
        body = {k: v for k, v in state.items() if k != "content_sha256"}
        if _sha256_json(body) != state["content_sha256"]:
            raise CheckpointError(
                "content that does not match its content_sha256 (changed after lstdmu wrote it)"
            )
        if (state.get("format"), state.get("version")) != (
            CHECKPOINT_FORMAT,
            CHECKPOINT_VERSION,
        ):
            raise CheckpointError(
                f"format {state.get('format')!r} version {state.get('version')!r}, not "
                f"{CHECKPOINT_FORMAT!r} version {CHECKPOINT_VERSION}"
            )
        if state.get("settings_sha256") != self.digest:
            return None
        iterations = state.get("iterations")
        if not isinstance(iterations, list):
            raise CheckpointError(f"iterations: a {type(iterations).__name__}, not a list")
        saved = []
        for i, raw in enumerate(iterations):
            if not isinstance(raw, dict) or raw.get("iteration") != i:
                raise CheckpointError(f"record {i}: expected iteration {i}")
            policy_path = self.policy_path(raw, i)
            blob = read_regular(policy_path, "policy file")
            if hashlib.sha256(blob).hexdigest() != raw.get("policy_sha256"):
                raise CheckpointError(
                    f"policies/{raw['policy_file']} changed after the checkpoint was written "
                    "(its SHA-256 is not the recorded one)"
                )
            rec = dict(raw)
            rec["policy"] = load_policy(policy_path)
            if raw.get("mu") is not None or "estimated_error" in raw:  # an iteration's record
                rec["mu"] = _vector(raw.get("mu"), self.n_features, i, "mu")
            if raw.get("theta") is None and i > 0:
                raise CheckpointError(f"iteration {i}: theta: expected a vector after pi^(0)")
            call = raw.get("call", "solve")
            if call not in _REPLAYED:
                raise CheckpointError(
                    f"iteration {i}: call: expected one of {_REPLAYED}, got {call!r}"
                )
            if raw.get("theta") is not None:  # a state-action reward's: its own length
                n = self.n_features if call != "solve_state_action" else None
                rec["theta"] = _vector(raw["theta"], n, i, "theta")
            saved.append(rec)
        return saved

    def truncate(self, n: int) -> None:
        """Keep the first ``n`` records and their files (a resumed run that computes
        from there on)."""
        del self.records[n:]
        if self.folder.is_dir():
            for path in self.folder.iterdir():
                match = _ITERATION_FILE.fullmatch(path.name)
                if match and int(match.group(1)) >= n:
                    path.unlink()

    def add(self, policy: Any, theta: Any, **fields: Any) -> None:
        """Save record ``len(records)``: ``policy`` (its file), the ``theta`` it was solved
        for, and ``fields`` (JSON values); then ``checkpoint.json``, atomically."""
        from ..policies.serialize import save_policy

        i = len(self.records)
        name = f"iter-{i:03d}"
        written = save_policy(policy, self.folder / name)
        self.records.append(
            {
                "iteration": i,
                "policy_file": f"{name}.json",
                "policy_sha256": hashlib.sha256(written.read_bytes()).hexdigest(),
                "theta": plain_list(theta),
                **fields,
            }
        )
        body = {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "settings_sha256": self.digest,
            "iterations": self.records,
        }
        from .output import write_json

        write_json(self.out / CHECKPOINT, {**body, "content_sha256": _sha256_json(body)})

    def discard(self) -> None:
        """Remove the checkpoint and every step's files (``fresh``)."""
        (self.out / CHECKPOINT).unlink(missing_ok=True)
        self.truncate(0)


def _vector(value: Any, n: int | None, i: int, what: str) -> np.ndarray:
    try:
        x = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        x = None
    if x is None or x.ndim != 1 or (n is not None and x.shape != (n,)):
        raise CheckpointError(f"iteration {i}: {what}: expected {n or 'a list of'} numbers")
    return x


# ------------------------------------------------------------------ replay
class _Replay:
    """The saved solves, given back in order while the requests match them bit for bit."""

    def __init__(
        self, saved: list[dict[str, Any]], first: int, on_solved, on_diverge, on_replayed
    ) -> None:
        self.saved = [r for r in saved[first:] if r.get("theta") is not None]
        self.first, self.on_solved, self.on_diverge = first, on_solved, on_diverge
        self.on_replayed = on_replayed
        self.replayed = 0

    def call(self, method: str, solver: Any, reward: Any) -> Any:
        real = getattr(super(type(solver), solver), method)
        theta = getattr(reward, "theta", None)
        if theta is None:  # nothing to recognise the reward by: solved, not recorded
            return real(reward)
        if self.replayed < len(self.saved):
            rec = self.saved[self.replayed]
            if rec.get("call", "solve") == method and np.array_equal(rec["theta"], theta):
                self.replayed += 1
                self.on_replayed()
                return rec["policy"]
            self.saved = self.saved[: self.replayed]  # diverged: compute from here on
            self.on_diverge(self.first + self.replayed)
        policy = real(reward)
        self.on_solved(method, reward, policy)
        return policy


def _replaying(solver: Any, replay: _Replay) -> Any:
    """A copy of ``solver`` whose class is a subclass of its own that replays its solves."""
    base = type(solver)

    def method(name: str) -> Callable[[Any, Any], Any]:
        def replayed(self: Any, reward: Any) -> Any:
            return replay.call(name, self, reward)

        replayed.__name__ = name
        return replayed

    names = {name: method(name) for name in _REPLAYED if callable(getattr(base, name, None))}
    cls = type(base.__name__, (base,), {"__slots__": (), "__module__": base.__module__, **names})
    twin = copy.copy(solver)
    object.__setattr__(twin, "__class__", cls)
    return twin


@dataclass(frozen=True)
class FitStep:
    """One finished step of a resumable fit: ``index`` (0-based), ``total`` (the most
    the fit may take, None if unknown), ``replayed`` (from the checkpoint), and the
    iteration's ``estimated_error`` and ``t`` where the learner reports them; for an LSPI
    solve (:func:`lstdmu.solve`), ``change``, its ``||w_i - w_{i-1}||``."""

    index: int
    total: int | None
    replayed: bool
    estimated_error: float = float("nan")
    t: float = float("nan")
    change: float = float("nan")


def default_settings(learner: Any, problem: Any) -> dict[str, Any]:
    """A fit's identity when the caller gives none: the learner's class and options, and
    the problem's settings."""
    return {
        "algorithm": type(learner).__name__,
        "options": learner_options(learner),
        "problem": {
            "gamma": problem.gamma,
            "ridge": problem.ridge,
            "lspi_eps": problem.lspi_eps,
            "lspi_max_iter": problem.lspi_max_iter,
            "lspi_stop": problem.lspi_stop,
            "truncation_as_terminal": problem.truncation_as_terminal,
            "solver": problem.solver,
            "solver_options": dict(problem.solver_options or {}),
        },
    }


def _takes_callback(learner: Any) -> bool:
    try:
        return "callback" in inspect.signature(learner.fit).parameters
    except (TypeError, ValueError):
        return False


def _total(learner: Any, per_iteration: bool) -> int | None:
    if per_iteration and isinstance(getattr(learner, "max_iter", None), int):
        return learner.max_iter + 1
    n = getattr(learner, "n_iter", None)
    return n if isinstance(n, int) and not per_iteration else None


class ResumableFit:
    """A learner's fit on ``problem`` that saves every step in ``out_dir`` and resumes
    from there (module docstring). ``run`` holds the folder, fits, writes the outputs
    (:meth:`~lstdmu.irl.output.OutputFolder.write_fit`) and returns the learner.

    Parameters
    ----------
    learner : a learner of :mod:`lstdmu.irl` (``fit(expert_data)``), not yet fitted
    problem : BatchProblem
        Its expert data (``fit``'s), all data and ``psi_sa`` name the run with ``settings``.
    out_dir : path or OutputFolder
    settings : mapping, optional
        What else identifies the run (JSON values); default the learner's options and the
        problem's settings (:func:`default_settings`). :data:`RESUME_NEUTRAL` keys are
        left out: a run may go on with a larger ``max_iter``.
    fresh : bool
        Discard the folder's checkpoint and start over.
    """

    def __init__(
        self,
        learner: Any,
        problem: Any,
        out_dir: str | Path | OutputFolder,
        *,
        settings: Mapping[str, Any] | None = None,
        fresh: bool = False,
    ) -> None:
        self.learner, self.problem, self.fresh = learner, problem, fresh
        self.folder = out_dir if isinstance(out_dir, OutputFolder) else OutputFolder(out_dir)
        self.settings = dict(default_settings(learner, problem) if settings is None else settings)
        self.checkpoint: Checkpoint | None = None
        self.resumed = 0  # steps found in the folder
        self.first = 0  # 1 where record 0 is pi^(0)
        self.steps = 0  # steps taken (replayed or solved)

    @property
    def kept(self) -> int:
        """Records saved in the folder so far (``pi^(0)``'s included)."""
        return 0 if self.checkpoint is None else len(self.checkpoint.records)

    @property
    def done(self) -> int:
        """Solved steps saved in the folder so far (``pi^(0)`` is no step)."""
        return max(self.kept - self.first, 0)

    def run(
        self,
        *,
        summary: Mapping[str, Any] | Callable[[Any], Mapping[str, Any]] | None = None,
        on_resume: Callable[[int], None] | None = None,
        on_step: Callable[[FitStep], None] | None = None,
        notify: Callable[[str], None] | None = None,
    ) -> Any:
        """Fit (resuming), write the folder's files, return the learner. ``summary``:
        extra fields of ``summary.json`` (or a function of the fitted learner that gives
        them); ``on_resume(n)``: called before fitting when
        ``n`` steps were found; ``on_step``: called after every step."""
        with self.folder.held("fit", self.settings, notify=notify):
            self._fit(on_resume, on_step)
            extra = summary(self.learner) if callable(summary) else summary
            self.written = self.folder.write_fit(self.learner, extra)
        return self.learner

    def _fit(self, on_resume, on_step) -> None:
        learner, problem = self.learner, self.problem
        digest = settings_digest(problem.expert, problem.data, problem.psi_sa, self.settings)
        checkpoint = Checkpoint(self.folder.path, digest, problem.phi.n_features)
        self.checkpoint = checkpoint
        if self.fresh:
            checkpoint.discard()
        saved = checkpoint.load()
        if saved is None:
            raise CheckpointError(
                f"{self.folder.path}: holds a learn run of other data or settings "
                f"({CHECKPOINT}); use another folder, or --fresh (fresh=True) to start over there"
            )
        per_iteration = _takes_callback(learner)
        first = self.first = 1 if per_iteration else 0  # pi^(0) is no solve
        if per_iteration and saved and saved[0].get("theta") is not None:
            raise CheckpointError(f"{checkpoint.out / CHECKPOINT}: record 0: expected pi^(0)")
        self.resumed = max(len(saved) - first, 0)
        if saved and on_resume is not None:
            on_resume(self.resumed)
        total = _total(learner, per_iteration)

        def on_solved(method: str, reward: Any, policy: Any) -> None:
            if per_iteration:
                return  # the iteration's record, with its mu, comes from the callback
            extra = {} if method == "solve" else {"call": method}
            checkpoint.add(policy, reward.theta, **extra)
            step(False)

        def step(replayed: bool, error: float = float("nan"), t: float = float("nan")) -> None:
            if on_step is not None:
                on_step(FitStep(self.steps, total, replayed, error, t))
            self.steps += 1

        replay = _Replay(
            saved, first, on_solved, checkpoint.truncate,
            lambda: None if per_iteration else step(True),
        )  # fmt: skip
        solver = getattr(learner, "solver", None)
        kwargs: dict[str, Any] = {}
        if per_iteration:

            def on_record(record: Any) -> None:
                replayed = record.iteration < len(checkpoint.records)
                if not replayed:
                    checkpoint.add(
                        record.policy,
                        record.theta,
                        t=None if np.isnan(record.t) else record.t,
                        mu=record.mu.tolist(),
                        estimated_error=record.estimated_error,
                    )
                step(replayed, record.estimated_error, record.t)

            # with no on_step nothing follows the loop: the learner's own bar may show
            kwargs["callback"] = on_record if on_step is not None else bookkeeping(on_record)
        if solver is not None and any(callable(getattr(solver, m, None)) for m in _REPLAYED):
            learner.solver = _replaying(solver, replay)
        try:
            learner.fit(problem.expert, **kwargs)
        finally:
            if solver is not None:
                learner.solver = solver


def fit_resumable(
    learner: Any,
    problem: Any,
    out_dir: str | Path | OutputFolder,
    *,
    settings: Mapping[str, Any] | None = None,
    fresh: bool = False,
    summary: Mapping[str, Any] | None = None,
    on_step: Callable[[FitStep], None] | None = None,
) -> Any:
    """Fit ``learner`` on ``problem.expert``, every step saved in ``out_dir``; a fit
    stopped there (Ctrl-C, a crash) resumes from its last saved step to the result an
    uninterrupted fit gives, bit for bit. Writes ``policy.json``, ``reward.json``,
    ``summary.json`` (and for apprenticeship learning ``mixture.json``) in ``out_dir``
    and returns the fitted learner. See :class:`ResumableFit` for the parameters.

    Examples
    --------
    >>> learner = lstdmu.irl.ApprenticeshipLearner.from_problem(problem)  # doctest: +SKIP
    >>> fit_resumable(learner, problem, "run")  # doctest: +SKIP
    """
    run = ResumableFit(learner, problem, out_dir, settings=settings, fresh=fresh)
    return run.run(summary=summary, on_step=on_step)


def fit(
    learner: Any,
    problem: Any,
    checkpoint_dir: str | Path | OutputFolder | None = None,
    *,
    fresh: bool = False,
    on_step: Callable[[FitStep], None] | None = None,
    settings: Mapping[str, Any] | None = None,
    summary: Mapping[str, Any] | None = None,
) -> Any:
    """Fit ``learner`` on ``problem.expert``; with ``checkpoint_dir``, resumably.

    Without ``checkpoint_dir`` this is ``learner.fit(problem.expert)`` (``on_step`` is
    called after each iteration of a learner whose ``fit`` takes a ``callback``). With
    it, every step is saved there as it finishes and the folder receives the outputs
    (:func:`fit_resumable`): a fit stopped by an exception (Ctrl-C, a crash, a raising
    ``on_step``) and run again on the same folder, data and settings replays the saved
    steps and ends with the result an uninterrupted fit gives, bit for bit. A learner
    with ``verbose=None`` shows its own progress bar on a terminal unless ``on_step`` is
    given (something else follows the loop: ``lstdmu learn`` draws its bar from it).

    Examples
    --------
    >>> learner = lstdmu.irl.ApprenticeshipLearner.from_problem(problem)  # doctest: +SKIP
    >>> lstdmu.fit(learner, problem, checkpoint_dir="run")  # doctest: +SKIP
    """
    if checkpoint_dir is not None:
        return fit_resumable(
            learner,
            problem,
            checkpoint_dir,
            settings=settings,
            fresh=fresh,
            summary=summary,
            on_step=on_step,
        )
    per_iteration = _takes_callback(learner)
    if on_step is None or not per_iteration:
        learner.fit(problem.expert)
        if on_step is not None:
            on_step(FitStep(0, 1, False))
        return learner
    total = _total(learner, per_iteration)

    def callback(record: Any) -> None:
        on_step(FitStep(record.iteration, total, False, record.estimated_error, record.t))

    learner.fit(problem.expert, callback=callback)
    return learner
