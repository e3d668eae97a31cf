"""``lstdmu learn``: apprenticeship learning from a user's own batch of transitions.

Reads the expert's file and any ``--other`` files (every format :func:`lstdmu.io.load`
reads), builds the features from ``--features``, says what the run will cost and
whether the discount suits the data, runs the chosen algorithm with a progress bar,
and writes with :mod:`lstdmu.policies.serialize` what ``lstdmu evaluate`` and ``lstdmu collect
--policy`` read. Every finished iteration is saved at once (``checkpoint.json`` and
``policies/``): a run stopped by Ctrl-C resumes when the same command is run again.
The checkpoint is verified before it is used (:class:`Checkpoint`), the output folder
is held for the whole run (:func:`lstdmu._lock.folder_lock`), and every option is
checked before any work.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from ..features.spec import SPEC_HELP
from . import app
from ._common import check_output_dir, console, describe_os_error, fail, make_env, warn

CHECKPOINT = "checkpoint.json"
_DIGEST_FIELDS = (
    "observations",
    "actions",
    "next_observations",
    "terminations",
    "truncations",
    "episode_starts",
    "weights",
)
SLOW_FEATURES = 1000  # state-action features above which an LSPI iteration takes seconds
HORIZON_SHARE = 0.25  # warn when 1/(1-gamma) is below this share of the median episode
FINAL_DEFAULT = "none"  # --final-solver (benchmarks/QUALITY21.md)
# Only episodes that end at a goal need the horizon: where they are cut by a time limit
# (CartPole) every step pays alike, and a long horizon only makes LSPI worse (measured
# below). The advice says what it rests on.
GAMMA_ADVICE_CAP = 0.99
HORIZON_MEASURED = (
    "measured, docs/tutorial.md: MountainCar-v0, rbf:7, 10 expert episodes of about 120 "
    "steps, all at the goal: gamma 0.9 never reaches it (-200), gamma 0.99 always (-121.7); "
    "no such advice for episodes cut by a time limit: CartPole-v1, rbf:4, 495 at gamma 0.9 "
    "against 224 at 0.998"
)
_RULE_WHY = {
    "agreement": "the policy that acts as the expert on most of the expert's transitions",
    "estimate": "the lowest estimated error ||mu_hat_j - mu_hat_E||",
    "first": "the first policy after pi^(0)",
    "ope": "the averager's mu closest to mu_E",
    "mixture": "Abbeel & Ng's mixture; the iteration is its heaviest component",
}


# ------------------------------------------------------------------ the batch
@dataclass
class Batch:
    """The loaded data, the spaces and the features of one ``learn`` run."""

    expert: Any
    pool: Any
    n_other: int
    n_actions: int
    phi: Any
    psi_sa: Any
    obs_space: Any = None


def _make_env(env_id: str) -> Any:
    return make_env(env_id, "--env")


def load_files(
    paths: list[str], env_id: str | None, n_actions: int | None
) -> tuple[list[Any], Any, int, Any]:
    """The transitions of each path, checked against ``--env``'s spaces, and all of them as
    one batch: ``(loaded, pool, n_actions, observation_space)`` (``n_actions`` from ``--env``,
    else ``--n-actions``, else the data's largest action + 1)."""
    from .. import io as lio
    from ..data import concatenate

    obs_space = None
    if env_id is not None:
        import gymnasium as gym

        env = _make_env(env_id)
        space, obs_space = env.action_space, env.observation_space
        env.close()
        if not isinstance(space, gym.spaces.Discrete):
            fail(f"--env {env_id}: expected a Discrete action space, got {space}")
        if n_actions is not None and n_actions != int(space.n):
            fail(f"--n-actions: expected {int(space.n)} (as {env_id}), got {n_actions}")
        n_actions = int(space.n)
    obs_shape = None if obs_space is None else tuple(obs_space.shape)
    loaded = [lio.load(path, n_actions=n_actions, obs_shape=obs_shape) for path in paths]
    pool = loaded[0] if len(loaded) == 1 else concatenate(loaded)
    if n_actions is None:
        n_actions = int(pool.actions.max()) + 1
    return loaded, pool, n_actions, obs_space


def load_batch(
    expert: str,
    others: list[str],
    features: str | None,
    env_id: str | None,
    n_actions: int | None,
) -> Batch:
    """Load the files, check them against ``--env`` and build the feature maps (none for
    ``features=None``: ``--auto`` chooses them, with :attr:`Batch.obs_space`)."""
    from ..features.maps import StateAction
    from ..features.spec import parse_features

    loaded, pool, n_actions, obs_space = load_files([expert, *others], env_id, n_actions)
    obs = np.concatenate([pool.observations, pool.next_observations])
    if features is None:
        phi = psi_sa = None
    else:
        phi = parse_features(features, obs, observation_space=obs_space)
        psi_sa = StateAction(phi, n_actions)
    return Batch(
        expert=loaded[0],
        pool=pool,
        n_other=len(pool) - len(loaded[0]),
        n_actions=n_actions,
        phi=phi,
        psi_sa=psi_sa,
        obs_space=obs_space,
    )


def _episode_lengths(t: Any) -> np.ndarray:
    starts = np.flatnonzero(t.episode_starts)
    return np.diff(np.append(starts, len(t)))


def plan(batch: Batch, gamma: float) -> tuple[list[str], list[str]]:
    """What the run will do and cost (lines to print), and warnings."""
    n, q = len(batch.pool), batch.psi_sa.n_features
    k = batch.phi.n_features
    lengths = _episode_lengths(batch.expert)
    median = float(np.median(lengths))
    horizon = 1.0 / (1.0 - gamma)
    gb = (3 * q * q + 2 * n * k) * 8 / 1e9  # A, its LU and the Gram; base features of s, s'
    gflop = (4 * n * k * k + q**3 / 3) / 1e9  # two block products and one LU per iteration
    lines = [
        f"expert: {len(batch.expert)} transitions in {batch.expert.n_episodes} episodes "
        f"(median length {median:g}); other: {batch.n_other} transitions",
        f"features: {k} reward features ({batch.phi!r}), {q} state-action features "
        f"({batch.n_actions} actions)",
        f"LSTD systems: {q} x {q}; memory about {gb:.2g} GB; about {gflop:.3g} GFlop per LSPI "
        f"iteration",
        f"discount {gamma:g}: effective horizon 1/(1-gamma) = {horizon:.3g} steps",
    ]
    warnings = []
    if q > SLOW_FEATURES:
        warnings.append(
            f"{q} state-action features: every LSPI iteration multiplies {n} x {k} blocks "
            f"(about {gflop:.3g} GFlop) and solves a {q} x {q} system; fewer features "
            "(a coarser rbf:K, fourier:ORDER) make it much faster"
        )
    ends = batch.expert.terminations.sum()
    goal_ended = ends >= 0.5 * max(batch.expert.n_episodes, 1)
    if horizon < HORIZON_SHARE * median and goal_ended:
        suggest = min(GAMMA_ADVICE_CAP, 1 - 1 / max(median, 2))
        warnings.append(
            f"the effective horizon ({horizon:.3g} steps) is much shorter than the expert's "
            f"episodes (median {median:g} steps), most of which end at a goal ({ends} of "
            f"{batch.expert.n_episodes} terminated): what happens late in an episode barely "
            f"counts in mu, so the goal may be invisible; try --gamma {suggest:.3g} "
            f"({HORIZON_MEASURED})"
        )
    return lines, warnings


# ------------------------------------------------------------ checkpointing
def settings_digest(batch: Batch, settings: dict[str, Any]) -> str:
    """SHA-256 of the data (every array) and the settings: a checkpoint's identity."""
    h = hashlib.sha256()
    for t in (batch.expert, batch.pool):
        for name in _DIGEST_FIELDS:
            value = getattr(t, name)
            if value is not None:
                h.update(name.encode())
                h.update(np.ascontiguousarray(value).tobytes())
    h.update(json.dumps(settings, sort_keys=True).encode())
    h.update(json.dumps(batch.psi_sa.describe(), sort_keys=True).encode())
    return h.hexdigest()


CHECKPOINT_FORMAT = "lstdmu learn checkpoint"
CHECKPOINT_VERSION = 2  # 1 (no content digest, policy paths) is refused: rerun with --fresh
_ITERATION_FILE = re.compile(r"iter-(\d{3,})(?:\.json|\.[0-9a-f]{16}\.npz)")


def _sha256_json(obj: Any) -> str:
    return hashlib.sha256(
        json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()
    ).hexdigest()


class CheckpointError(Exception):
    """A checkpoint that is not the one lstdmu wrote (message: what was found)."""


class Checkpoint:
    """Every finished iteration on disk: ``checkpoint.json`` and ``policies/iter-NNN``.

    ``checkpoint.json`` records ``settings_sha256`` (the data and the settings,
    :func:`settings_digest`), per iteration the plain name of its policy file in
    ``policies/`` and that file's SHA-256, and ``content_sha256``, the SHA-256 of all
    the rest. :meth:`load` refuses (:class:`CheckpointError`) a checkpoint whose
    content or policy files changed after lstdmu wrote them, one without its
    digests, or one naming a file outside ``policies/``.
    """

    def __init__(self, out: Path, digest: str, n_features: int) -> None:
        self.out, self.digest, self.n_features = out, digest, n_features
        self.folder = out / "policies"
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
        if path.parent != self.out.resolve() / "policies":
            raise CheckpointError(
                f"iteration {i}: policy_file {name!r} resolves to {path}, outside "
                f"{self.out.resolve() / 'policies'}"
            )
        return path

    def load(self) -> list[dict[str, Any]] | None:
        """The saved iterations (``[]`` if none); None for another run's checkpoint."""
        from .._json import read_json
        from ..errors import DataError

        path = self.out / CHECKPOINT
        if not path.exists():
            return []
        try:
            state = read_json(path, str(path))
            saved = self._verify(state)
        except (OSError, ValueError, KeyError, TypeError, DataError, CheckpointError) as exc:
            fail(
                f"{path}: expected the checkpoint lstdmu learn wrote, got {exc}; rerun with "
                "--fresh to discard it (and policies/iter-*) and start over"
            )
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
            rec["mu"] = _vector(raw.get("mu"), self.n_features, i, "mu")
            if (raw.get("theta") is None) != (i == 0):
                raise CheckpointError(f"iteration {i}: theta: expected a vector after pi^(0)")
            if raw["theta"] is not None:
                rec["theta"] = _vector(raw["theta"], self.n_features, i, "theta")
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

    def add(self, record: Any) -> None:
        from ..policies.serialize import save_policy

        name = f"iter-{record.iteration:03d}"
        written = save_policy(record.policy, self.folder / name)
        self.records.append(
            {
                "iteration": record.iteration,
                "policy_file": f"{name}.json",
                "policy_sha256": hashlib.sha256(written.read_bytes()).hexdigest(),
                "theta": _list(record.theta),
                "t": None if np.isnan(record.t) else record.t,
                "mu": record.mu.tolist(),
                "estimated_error": record.estimated_error,
            }
        )
        body = {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "settings_sha256": self.digest,
            "iterations": self.records,
        }
        _write_json(self.out / CHECKPOINT, {**body, "content_sha256": _sha256_json(body)})

    def discard(self) -> None:
        """Remove the checkpoint and every iteration's files (``--fresh``)."""
        (self.out / CHECKPOINT).unlink(missing_ok=True)
        self.truncate(0)


def _vector(value: Any, n: int, i: int, what: str) -> np.ndarray:
    try:
        x = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        x = None
    if x is None or x.shape != (n,):
        raise CheckpointError(f"iteration {i}: {what}: expected {n} numbers")
    return x


def _list(x: Any) -> Any:
    return None if x is None else np.asarray(x).tolist()


def _write_json(path: Path, obj: Any) -> None:
    from .._atomic import atomic_open

    with atomic_open(path) as fh:
        json.dump(obj, fh, indent=2)
        fh.write("\n")


class Replay:
    """Estimator and solver that give back a checkpoint's iterations, then compute.

    The loop is deterministic, so a resumed run asks for the same rewards in the same
    order: while the requested ``theta`` equals the saved one bit for bit, the saved
    policy and its ``mu`` are returned; from the first difference on, the real
    solver and estimator work.
    """

    def __init__(
        self,
        estimator: Any,
        solver: Any,
        saved: list[dict[str, Any]],
        on_diverge: Any = None,
    ) -> None:
        self.estimator, self.solver, self.on_diverge = estimator, solver, on_diverge
        self.saved = [r for r in saved if r["theta"] is not None]
        self.mus: dict[int, np.ndarray] = {}
        self.replayed = 0

    def __getattr__(self, name: str) -> Any:  # the selection rules read e.g. its data
        if name in ("estimator", "solver"):
            raise AttributeError(name)
        return getattr(self.estimator, name)

    def for_expert(self, expert_data: Any) -> Replay:
        from ..irl import resolve_estimator

        self.estimator = resolve_estimator(self.estimator, expert_data)
        return self

    def expert(self, expert_data: Any, expert_policy: Any = None) -> np.ndarray:
        return self.estimator.expert(expert_data, expert_policy)

    def policy(self, policy: Any) -> np.ndarray:
        mu = self.mus.pop(id(policy), None)
        return self.estimator.policy(policy) if mu is None else mu

    def solve(self, reward: Any) -> Any:
        if self.replayed < len(self.saved):
            rec = self.saved[self.replayed]
            if np.array_equal(rec["theta"], reward.theta):
                self.replayed += 1
                self.mus[id(rec["policy"])] = rec["mu"]
                return rec["policy"]
            self.saved = self.saved[: self.replayed]  # diverged: compute from here on
            if self.on_diverge is not None:
                self.on_diverge(self.replayed)
        return self.solver.solve(reward)


# ----------------------------------------------------------------- command
@app.command()
def learn(
    expert: Annotated[
        str, typer.Argument(help="Expert transitions: .npz, .parquet/.pq or minari:DATASET_ID.")
    ],
    other: Annotated[
        list[str] | None,
        typer.Option(help="Other (non-expert) transitions for LSPI and LSTD-mu; repeatable."),
    ] = None,
    features: Annotated[str, typer.Option(help=f"Reward features: {SPEC_HELP}.")] = "tabular",
    env: Annotated[
        str | None,
        typer.Option(help="A Gymnasium id: observation and action spaces (bounds, counts)."),
    ] = None,
    n_actions: Annotated[
        int | None, typer.Option(help="Actions (default: --env's, else the data's max + 1).")
    ] = None,
    algorithm: Annotated[
        str,
        typer.Option(
            help="An algorithm of lstdmu.irl.ALGORITHMS, or bc (behaviour cloning on the "
            "features: a policy.json, no reward)."
        ),
    ] = "abbeel-ng",
    estimator: Annotated[
        str | None,
        typer.Option(
            help="Feature-expectation estimator of abbeel-ng: lstd or averager "
            "(default: averager; lstd for tabular features)."
        ),
    ] = None,
    select: Annotated[
        str | None,
        typer.Option(
            help="Rule choosing the policy: first, estimate, agreement, ope, "
            "mixture (default: agreement; estimate for tabular features)."
        ),
    ] = None,
    gamma: Annotated[float, typer.Option(help="Discount.")] = 0.9,
    ridge: Annotated[float, typer.Option(help="Ridge of every LSTD system.")] = 0.1,
    method: Annotated[str, typer.Option(help="projection or max_margin.")] = "projection",
    eps: Annotated[float, typer.Option(help="Stop when t <= eps * ||mu_E|| (relative).")] = 0.1,
    max_iter: Annotated[int, typer.Option(help="At most this many policies.")] = 40,
    solver: Annotated[
        str,
        typer.Option(
            help="MDP solver of every intermediate problem: lspi (the paper's), fqi (fitted "
            "Q-iteration with extra trees: better policies, minutes per solve) or kernel "
            "(the batch as a finite MDP: exact on tabular data)."
        ),
    ] = "lspi",
    final_solver: Annotated[
        str,
        typer.Option(
            help="Solve the chosen reward once more after the loop, and hand over that "
            "policy: none, lspi, fqi or kernel; auto: fqi for vector states, none for "
            "tabular (lstdmu.irl.final). abbeel-ng only."
        ),
    ] = FINAL_DEFAULT,
    lspi_eps: Annotated[float, typer.Option(help="LSPI threshold.")] = 0.1,
    lspi_max_iter: Annotated[int, typer.Option(help="LSPI iteration cap.")] = 20,
    out: Annotated[Path, typer.Option(help="Output folder (resumes a run stopped there).")] = (
        Path("learnt")
    ),
    fresh: Annotated[
        bool,
        typer.Option(help="Discard the checkpoint in OUT (and policies/iter-*) and start over."),
    ] = False,
    progress: Annotated[bool, typer.Option(help="Show a progress bar.")] = True,
    auto: Annotated[
        bool,
        typer.Option(
            help="Choose the features (tabular, or rbf grids and widths for vector states; a "
            "user's other map is kept), --gamma, --ridge, the estimator and the rule by "
            "cross-validation on held-out expert episodes (no simulator); the candidates "
            "tried are printed and saved in summary.json (auto_search). abbeel-ng only."
        ),
    ] = False,
    auto_seed: Annotated[int, typer.Option(help="Seed of --auto's folds.")] = 0,
) -> None:
    """Apprenticeship learning from a batch: reward, policy and every iteration, in OUT.

    Writes policy.json (the chosen policy), reward.json (its reward), mixture.json
    (Abbeel & Ng's mixed policy), policies/iter-NNN.json (every iteration) and
    summary.json (with the estimator, rule and options actually used), each with its
    arrays; lstdmu evaluate and lstdmu collect --policy read the policies.

    Every option is checked before any work; a refused run leaves nothing in OUT. OUT is
    held (OUT/.lstdmu.lock, as lstdmu reproduce) while the command runs: a second run on
    it is refused. checkpoint.json records digests of its content, of the data and
    settings, and of every policy file it names (plain names in OUT/policies/): one
    changed after lstdmu wrote it is refused, and --fresh discards it and starts over.
    """
    from .._lock import folder_lock
    from ..errors import LstdmuError
    from ..irl import ALGORITHMS, ESTIMATORS, SELECTION_RULES, SOLVERS
    from ..irl.bc import BASELINES

    _check_numbers(
        gamma=gamma,
        ridge=ridge,
        eps=eps,
        max_iter=max_iter,
        lspi_eps=lspi_eps,
        lspi_max_iter=lspi_max_iter,
        n_actions=n_actions,
    )
    if algorithm not in ALGORITHMS and algorithm not in BASELINES:
        fail(f"--algorithm: expected one of {sorted([*ALGORITHMS, *BASELINES])}, got {algorithm!r}")
    if estimator is not None and estimator not in ESTIMATORS:
        fail(f"--estimator: expected one of {sorted(ESTIMATORS)}, got {estimator!r}")
    if select is not None and select not in SELECTION_RULES:
        fail(f"--select: expected one of {sorted(SELECTION_RULES)}, got {select!r}")
    if method not in METHODS:
        fail(f"--method: expected one of {list(METHODS)}, got {method!r}")
    if solver not in SOLVERS:
        fail(f"--solver: expected one of {sorted(SOLVERS)}, got {solver!r}")
    _check_final(final_solver, algorithm)
    if algorithm != "abbeel-ng" and (estimator or select):
        fail(f"--estimator and --select: expected --algorithm abbeel-ng, got {algorithm!r}")
    _check_auto(auto, algorithm, estimator, select)
    check_output_dir(out)
    if (out / "policies").exists() and not (out / "policies").is_dir():
        fail(f"--out: expected {out / 'policies'} to be a folder, got a file")
    made = [p for p in (out, *out.parents) if not p.exists()]  # innermost first
    settings = {
        "algorithm": algorithm,
        "gamma": gamma,
        "ridge": ridge,
        "method": method,
        "eps": eps,
        "max_iter": max_iter,
        "lspi_eps": lspi_eps,
        "lspi_max_iter": lspi_max_iter,
        "solver": solver,
        "final_solver": final_solver,
        "estimator": estimator,
        "select": select,
    }
    if auto:
        settings["auto_seed"] = auto_seed
    try:
        try:
            with folder_lock(out, {"command": "learn", **settings}, notify=_warn):
                _learn(
                    expert,
                    list(other or []),
                    features,
                    env,
                    n_actions,
                    settings,
                    out,
                    fresh,
                    progress,
                )
        except LstdmuError as exc:
            fail(exc)
        except OSError as exc:
            fail(describe_os_error(exc, out))
    except BaseException:
        for folder in made:  # a run refused before it wrote anything leaves nothing behind
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise


METHODS = ("projection", "max_margin")
_FINITE_NON_NEGATIVE = "a finite number >= 0"
_RANGES: dict[str, tuple[str, Any]] = {
    "gamma": ("a discount in [0, 1)", lambda v: 0.0 <= v < 1.0),
    "ridge": (_FINITE_NON_NEGATIVE, lambda v: math.isfinite(v) and v >= 0.0),
    "eps": (_FINITE_NON_NEGATIVE, lambda v: math.isfinite(v) and v >= 0.0),
    "lspi_eps": (_FINITE_NON_NEGATIVE, lambda v: math.isfinite(v) and v >= 0.0),
    "max_iter": ("an integer >= 1", lambda v: v >= 1),
    "lspi_max_iter": ("an integer >= 1", lambda v: v >= 1),
    "n_actions": ("an integer >= 1", lambda v: v >= 1),
}


def _check_numbers(**values: Any) -> None:
    """Every numeric option in its range (None: not given), before any work."""
    for name, value in values.items():
        allowed, ok = _RANGES[name]
        if value is not None and not ok(value):
            fail(f"--{name.replace('_', '-')}: expected {allowed}, got {value!r}")


_warn = warn


def _learn(
    expert: str,
    others: list[str],
    features: str,
    env: str | None,
    n_actions: int | None,
    settings: dict[str, Any],
    out: Path,
    fresh: bool,
    progress: bool,
) -> None:
    """The run itself, with ``out`` held."""
    from ..irl import ALGORITHMS, BatchProblem

    auto = "auto_seed" in settings
    batch = load_batch(expert, others, None if auto else features, env, n_actions)
    search = _auto(batch, features, settings, progress) if auto else None
    lines, warnings = plan(batch, settings["gamma"])
    if settings["algorithm"] == "bc":  # no LSTD system, no discount: the data and features
        lines, warnings = lines[:2], []
    for line in lines:
        console.print(line, highlight=False)
    for w in warnings:
        warn(w)
    problem = BatchProblem(
        expert=batch.expert,
        data=batch.pool,
        phi=batch.phi,
        psi_sa=batch.psi_sa,
        gamma=settings["gamma"],
        ridge=settings["ridge"],
        lspi_eps=settings["lspi_eps"],
        lspi_max_iter=settings["lspi_max_iter"],
        solver=settings["solver"],
    )
    algorithm = settings["algorithm"]
    if algorithm == "bc":
        from ..irl.bc import BehaviourCloning

        learner = BehaviourCloning(batch.phi, n_actions=batch.n_actions)
        with console.status("behaviour cloning: choosing C by cross-validation"):
            learner.fit(batch.expert)
        settings["algorithm_options"] = {**_options(learner), "C": learner.C_}
        _write_outputs(learner, None, batch, settings, expert, others, out, warnings)
        return
    if algorithm == "abbeel-ng":
        learner = ALGORITHMS[algorithm].from_problem(
            problem,
            method=settings["method"],
            eps=settings["eps"],
            max_iter=settings["max_iter"],
            estimator=settings["estimator"],
            select=settings["select"],
            final_solver=settings["final_solver"],
        )
        settings = {**settings, "estimator": _estimator_name(learner.estimator)}
        options = _options(learner)
        result = _run_loop(learner, batch, settings, out, fresh, progress)
        settings["select"] = options["select"] = result.selected  # the default resolved
        if learner.final_solver is not None:
            settings["final_solver_class"] = type(learner.final_solver).__name__
            console.print(
                f"policy.json: the chosen reward solved again by "
                f"{settings['final_solver_class']} (--final-solver; the loop's own policy is "
                "in policies/)",
                highlight=False,
            )
    else:
        learner = ALGORITHMS[algorithm].from_problem(problem)
        options = _options(learner)
        with console.status(f"{algorithm}: fitting"):
            learner.fit(batch.expert)
        result = None
    if search is not None:
        settings["auto_search"] = search
    settings["algorithm_options"] = options
    _write_outputs(learner, result, batch, settings, expert, others, out, warnings)


# ------------------------------------------------------------------ --final-solver
def _check_final(final_solver: str, algorithm: str) -> None:
    from ..irl.final import FINAL_SOLVERS

    if final_solver not in FINAL_SOLVERS:
        fail(f"--final-solver: expected one of {list(FINAL_SOLVERS)}, got {final_solver!r}")
    if final_solver not in ("none", FINAL_DEFAULT) and algorithm != "abbeel-ng":
        fail(f"--final-solver: expected --algorithm abbeel-ng, got {algorithm!r}")


# ------------------------------------------------------------------ --auto
def _check_auto(auto: bool, algorithm: str, estimator: str | None, select: str | None) -> None:
    if not auto:
        return
    if algorithm != "abbeel-ng":
        fail(f"--auto: expected --algorithm abbeel-ng, got {algorithm!r}")
    if estimator or select:
        fail("--auto: chooses the estimator and the rule; expected no --estimator or --select")


def auto_features(spec: str, batch: Batch) -> dict[str, Any]:
    """--auto's candidate feature maps: tabular for integer states; Gaussian grids of
    two sizes at two widths (:func:`lstdmu.irl.tuning.rbf_candidates`) for vector states
    when ``spec`` is tabular (the default) or ``rbf:K``; otherwise the user's map only."""
    from ..features.spec import feature_bounds, parse_features
    from ..irl.tuning import rbf_candidates

    pool = batch.pool
    obs = np.concatenate([pool.observations, pool.next_observations])
    kind, _, arg = spec.partition(":")
    if obs.dtype.kind in "iu" and obs.ndim == 1:
        name = spec if kind == "tabular" else "tabular"
        return {name: parse_features(name, obs, observation_space=batch.obs_space)}
    if kind == "tabular" or (kind == "rbf" and ":" not in arg):
        lo, hi = feature_bounds(obs, batch.obs_space)
        found = rbf_candidates(obs, lo, hi, batch.n_actions)
        if kind == "rbf" and spec not in found:  # the user's grid is tried too
            found[spec] = parse_features(spec, obs, observation_space=batch.obs_space)
        return found
    return {spec: parse_features(spec, obs, observation_space=batch.obs_space)}


def _auto(batch: Batch, spec: str, settings: dict[str, Any], progress: bool) -> dict[str, Any]:
    """Run the search, print its table, set the winner's features into ``batch`` and its
    settings into ``settings``; returns what summary.json keeps of the search."""
    from rich.progress import Progress
    from rich.table import Table

    from ..features.maps import StateAction
    from ..irl.tuning import tune

    candidates = auto_features(spec, batch)
    other = batch.pool[len(batch.expert) :] if batch.n_other else None
    with Progress(console=console, disable=not progress, transient=True) as bar:
        task = bar.add_task("--auto: cross-validation", total=None)
        result = tune(
            batch.expert,
            other,
            candidates,
            batch.n_actions,
            rng=np.random.default_rng(settings["auto_seed"]),
            on_loop=lambda what, n: bar.update(task, completed=n, description=f"--auto: {what}"),
        )
    best = result.best
    table = Table(title=f"--auto: {len(result.table)} candidates, {len(result.folds)} folds")
    for col in ("", "stage", "features", "gamma", "ridge", "estimator", "rule", "agreement",
                "value rank", "score", "s"):  # fmt: skip
        table.add_column(col, justify="right" if col in ("gamma", "ridge", "s") else "left")
    shown = sorted(result.table, key=lambda r: -r["score"])[:12]
    for r in shown:
        table.add_row(
            "*" if r is best else "", str(r["stage"]), r["features"], f"{r['gamma']:g}",
            f"{r['ridge']:g}", r["estimator"], r["select"], f"{r['agreement']:.3f}",
            f"{r['value_rank']:.2f}", f"{r['score']:.3f}", f"{r['seconds']:.1f}",
        )  # fmt: skip
    console.print(table)
    console.print(
        f"--auto chose {best['features']}, gamma {best['gamma']:g}, ridge {best['ridge']:g}, "
        f"{best['estimator']} + {best['select']}: {result.why()} ({result.seconds:.0f} s; "
        "every candidate in summary.json, auto_search)",
        highlight=False,
    )
    batch.phi = candidates[best["features"]]
    batch.psi_sa = StateAction(batch.phi, batch.n_actions)
    settings.update(
        gamma=best["gamma"], ridge=best["ridge"], estimator=best["estimator"],
        select=best["select"],
    )  # fmt: skip
    return {
        "best": best,
        "why": result.why(),
        "folds": result.folds,
        "value_weight": result.value_weight,
        "seconds": result.seconds,
        "table": result.table,
    }


def _estimator_name(estimator: Any) -> str:
    from ..irl import ESTIMATORS

    return next(
        (name for name, cls in ESTIMATORS.items() if type(estimator) is cls),
        type(estimator).__name__,
    )


def _options(obj: Any, depth: int = 1) -> dict[str, Any]:
    """The resolved settings of a learner (and of its estimator and solver): its plain
    attributes, and the class of every other one."""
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
            options[name] = {"class": type(value).__name__, **_options(value, depth - 1)}
        else:
            options[name] = type(value).__name__
    return options


# decide where the loop stops or what it hands over, not its iterations: a run may be
# resumed further, or with another rule or final solver
_NOT_IN_LOOP = ("eps", "max_iter", "select", "final_solver")


def _run_loop(
    learner: Any, batch: Batch, settings: dict[str, Any], out: Path, fresh: bool, progress: bool
) -> Any:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    # eps and max_iter only decide where the loop stops, the rule only picks afterwards:
    # a run may be resumed further, or with another rule
    digest = settings_digest(
        batch,
        {k: v for k, v in settings.items() if k not in _NOT_IN_LOOP},
    )
    checkpoint = Checkpoint(out, digest, batch.phi.n_features)
    if fresh:
        checkpoint.discard()
    saved = checkpoint.load()
    if saved is None:
        fail(
            f"--out {out}: holds a learn run of other data or settings ({CHECKPOINT}); use "
            "another folder, or --fresh to start over there"
        )
    if saved:
        console.print(f"resuming: {len(saved) - 1} iterations done in {out}", highlight=False)
    replay = Replay(
        learner.estimator, learner.solver, saved, on_diverge=lambda n: checkpoint.truncate(n + 1)
    )
    learner.estimator = learner.solver = replay
    columns = [
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("error {task.fields[error]}  t {task.fields[t]}"),
    ]
    with Progress(*columns, console=console, disable=not progress, transient=False) as bar:
        task = bar.add_task("iterations", total=learner.max_iter + 1, error="-", t="-")

        def on_record(record: Any) -> None:
            if record.iteration >= len(checkpoint.records):
                checkpoint.add(record)
            t = "-" if np.isnan(record.t) else f"{record.t:.4g}"
            bar.update(task, advance=1, error=f"{record.estimated_error:.4g}", t=t)

        try:
            learner.fit(batch.expert, callback=on_record)
        except KeyboardInterrupt:
            bar.stop()
            done = len(checkpoint.records) - 1
            console.print(
                f"interrupted: {max(done, 0)} iterations kept in {out}; run the same command "
                "again to resume"
            )
            raise typer.Exit(130) from None
        bar.update(task, total=len(learner.result_.records), completed=len(learner.result_.records))
    return learner.result_


def _write_outputs(
    learner: Any,
    result: Any,
    batch: Batch,
    settings: dict[str, Any],
    expert: str,
    others: list[str],
    out: Path,
    warnings: list[str],
) -> None:
    from ..policies.serialize import save_policy, save_reward

    save_policy(learner.policy_, out / "policy")
    reward = getattr(learner, "reward_", None)
    if reward is not None:
        save_reward(reward, out / "reward")
    summary: dict[str, Any] = {
        "expert_file": expert,
        "other_files": list(others),
        "n_expert_transitions": len(batch.expert),
        "n_transitions": len(batch.pool),
        "n_actions": batch.n_actions,
        "features": batch.phi.describe(),
        **settings,
        "warnings": warnings,
    }
    if reward is None:  # an earlier run's reward would pass for this policy's
        arrays = re.compile(r"reward\.[0-9a-f]{16}\.npz")
        for stale in [out / "reward.json", *out.glob("reward.*.npz")]:
            if stale.name == "reward.json" or arrays.fullmatch(stale.name):
                stale.unlink(missing_ok=True)
        summary["reward"] = None
        summary["note"] = (
            f"{settings['algorithm']} learns a policy only: there is no reward (no reward.json)"
        )
    if result is None:
        _write_json(out / "summary.json", summary)
        written = "policy.json, reward.json" if reward is not None else "policy.json (no reward)"
        console.print(f"wrote {out}/{written}, summary.json", highlight=False)
        return
    rule = result.selected or "estimate"
    chosen = result.picks.get(rule, result.best_by_estimate.iteration)
    mixture = result.mixture()
    save_policy(mixture, out / "mixture")
    why = _RULE_WHY.get(rule, rule)
    summary.update(
        {
            "converged": result.converged,
            "final_t": result.final_t,
            "mu_expert": result.mu_expert.tolist(),
            "chosen_iteration": chosen,
            "chosen_by": rule,
            "picks": result.picks,
            "pick_errors": result.pick_errors,
            "mixture_weights": mixture.weights.tolist(),
            "iterations": [
                {
                    "iteration": r.iteration,
                    "policy_file": f"policies/iter-{r.iteration:03d}.json",
                    "t": None if np.isnan(r.t) else r.t,
                    "estimated_error": r.estimated_error,
                    "theta": _list(r.theta),
                }
                for r in result.records
            ],
        }
    )
    _write_json(out / "summary.json", summary)
    n_iter = len(result.records) - 1
    others = ", ".join(f"{k} {v}" for k, v in sorted(result.picks.items()) if k != rule)
    console.print(
        f"chosen: iteration {chosen} of {n_iter}, by the rule '{rule}' ({why}); the other "
        f"rules pick: {others or 'none'}. Measure it with lstdmu evaluate {out}/policy.json ENV",
        highlight=False,
    )
    if result.converged:
        console.print(
            f"converged: t = {result.final_t:.4g} <= eps {settings['eps']:g} x ||mu_E|| "
            f"= {result.threshold:.4g}"
        )
    else:
        console.print(
            f"[yellow]not converged:[/yellow] t = {result.final_t:.4g} > eps {settings['eps']:g} "
            f"x ||mu_E|| = {result.threshold:.4g} after {n_iter} iterations "
            "(raise --max-iter or --eps)",
            highlight=False,
        )
    console.print(
        f"wrote {out}/policy.json, reward.json, mixture.json, summary.json and "
        f"policies/ ({len(result.records)} policies)",
        highlight=False,
    )
