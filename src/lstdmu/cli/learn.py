"""``lstdmu learn``: apprenticeship learning from a user's own batch of transitions.

Reads the expert's file and any ``--other`` files (every format :func:`lstdmu.io.load`
reads), builds the features from ``--features``, says what the run will cost and
whether the discount suits the data, and runs the chosen algorithm with a progress bar
through :func:`lstdmu.irl.checkpoint.fit_resumable`, which owns the output folder
(:mod:`lstdmu.irl.output`): every finished step is saved at once, and a run stopped by
Ctrl-C resumes when the same command is run again. This module parses and prints:
every option is checked before any work, and every algorithm's options pass through
``from_problem(**options)`` (``--option KEY=VALUE``).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from ..features.spec import SPEC_HELP
from . import app
from ._common import (
    console,
    describe_os_error,
    fail,
    import_modules,
    make_env,
    parse_options,
    step_progress,
    warn,
)

SLOW_FEATURES = 1000  # state-action features above which an LSPI iteration takes seconds
HORIZON_SHARE = 0.25  # warn when 1/(1-gamma) is below this share of the median episode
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
# The cost advice fits the data type: on integer states there is no grid to coarsen, and
# what helps is another algorithm or solver (measured on Taxi); on vector states a
# coarser grid (measured on MountainCar).
TABULAR_COST_MEASURED = (
    "measured, benchmarks/NEWCOMER.md: Taxi-v4, tabular, 500 states x 6 actions, 50 expert "
    "and 100 random episodes: the default abbeel-ng with LSPI 56% deliveries in 203 CPU s, "
    "--solver kernel 71% in 51 CPU s, --algorithm scirl 98% in 8 CPU s"
)
VECTOR_COST_MEASURED = (
    "measured, docs/cli.md: MountainCar-v0 at gamma 0.99, rbf:5 (26 features per action) "
    "reaches the goal in 100% of the episodes, as rbf:7 (50) does"
)
# No ridge was measured to help where the ridge dominates (a smaller one did no better
# where measured), so the advice names how to choose it, not a value.
RIDGE_ADVICE = (
    "lstdmu learn: no --ridge value is measured to help here (measured, "
    "benchmarks/NEWCOMER.md: Taxi-v4, ridge 0.01 against the default 0.1: with LSPI 63% "
    "deliveries (mean -488) against 56% (-370), within the noise of 100 episodes; with "
    "--solver kernel 56% against 71%; docs/cli.md: MountainCar-v0 rbf:7 gamma 0.99, the "
    "first policy fails at ridge 0.01 and reaches the goal at 0.1 and 1): choose it by "
    "cross-validation on held-out expert episodes with --auto (abbeel-ng; ridges 0.1 and "
    "1; one loop per candidate and fold, so as costly as that many runs)"
)
# The cloning check (after a fit on vector states, not under --auto): behaviour
# cloning's held-out agreement minus the handed-over policy's in-sample agreement, above
# which `try --auto` is advised; chosen on benchmarks/AUTO21.md's 90 batches
# (benchmarks/CLONING_ADVICE.md).
CLONING_MARGIN = 0.05
AUTO_MEASURED = (
    "measured, benchmarks/AUTO21.md and AUTO21B.md, 10 seeds at 1 / 5 / 10 expert episodes, "
    "--auto against the default: CartPole-v1 499 / 499 / 500 against 216 / 311 / 363, "
    "Acrobot-v1 -90 / -91 / -86 against -201 / -182 / -165, but MountainCar-v0 -151 / -122 / "
    "-119 against -126 / -119 / -115, where the learnt rewards beat the expert by acting "
    "unlike it; the margin {margin:g}: benchmarks/CLONING_ADVICE.md"
)
_RULE_WHY = {
    "agreement": "the policy that acts as the expert on most of the expert's transitions",
    "estimate": "the lowest estimated error ||mu_hat_j - mu_hat_E||",
    "first": "the first policy after pi^(0)",
    "ope": "the averager's mu closest to mu_E",
    "mixture": "Abbeel & Ng's mixture; the iteration is its heaviest component",
}
#: The default ridge with the pendulum basis (``--features pendulum``): the 30 overlapping
#: Gaussians' action-telling directions carry little of the Gram's mass on a few hundred
#: transitions, and the absolute 0.1 flips LSPI's greedy actions there.
PENDULUM_RIDGE = 0.003
PENDULUM_RIDGE_MEASURED = (
    "measured, benchmarks/PENDULUM21.md, 10 seeds, 100 expert steps: the pendulum balanced "
    "3000 steps on 100% / 100% of the seeds at N = 500 / 1000 random transitions with ridge "
    "0.003 against 40% / 40% with 0.1, 100% at N = 3000 with 10-100 expert steps"
)
METHODS = ("projection", "max_margin")
#: Options of ``learn`` that are shorthands for an algorithm's own options: honoured
#: where the algorithm's ``from_problem`` names them, refused elsewhere.
SHORTHANDS = ("method", "eps", "max_iter", "estimator", "select")
#: Options of the batch problem (its LSTD systems and MDP solver): refused for a learner
#: that solves no MDP (``solves_mdp = False``: behaviour cloning).
PROBLEM_OPTIONS = {"gamma": 0.9, "ridge": 0.1, "lspi_eps": 0.1, "lspi_max_iter": 20,
                   "solver": "lspi"}  # fmt: skip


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


def integer_states(batch: Batch) -> bool:
    """Whether the states are integers (tabular data: Taxi, FrozenLake, GridWorld)."""
    obs = np.asarray(batch.pool.observations)
    return obs.dtype.kind in "iu" and obs.ndim == 1


def cost_advice(batch: Batch, algorithm: str, solver: str) -> str:
    """What makes a run of many state-action features cheaper, for this data type, with
    the measurement it rests on."""
    if not integer_states(batch):
        return (
            "fewer features (a coarser rbf:K or fourier:ORDER) make it much faster "
            f"({VECTOR_COST_MEASURED})"
        )
    if algorithm == "scirl":
        return f"scirl solves one MDP, not one per iteration ({TABULAR_COST_MEASURED})"
    if algorithm == "abbeel-ng" and solver == "lspi":
        return (
            "integer states have no coarser grid; try --algorithm scirl (one MDP solve, not "
            "one per iteration), or, within abbeel-ng, --solver kernel (the batch as a finite "
            f"MDP) ({TABULAR_COST_MEASURED})"
        )
    return f"integer states have no coarser grid; try --algorithm scirl ({TABULAR_COST_MEASURED})"


def plan(
    batch: Batch, gamma: float, algorithm: str = "abbeel-ng", solver: str = "lspi"
) -> tuple[list[str], list[str]]:
    """What the run will do and cost (lines to print), and warnings; the advice fits the
    data type (:func:`cost_advice`) and the algorithm and solver chosen."""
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
            f"(about {gflop:.3g} GFlop) and solves a {q} x {q} system; "
            + cost_advice(batch, algorithm, solver)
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
        str | None,
        typer.Option(
            help="An algorithm of lstdmu.irl.ALGORITHMS (bc: behaviour cloning on the "
            "features, a policy.json and no reward); default abbeel-ng, or with --auto and "
            "no --algorithm, --auto chooses among abbeel-ng, scirl, csi, csi-classifier and bc."
        ),
    ] = None,
    option: Annotated[
        list[str] | None,
        typer.Option(
            help="An option of the algorithm, KEY=VALUE (repeatable; VALUE a JSON number, "
            "true, false, null, or text), passed to its from_problem: e.g. --option n_iter=50 "
            "for mwal. An unknown KEY is refused with the algorithm's options."
        ),
    ] = None,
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
    gamma: Annotated[float | None, typer.Option(help="Discount (default 0.9).")] = None,
    ridge: Annotated[
        float | None, typer.Option(
            help="Ridge of every LSTD system (default 0.1; 0.003 with --features pendulum, "
            "measured: benchmarks/PENDULUM21.md)."
        )
    ] = None,
    method: Annotated[
        str | None,
        typer.Option(
            help="abbeel-ng: projection or max_margin (default: projection; max_margin for "
            "tabular features with --max-iter below 20)."
        ),
    ] = None,
    eps: Annotated[
        float | None,
        typer.Option(help="abbeel-ng: stop when t <= eps * ||mu_E|| (relative) (default 0.1)."),
    ] = None,
    max_iter: Annotated[
        int | None, typer.Option(help="abbeel-ng: at most this many policies (default 40).")
    ] = None,
    solver: Annotated[
        str | None,
        typer.Option(
            help="MDP solver of every intermediate problem: lspi (the paper's, the default), fqi "
            "(fitted Q-iteration with extra trees: better policies, minutes per solve), kernel "
            "(the batch as a finite MDP: exact on tabular data), or one registered by an "
            "--import module."
        ),
    ] = None,
    lspi_eps: Annotated[float | None, typer.Option(help="LSPI threshold (default 0.1).")] = None,
    lspi_max_iter: Annotated[
        int | None, typer.Option(help="LSPI iteration cap (default 20).")
    ] = None,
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
            "user's other map is kept), --gamma, --ridge, the estimator and the rule, and the "
            "algorithm (abbeel-ng, scirl, csi, csi's classifier policy, bc; only the variants "
            "of --algorithm if given) by cross-validation on held-out expert episodes (no "
            "simulator); the candidates tried are printed and saved in summary.json "
            "(auto_search)."
        ),
    ] = False,
    auto_seed: Annotated[int, typer.Option(help="Seed of --auto's folds.")] = 0,
    import_: Annotated[
        list[str] | None,
        typer.Option(
            "--import",
            metavar="MODULE",
            help="Import MODULE first (from the current folder or the environment), so the "
            "algorithms, estimators, selection rules and feature maps it registers are known "
            "by name; repeatable.",
        ),
    ] = None,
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
    from ..errors import LstdmuError
    from ..irl import ALGORITHMS, ESTIMATORS, SELECTION_RULES
    from ..irl.output import OutputFolder
    from ..irl.solvers import batch_solvers

    import_modules(import_)  # the user's registered types, before any name is checked
    _check_numbers(
        gamma=gamma,
        ridge=ridge,
        eps=eps,
        max_iter=max_iter,
        lspi_eps=lspi_eps,
        lspi_max_iter=lspi_max_iter,
        n_actions=n_actions,
    )
    known = dict(ALGORITHMS)
    algorithm_given = algorithm is not None
    algorithm = "abbeel-ng" if algorithm is None else algorithm
    if algorithm not in known:
        fail(
            f"--algorithm: expected one of {sorted(known)}, got {algorithm!r} (an algorithm of "
            "one's own is known once --import MODULE names the module that registers it)"
        )
    if estimator is not None and estimator not in ESTIMATORS:
        fail(f"--estimator: expected one of {sorted(ESTIMATORS)}, got {estimator!r}")
    if select is not None and select not in SELECTION_RULES:
        fail(f"--select: expected one of {sorted(SELECTION_RULES)}, got {select!r}")
    if method is not None and method not in METHODS:
        fail(f"--method: expected one of {list(METHODS)}, got {method!r}")
    if solver is not None and solver not in batch_solvers():  # a user's too (--import)
        fail(f"--solver: expected one of {batch_solvers()}, got {solver!r}")
    given = {
        "gamma": gamma, "ridge": ridge, "lspi_eps": lspi_eps, "lspi_max_iter": lspi_max_iter,
        "solver": solver, "method": method, "eps": eps, "max_iter": max_iter,
        "estimator": estimator, "select": select,
    }  # fmt: skip
    cls = known[algorithm]
    user_options = parse_options(list(option or []))
    searched = _check_auto(auto, algorithm if algorithm_given else None, given, user_options)
    settings, options = resolve_options(algorithm, cls, given, user_options, known)
    # the pendulum basis' measured default (under --auto the search chooses the ridge)
    pendulum_ridge = features == "pendulum" and ridge is None and "ridge" in settings and not auto
    if pendulum_ridge:
        settings["ridge"] = PENDULUM_RIDGE
    folder = OutputFolder(out)
    try:
        folder.check()
    except LstdmuError as exc:
        fail(f"--out: {exc}")
    if auto:
        settings["auto_seed"] = auto_seed
        settings["auto_algorithms"] = searched
    # the cloning check is off at the pendulum's ridge: --auto's pick there (bc, 80% / 80%)
    # is worse than the default's 100% / 100% (benchmarks/PENDULUM21.md)
    check = None if auto or pendulum_ridge else (auto_seed, algorithm_given)
    if pendulum_ridge:
        console.print(f"ridge {PENDULUM_RIDGE:g}: the pendulum basis' default "
                      f"({PENDULUM_RIDGE_MEASURED})", highlight=False)  # fmt: skip
    try:
        with folder.held("learn", settings, notify=_warn), ridge_advice():
            _learn(
                expert,
                list(other or []),
                features,
                env,
                n_actions,
                settings,
                options,
                out,
                fresh,
                progress,
                (given, user_options),
                check,
            )
    except LstdmuError as exc:
        fail(exc)
    except OSError as exc:
        fail(describe_os_error(exc, out))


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


@contextlib.contextmanager
def ridge_advice() -> Iterator[None]:
    """The ridge warning of the LSTD systems (``RidgeDominatesWarning``), shown with what
    ``learn`` can advise: :data:`RIDGE_ADVICE`."""
    import warnings

    from ..errors import RidgeDominatesWarning

    previous = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):  # noqa: ANN001
        if issubclass(category, RidgeDominatesWarning):
            message = f"{message}. {RIDGE_ADVICE}"
        previous(message, category, filename, lineno, file, line)

    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = previous


# ------------------------------------------------------------------ options
def _shorthands(cls: type) -> set[str]:
    """The shorthands the algorithm takes: those its ``from_problem`` names itself."""
    import inspect

    from_problem = getattr(cls, "from_problem", None)
    if from_problem is None:
        return set()
    return set(SHORTHANDS) & set(inspect.signature(from_problem).parameters)


def resolve_options(
    algorithm: str, cls: type, given: dict[str, Any], options: dict[str, Any], known: dict
) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(settings, learner options)``: the shorthands and problem options given, checked
    against what the algorithm takes; ``--option``'s keys against its options."""
    from ..errors import DataError
    from ..irl.base import algorithm_options, check_algorithm_options, solves_mdp

    allowed = algorithm_options(cls)
    takes = _shorthands(cls)
    refused = [name for name in SHORTHANDS if given.get(name) is not None and name not in takes]
    if refused:
        pair = {"estimator", "select"}  # refused together where neither is taken
        if set(refused) <= pair and not pair & takes:
            refused = [n for n in SHORTHANDS if n in pair]
        label = " and ".join(f"--{n.replace('_', '-')}" for n in refused)
        takers = [n for n, c in known.items() if set(refused) <= _shorthands(c)]
        own = [n for n in refused if n in allowed]  # an option of its own of that name
        hint = "".join(f" ({algorithm}'s own {n}: --option {n}=VALUE)" for n in own)
        fail(
            f"{label}: expected --algorithm {' or '.join(takers) or '(none)'}, got "
            f"{algorithm!r}{hint}"
        )
    solves = solves_mdp(cls)
    problem_given = [n for n in PROBLEM_OPTIONS if given.get(n) is not None]
    if not solves and problem_given:
        names = ", ".join(f"--{n.replace('_', '-')}" for n in problem_given)
        fail(
            f"{names}: expected no options of the MDP ({algorithm} solves none: it learns from "
            f"the expert's actions; its options: {sorted(allowed)}), got {names}"
        )
    unknown = [key for key in options if key not in allowed]
    if unknown:
        fail(
            f"--option {unknown[0]}: expected one of {algorithm}'s options {sorted(allowed)}, "
            f"got {unknown[0]!r}"
        )
    try:
        check_algorithm_options(algorithm, cls, options)  # the values' types, before any work
    except DataError as exc:
        fail(f"--option: {exc}")
    for key in options:
        if key in takes and given.get(key) is not None:
            fail(f"--option {key}: expected once, got it and --{key.replace('_', '-')}")
    settings: dict[str, Any] = {"algorithm": algorithm}
    if solves:
        settings.update({n: PROBLEM_OPTIONS[n] if given.get(n) is None else given[n]
                         for n in PROBLEM_OPTIONS})  # fmt: skip
    learner_options = dict(options)
    for name in SHORTHANDS:
        if name in takes:
            value = given.get(name)
            settings[name] = allowed.get(name) if value is None else value
            if value is not None:
                learner_options[name] = value
    if options:
        settings["options"] = dict(options)
    return settings, learner_options


# ------------------------------------------------------------------ the run
def _learn(
    expert: str,
    others: list[str],
    features: str,
    env: str | None,
    n_actions: int | None,
    settings: dict[str, Any],
    options: dict[str, Any],
    out: Path,
    fresh: bool,
    progress: bool,
    asked: tuple[dict[str, Any], dict[str, Any]] = ({}, {}),
    check: tuple[int, bool] | None = None,
) -> None:
    """The run itself, with ``out`` held (``asked``: the options given and --option's,
    which --auto's winner takes where they apply; ``check``: the folds' seed of the
    cloning check and whether --algorithm was given, None for no check)."""
    from ..irl import ALGORITHMS, BatchProblem
    from ..irl.base import learner_from_problem
    from ..irl.output import estimator_name, learner_options

    auto = "auto_seed" in settings
    batch = load_batch(expert, others, None if auto else features, env, n_actions)
    search = _auto(batch, features, settings, progress, asked[0]) if auto else None
    if search is not None:
        settings, options = winner_settings(search["best"], settings, *asked,
                                            search.get("fit_settings"))  # fmt: skip
    cls = ALGORITHMS[settings["algorithm"]]
    solves = "gamma" in settings
    lines, warnings = plan(
        batch, settings.get("gamma", 0.9), settings["algorithm"], settings.get("solver", "lspi")
    )
    if not solves:  # no LSTD system, no discount: the data and features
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
        gamma=settings.get("gamma", 0.9),
        ridge=settings.get("ridge", 0.1),
        lspi_eps=settings.get("lspi_eps", 0.1),
        lspi_max_iter=settings.get("lspi_max_iter", 20),
        solver=settings.get("solver", "lspi"),
    )
    try:
        learner = learner_from_problem(cls, problem, **options)
    except (TypeError, ValueError) as exc:  # an option of a value the learner cannot take
        fail(f"--option: {settings['algorithm']} refused its options ({exc})")
    if "estimator" in settings and hasattr(learner, "estimator"):
        settings["estimator"] = estimator_name(learner.estimator)  # the default resolved
    if "method" in settings and hasattr(learner, "method"):
        settings["method"] = learner.method  # the default resolved (by the features)
    described = learner_options(learner)
    if search is not None:
        settings["auto_search"] = search

    def summary(fitted: Any) -> dict[str, Any]:
        from ..irl.output import fitted_scalars

        result = getattr(fitted, "result_", None)
        selected = getattr(result, "selected", None)
        if selected is not None and "select" in settings:
            settings["select"] = described["select"] = selected  # the default resolved
        settings["algorithm_options"] = {**described, **fitted_scalars(fitted)}
        if check is not None and settings["algorithm"] != "bc" and not integer_states(batch):
            found = cloning_check(batch, fitted, check[0])
            settings["cloning_check"] = found
            text = cloning_advice(found, check[1])
            if text is not None:
                late.append(text)
        return {
            "expert_file": expert,
            "other_files": list(others),
            "n_expert_transitions": len(batch.expert),
            "n_transitions": len(batch.pool),
            "n_actions": batch.n_actions,
            "features": batch.phi.describe(),
            **settings,
            "warnings": warnings + late,
        }

    late: list[str] = []  # the cloning advice, measured after the fit
    _fit(learner, problem, settings, summary, out, fresh, progress)
    _report(learner, settings, out)
    for w in late:
        warn(w)


def _fit(learner, problem, settings, summary, out: Path, fresh: bool, progress: bool) -> None:
    """The resumable fit (:class:`lstdmu.irl.checkpoint.ResumableFit`) with a progress bar."""
    from ..irl.checkpoint import ResumableFit

    # what the run found (auto_search holds timings) is no part of its identity
    digest_settings = {
        k: v for k, v in settings.items() if k not in ("algorithm_options", "auto_search")
    }
    fit = ResumableFit(learner, problem, out, settings=digest_settings, fresh=fresh)
    with step_progress(settings["algorithm"], progress) as (bar, task, on_step):

        def on_resume(n: int) -> None:
            console.print(f"resuming: {n} iterations done in {out}", highlight=False)

        try:
            fit.run(summary=summary, on_resume=on_resume, on_step=on_step, notify=_warn)
        except KeyboardInterrupt:
            bar.stop()
            console.print(
                f"interrupted: {fit.done} iterations kept in {out}; run the same command "
                "again to resume"
            )
            raise typer.Exit(130) from None
        bar.update(task, total=fit.steps, completed=fit.steps)


def _report(learner: Any, settings: dict[str, Any], out: Path) -> None:
    """What the fit found, in words."""
    from ..irl.abbeel_ng import ApprenticeshipResult

    result = getattr(learner, "result_", None)
    if not isinstance(result, ApprenticeshipResult):
        written = (
            "policy.json, reward.json"
            if getattr(learner, "reward_", None) is not None
            else ("policy.json (no reward)")
        )
        console.print(f"wrote {out}/{written}, summary.json", highlight=False)
        return
    rule = result.selected or "estimate"
    chosen = result.picks.get(rule, result.best_by_estimate.iteration)
    why = _RULE_WHY.get(rule, rule)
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


# ------------------------------------------------------------------ the cloning check
def cloning_check(batch: Batch, fitted: Any, seed: int) -> dict[str, Any]:
    """:func:`lstdmu.irl.tuning.cloning_check` of the fitted policy on ``batch``, with
    the margin it is judged by (summary.json, ``cloning_check``)."""
    from ..irl.tuning import cloning_check as check

    other = batch.pool[len(batch.expert) :] if batch.n_other else None
    found = check(batch.expert, other, batch.phi, batch.n_actions, fitted.policy_,
                  rng=np.random.default_rng(seed))  # fmt: skip
    return {**found, "advise_above": CLONING_MARGIN, "advised": bool(
        found["failed"] is None and found["margin"] > CLONING_MARGIN)}  # fmt: skip


def cloning_advice(found: dict[str, Any], algorithm_given: bool) -> str | None:
    """The warning when cloning explains the expert clearly better (None otherwise);
    ``try --auto`` only where --auto would search bc (no --algorithm given)."""
    if not found["advised"]:
        return None
    how = (
        "try --auto (cross-validation on held-out expert episodes over abbeel-ng, scirl, "
        "csi and bc; it hands over the best, bc's policy where it wins, with no reward.json)"
        if not algorithm_given
        else "--auto without --algorithm would search bc too"
    )
    n = len(found["folds"])
    return (
        f"behaviour cloning explains the expert's actions clearly better than the policy "
        f"written: on this batch cloning agrees with the expert on {found['bc_agreement']:.3f} "
        f"of held-out expert transitions ({n} folds by whole episodes) against "
        f"{found['policy_agreement']:.3f} for the policy written (in-sample, on the very "
        f"transitions it was learnt and picked on, so favoured), a margin of "
        f"{found['margin']:.3f} > {CLONING_MARGIN:g}; {how} ("
        + AUTO_MEASURED.format(margin=CLONING_MARGIN)
        + ")"
    )


# ------------------------------------------------------------------ --auto
def _check_auto(
    auto: bool, algorithm: str | None, given: dict[str, Any], user_options: dict[str, Any]
) -> list[str] | None:
    """The algorithms --auto searches (names of :data:`lstdmu.irl.tuning.ALGORITHMS`):
    all without --algorithm, else the variants of the one given; None without --auto."""
    if not auto:
        return None
    from ..irl.tuning import ALGORITHMS as SEARCHED

    if given.get("estimator") or given.get("select"):
        fail("--auto: chooses the estimator and the rule; expected no --estimator or --select")
    if algorithm is None:
        if user_options:
            fail(
                f"--option {next(iter(user_options))}: expected --algorithm NAME with --option "
                "under --auto (the options are one algorithm's; --auto chooses the algorithm), "
                "got --option without --algorithm"
            )
        return list(SEARCHED)
    found = [name for name, (registered, _) in SEARCHED.items() if registered == algorithm]
    if not found:
        takers = list(dict.fromkeys(registered for registered, _ in SEARCHED.values()))
        fail(
            f"--auto: expected --algorithm {', '.join(takers[:-1])} or {takers[-1]} (or none: "
            f"--auto chooses among them), got {algorithm!r}"
        )
    return found


def winner_settings(
    best: dict[str, Any],
    settings: dict[str, Any],
    given: dict[str, Any],
    user_options: dict[str, Any],
    fit_settings: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(settings, learner options)`` of --auto's winner: its algorithm, discount,
    ridge, estimator, rule and options, with what was given where the winner takes it
    (a shorthand of another algorithm, e.g. --max-iter when bc wins, is dropped).
    ``fit_settings`` (the search's, :attr:`lstdmu.irl.tuning.TuningResult.fit_settings`):
    the LSPI threshold and iterations and abbeel-ng's eps not given are the search's, so
    the winner is refitted as it was scored (``--max-iter`` stays learn's)."""
    from ..irl import ALGORITHMS
    from ..irl.base import solves_mdp

    name = best["registered"]
    cls = ALGORITHMS[name]
    takes = _shorthands(cls)
    kept = {k: v for k, v in given.items() if k not in SHORTHANDS or k in takes}
    searched = fit_settings or {}
    if solves_mdp(cls):
        kept["gamma"] = best["gamma"] if best["gamma"] is not None else kept.get("gamma")
        kept["ridge"] = best["ridge"] if best["ridge"] is not None else kept.get("ridge")
        for key in ("lspi_eps", "lspi_max_iter"):
            if kept.get(key) is None and key in searched:
                kept[key] = searched[key]
        if "eps" in takes and kept.get("eps") is None and "irl_eps" in searched:
            kept["eps"] = searched["irl_eps"]
    else:
        kept = {k: None if k in PROBLEM_OPTIONS else v for k, v in kept.items()}
    if {"estimator", "select"} <= takes:
        kept["estimator"], kept["select"] = best["estimator"], best["select"]
    options = {**best["options"], **user_options}
    out, learner_opts = resolve_options(name, cls, kept, options, dict(ALGORITHMS))
    out.update({k: settings[k] for k in ("auto_seed", "auto_algorithms") if k in settings})
    return out, learner_opts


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


def _num(value: Any) -> str:
    return "-" if value is None else f"{value:g}"


def _reward_note(result: Any) -> str:
    """What reward.json holds after the search (summary.json, auto_search.reward)."""
    best = result.best
    if best["registered"] != "bc":
        return f"reward.json: the winner's ({best['algorithm']}, learnt on all the data)"
    learners = {k: r for k, r in result.best_by_algorithm().items() if k != "bc"}
    if not learners:
        return "none: the winner (bc) learns no reward and no reward-learning candidate scored"
    name, row = max(learners.items(), key=lambda kv: kv[1]["score"])
    return (
        f"none: the winner (bc) learns no reward (no reward.json); the best reward-learning "
        f"candidate was {name} ({row['features']}, gamma {_num(row['gamma'])}; held-out "
        f"agreement {row['agreement']:.3f}): lstdmu learn --algorithm {row['registered']} "
        "--auto gives its reward"
    )


def _auto(
    batch: Batch, spec: str, settings: dict[str, Any], progress: bool,
    given: dict[str, Any] | None = None,
) -> dict[str, Any]:  # fmt: skip
    """Run the search, print its table and set the winner's features into ``batch``;
    returns what summary.json keeps of the search (the winner's settings:
    :func:`winner_settings`). A --gamma or --ridge ``given`` is the only one searched."""
    from rich.progress import Progress
    from rich.table import Table

    from ..features.maps import StateAction
    from ..irl.tuning import tune

    candidates = auto_features(spec, batch)
    given = given or {}
    fixed = {f"{k}s": (given[k],) for k in ("gamma", "ridge") if given.get(k) is not None}
    other = batch.pool[len(batch.expert) :] if batch.n_other else None
    with Progress(console=console, disable=not progress, transient=True) as bar:
        task = bar.add_task("--auto: cross-validation", total=None)
        result = tune(
            batch.expert,
            other,
            candidates,
            batch.n_actions,
            rng=np.random.default_rng(settings["auto_seed"]),
            algorithms=settings.get("auto_algorithms") or ("abbeel-ng",),
            **fixed,
            on_loop=lambda what, n: bar.update(task, completed=n, description=f"--auto: {what}"),
        )
    best = result.best
    table = Table(title=f"--auto: {len(result.table)} candidates, {len(result.folds)} folds")
    for col in ("", "algorithm", "stage", "features", "gamma", "ridge", "estimator", "rule",
                "agreement", "value rank", "score", "s"):  # fmt: skip
        table.add_column(col, justify="right" if col in ("gamma", "ridge", "s") else "left")
    ranked = sorted(result.table, key=lambda r: -np.nan_to_num(r["score"], nan=-np.inf))
    shown = ranked[:12]
    shown += [r for r in result.best_by_algorithm().values() if r not in shown]  # every one's best
    for r in shown:
        table.add_row(
            "*" if r is best else "", r["algorithm"], str(r["stage"]), r["features"],
            _num(r["gamma"]), _num(r["ridge"]), r["estimator"], r["select"],
            f"{r['agreement']:.3f}", f"{r['value_rank']:.2f}", f"{r['score']:.3f}",
            f"{r['seconds']:.1f}",
        )  # fmt: skip
    console.print(table)
    settings_text = ", ".join(
        f"{k} {_num(best[k])}" for k in ("gamma", "ridge") if best[k] is not None
    )
    if best["algorithm"] == "abbeel-ng":
        settings_text += f", {best['estimator']} + {best['select']}"
    console.print(
        f"--auto chose {best['algorithm']} on {best['features']}"
        + (f", {settings_text}" if settings_text else "")
        + f": {result.why()} ({result.seconds:.0f} s; every candidate in summary.json, "
        "auto_search)",
        highlight=False,
    )
    batch.phi = candidates[best["features"]]
    batch.psi_sa = StateAction(batch.phi, batch.n_actions)
    return {
        "best": best,
        "winner": best["algorithm"],
        "why": result.why(),
        "best_by_algorithm": {
            k: {
                "agreement": r["agreement"],
                "value_rank": r["value_rank"],
                "score": r["score"],
                "features": r["features"],
                "gamma": r["gamma"],
            }
            for k, r in result.best_by_algorithm().items()
        },  # fmt: skip
        "reward": _reward_note(result),
        "folds": result.folds,
        "choose": result.choose,
        "top": result.top["algorithm"],
        "fit_settings": result.fit_settings,
        "value_weight": result.value_weight,
        "seconds": result.seconds,
        "table": result.table,
    }
