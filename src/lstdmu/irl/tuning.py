"""Settings chosen without a simulator: cross-validation on held-out expert episodes.

:func:`tune` tries candidate settings of batch apprenticeship learning (features,
discount, ridge, estimator, selection rule; the solver is a named dimension, LSPI
today) and keeps the one whose policies, learnt on some of the expert's episodes,
best explain the episodes held out:

- **agreement**: the share of held-out expert transitions where the picked policy
  takes the expert's action (:func:`lstdmu.irl.action_agreement`);
- **value rank**: under the picked policy's learnt reward ``theta``, the share of the
  run's learnt policies (``pi^(1)``, ...) whose estimated value ``theta . mu_j`` is at
  most the held-out expert's ``theta . mu_E`` (``mu_E`` by
  :func:`lstdmu.irl.trajectory_mu` on the held-out episodes): 1 when the reward says
  the unseen expert is at least as good as everything the run learnt. Scale-free, so
  comparable across features and discounts.

``score = agreement + value_weight * value_rank`` (default weight
``TABULAR_VALUE_WEIGHT``, the value rank first, when every candidate map is tabular,
else ``VALUE_WEIGHT``, agreement alone: each measured the better there); ties go to
the earlier candidate of the grid (smaller features, shorter horizons first). Folds
are whole episodes (:func:`episode_folds`); with one expert episode, its two
contiguous halves. The held-out episodes are removed from
the batch of their fold, so nothing of them is seen while learning (one episode whose
half is the only action of its training part: thirds, :func:`split_fold`).

The grid is coarse first, then pruned (:func:`tune`): stage 1 tries every feature
map and discount at the data type's default estimator and ridge; stage 2 tries the
other estimators and ridges for the ``keep`` best of stage 1 only. One projection
loop per (features, discount, ridge, estimator, solver) and fold gives every rule's
pick at once, so rules cost nothing extra.

**The algorithm is a dimension too** (:data:`ALGORITHMS`, by search name):
``abbeel-ng`` is the grid above; ``scirl``, ``csi`` (its reward re-solved by LSPI),
``csi-classifier`` (CSI with ``policy="classifier"``: its classifier ``pi_C``, optimal
for CSI's reward by construction, no solve) and ``bc`` (behaviour cloning) have no
loop of policies and are tried at stage 1 only (every feature map and discount at
``ridges[0]``; ``bc`` once per feature map, it has no discount). They are scored by
held-out agreement alone; their **value rank is 0** (not NaN): there is no run of
learnt policies to rank the held-out expert against, so they claim nothing there, and
a NaN would make their score NaN and exclude them from every search. With the weight
of vector states (0) agreement alone decides between all algorithms; with the tabular
weight (value rank first) an ``abbeel-ng`` candidate whose reward ranks the unseen
expert above its own policies wins over them, as measured (``benchmarks/AUTO.md``).

**A training part of one action.** With one expert episode a half may hold a single
action (Acrobot: 69 transitions of action 0). A classifier-based candidate (``bc``,
``csi``, ``csi-classifier``) is then scored on that fold as the constant policy of the
action (what any classifier of one class is; CSI's reward then makes it optimal
everywhere), the row saying so in ``constant_folds``; an expert of one action in all
its data still fails (its refit could not be done).

**The choice** (``choose``, :data:`CHOOSERS`). The largest of some thirty noisy held-out
agreements is biased upwards, towards the algorithms with the most rows. Every row gets
``se_to_top``, the paired standard error (:func:`paired_se`, on the same held-out
transitions) of its difference to the top score; ``"one-se"`` (vector states' default)
takes the first algorithm of ``prefer`` whose best row is within ``se_factor`` of them,
then that row; ``"best"`` (tabular's) the top itself. ``benchmarks/AUTO21B.md`` measures
the orders and factors: the default, behaviour cloning whenever it is within 3 standard
errors of the top, meets CartPole's and Acrobot's targets at one expert episode and
loses MountainCar's abbeel-ng wins there (agreement cannot see them).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..data import Transitions, concatenate
from ..errors import DataError
from ..features.maps import RBF, FeatureMap, StateAction, Tabular

__all__ = [
    "ALGORITHMS",
    "CHOOSERS",
    "LOOP",
    "RULES",
    "SIMPLEST_FIRST",
    "SOLVERS",
    "TABULAR_RULES",
    "TABULAR_VALUE_WEIGHT",
    "VALUE_WEIGHT",
    "VECTOR_PREFER",
    "VECTOR_SE_FACTOR",
    "Candidate",
    "TuningResult",
    "cloning_check",
    "episode_folds",
    "fit_candidate",
    "paired_se",
    "rbf_candidates",
    "split_fold",
    "tune",
]

# the value rank's weight per data type (benchmarks/AUTO.md): on the GridWorld, where
# several actions are optimal, agreement misleads and the value rank first gets 0.396 /
# 0.320 (5 / 10 expert episodes, 10 seeds) against 0.360 / 0.250 at weight 0.25; on
# CartPole the value rank misleads and agreement alone gets 180 / 259 / 360 (1 / 5 / 10
# episodes, 3 seeds) against 138 / 203 / 218
VALUE_WEIGHT = 0.0  # vector states: agreement alone
TABULAR_VALUE_WEIGHT = 100.0  # tabular features: the value rank first, agreement breaks ties
TABULAR_CHOOSE = "best"  # tabular: the value rank's winner, as measured (benchmarks/AUTO.md)
VECTOR_CHOOSE = "one-se"  # vector states: benchmarks/AUTO21B.md
# vector states, measured (benchmarks/AUTO21B.md, 10 seeds at 1 expert episode): bc when
# within 3 paired SEs of the top gets CartPole 499.3 / Acrobot -90.2 / MountainCar -150.6
# against the top's 485.3 / -157.2 / -129.7; at 5 and 10 episodes bc is the top anyway
VECTOR_PREFER = ("bc",)
VECTOR_SE_FACTOR = 3.0
RULES = ("first", "estimate", "agreement")  # the rules computed from the loop alone
# tabular features: the loop's own estimate only (TABULAR_SELECT). With the max-margin
# step every pick's reward ranks the held-out expert high, the value ranks tie and
# agreement decides, which picks `agreement` or `first` rows that fail on the GridWorld
# (benchmarks/GRID21.md: 0.281 / 0.287 at 5 / 10 expert episodes with all three, 0.39-0.40
# with this one)
TABULAR_RULES = ("estimate",)
SOLVERS = ("lspi",)  # by name; another solver of irl.solvers joins here
LOOP = "abbeel-ng"  # the algorithm of the grid of estimators, rules and ridges
#: Algorithms of the search: its name -> (registered algorithm, the options it is built
#: with); all but LOOP are scored by held-out agreement only (module doc).
ALGORITHMS: dict[str, tuple[str, dict[str, Any]]] = {
    LOOP: ("abbeel-ng", {}),
    "scirl": ("scirl", {}),
    "csi": ("csi", {}),
    "csi-classifier": ("csi", {"policy": "classifier"}),
    "bc": ("bc", {}),
}
NOT_APPLICABLE = "-"  # the estimator or rule of an algorithm without them
CLASSIFIERS = ("bc", "csi")  # registered algorithms fitted as a classifier of the actions
HITS = "_hits"  # a row's per-transition held-out hits while searching (not in the table)
#: How the winner is chosen from the table (``tune(choose=...)``): ``"best"`` the highest
#: score; ``"one-se"`` the first algorithm of ``prefer`` whose best row scores within
#: ``se_factor`` paired standard errors (:func:`paired_se`) of the highest score.
CHOOSERS = ("best", "one-se")
#: fewest degrees of freedom first (a classifier of the actions; CSI's classifier; CSI's
#: re-solved reward; SCIRL; the projection loop's grid): measured, not the default
#: (csi-classifier second lost Acrobot at 1 episode, benchmarks/AUTO21B.md)
SIMPLEST_FIRST = ("bc", "csi-classifier", "csi", "scirl", LOOP)


@dataclass(frozen=True)
class Candidate:
    """One setting: feature map name (a key of the feature candidates), discount, ridge,
    estimator, selection rule, solver and algorithm (a key of :data:`ALGORITHMS`), all by
    name. ``gamma`` and ``ridge`` are None where the algorithm has none (``bc``);
    ``estimator`` and ``select`` :data:`NOT_APPLICABLE` where it has none."""

    features: str
    gamma: float | None
    ridge: float | None
    estimator: str
    select: str
    solver: str = "lspi"
    algorithm: str = LOOP

    @property
    def registered(self) -> str:
        """The algorithm's registered name (``lstdmu.irl.ALGORITHMS``)."""
        return ALGORITHMS[self.algorithm][0]

    @property
    def options(self) -> dict[str, Any]:
        """The options the algorithm is built with (``from_problem(problem, **options)``)."""
        return dict(ALGORITHMS[self.algorithm][1])

    def loop_key(self) -> tuple[str, float, float, str, str]:
        """What one projection loop depends on (the rule only picks afterwards)."""
        return (self.features, self.gamma, self.ridge, self.estimator, self.solver)

    def as_dict(self) -> dict[str, Any]:
        return {
            "features": self.features,
            "gamma": self.gamma,
            "ridge": self.ridge,
            "estimator": self.estimator,
            "select": self.select,
            "solver": self.solver,
            "algorithm": self.algorithm,
            "registered": self.registered,
            "options": self.options,
        }


@dataclass
class TuningResult:
    """``table``: one row per candidate (settings, per-fold and mean scores, stage,
    seconds of its loops); ``best``: the winning row; ``folds``: the held-out expert
    episodes of each fold (episode indices; one episode: ``"first half"``, ``"second
    half"``); ``value_weight``; ``seconds``: the whole search."""

    table: list[dict[str, Any]]
    best: dict[str, Any]
    folds: list[Any]
    value_weight: float
    seconds: float
    candidate: Candidate = field(repr=False, default=None)  # type: ignore[assignment]
    #: the rule that chose ``best`` (:data:`CHOOSERS`), its order and factor
    choose: str = "best"
    prefer: tuple[str, ...] = ("bc",)
    se_factor: float = 3.0
    #: the highest-scoring row (``best`` itself under ``choose="best"``)
    top: dict[str, Any] = field(repr=False, default=None)  # type: ignore[assignment]
    #: the search's IRL and LSPI settings, which :meth:`refit` uses
    fit_settings: dict[str, Any] = field(default_factory=dict)

    def refit(self, expert: Transitions, other: Transitions | None,
              features: Mapping[str, FeatureMap], n_actions: int, *,
              candidate: Candidate | None = None, **overrides: Any) -> Any:  # fmt: skip
        """The winner (or ``candidate``) fitted on all the data with the search's IRL and
        LSPI settings (``overrides`` replace some, e.g. ``irl_max_iter``):
        :func:`fit_candidate`."""
        c = self.candidate if candidate is None else candidate
        return fit_candidate(c, expert, other, features[c.features], n_actions,
                             **{**self.fit_settings, **overrides})  # fmt: skip

    def winner_by(self, value_weight: float) -> dict[str, Any]:
        """The row that would win with another weight of the value rank (measurement)."""
        return _best(self.table, value_weight)

    def why(self) -> str:
        """One sentence: why the winner won (against the best of every other algorithm)."""
        b = self.best
        others = [r for r in self.table if r is not b]
        runner = max(others, key=lambda r: np.nan_to_num(r["score"], nan=-np.inf), default=None)
        text = (
            f"{b.get('algorithm', LOOP)}: held-out agreement {b['agreement']:.3f} and value "
            f"rank {b['value_rank']:.2f} (score {b['score']:.3f} = agreement + "
            f"{self.value_weight:g} x value rank) over {len(self.folds)} folds"
        )
        if runner is not None:
            text += f"; the runner-up scored {runner['score']:.3f}"
        top = self.top
        if self.choose == "one-se" and top is not None and top is not b:
            text += (
                f"; chosen over the highest score ({top.get('algorithm', LOOP)}, "
                f"{top['score']:.3f}) as the first of {', '.join(self.prefer)} within "
                f"{self.se_factor:g} standard error ({b.get('se_to_top', float('nan')):.3f})"
            )
        rivals = []
        for name, best in self.best_by_algorithm().items():
            if name != b.get("algorithm", LOOP):
                rivals.append(f"{name} {best['agreement']:.3f}")
        if rivals:
            text += "; the best held-out agreement of the others: " + ", ".join(rivals)
        return text

    def best_by_algorithm(self) -> dict[str, dict[str, Any]]:
        """Each algorithm's best row by the search's score (algorithms whose every row
        failed are left out)."""
        out: dict[str, dict[str, Any]] = {}
        for name in dict.fromkeys(r.get("algorithm", LOOP) for r in self.table):
            rows = [r for r in self.table if r.get("algorithm", LOOP) == name
                    and np.isfinite(r["score"])]  # fmt: skip
            if rows:
                out[name] = _best(rows, self.value_weight)
        return out


def episode_folds(expert: Transitions, n_folds: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Disjoint folds of the expert's episodes (each a sorted array of episode indices).

    The episodes are shuffled by ``rng`` and dealt round robin into ``min(n_folds,
    n_episodes)`` folds: every episode in exactly one. One episode gives one fold
    ``[0]`` (split into halves by :func:`split_fold`).
    """
    n_ep = int(expert.n_episodes)
    if n_ep < 1:
        raise DataError("expert data: expected at least one episode, got none")
    if int(n_folds) < 2:
        raise DataError(f"n_folds: expected an integer >= 2, got {n_folds!r}")
    if n_ep == 1:
        return [np.array([0])]
    k = min(int(n_folds), n_ep)
    order = rng.permutation(n_ep)
    return [np.sort(order[i::k]) for i in range(k)]


def _whole(t: Transitions) -> Transitions:
    """A slice made a whole episode (its first transition a start)."""
    starts = t.episode_starts.copy()
    starts[0] = True
    return t.replace(episode_starts=starts)


def _all_train_two_actions(pairs: list[tuple[Transitions, Transitions, str]]) -> bool:
    return all(len(np.unique(train.actions)) > 1 for train, _, _ in pairs)


def split_fold(
    expert: Transitions, fold: np.ndarray, n_folds: int
) -> list[tuple[Transitions, Transitions, str]]:
    """``(train, held_out, label)`` pairs for one fold of :func:`episode_folds`.

    Several episodes: one pair, the fold's episodes held out. One episode: two pairs,
    each contiguous half held out in turn; where a half holds the only action of its
    training part but the episode holds more (Acrobot's swing-up ends in one action),
    the fewest contiguous parts, 3 to ``max(3, n_folds)``, that leave every training
    part two actions or more, each held out in turn (``"part 1 of 3"``, ...), if any.
    """
    n = len(expert)
    if expert.n_episodes == 1:
        if n < 4:
            raise DataError(f"expert data: expected at least 4 transitions to split, got {n}")
        h = n // 2
        first, second = _whole(expert[:h]), _whole(expert[h:])
        pairs = [(second, first, "first half"), (first, second, "second half")]
        if len(np.unique(expert.actions)) < 2 or _all_train_two_actions(pairs):
            return pairs
        for k in range(3, max(3, int(n_folds)) + 1):
            if n < 2 * k:
                break
            cuts = [round(i * n / k) for i in range(k + 1)]
            parts = [_whole(expert[cuts[i] : cuts[i + 1]]) for i in range(k)]
            trial = [(concatenate([p for j, p in enumerate(parts) if j != i]), parts[i],
                      f"part {i + 1} of {k}") for i in range(k)]  # fmt: skip
            if _all_train_two_actions(trial):
                return trial
        return pairs
    ep = np.cumsum(expert.episode_starts) - 1
    held = np.isin(ep, fold)
    return [(expert[~held], expert[held], ",".join(str(int(i)) for i in fold))]


def rbf_candidates(
    observations: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    n_actions: int,
    *,
    max_features: int = 300,
    widths: Sequence[float | None] = (None, 0.1),
    max_sizes: int = 2,
    sizes: Sequence[int] = (2, 3, 4, 5, 7),
) -> dict[str, FeatureMap]:
    """Gaussian grids over ``[low, high]``: the ``max_sizes`` largest ``K`` of ``sizes`` whose
    ``(K^d + 1) * n_actions`` state-action features stay within ``max_features``, each
    at every width of ``widths`` (None: the grid spacing, ``1/(K-1)`` of the range, as
    ``rbf:K``; a number: that share of the range). Names ``rbf:K`` and ``rbf:K@w``."""
    del observations
    lo, hi = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    d = lo.shape[0]
    sizes = [k for k in sizes if (k**d + 1) * n_actions <= max_features]
    if not sizes:
        sizes = [2]
    out: dict[str, FeatureMap] = {}
    span = np.where(hi > lo, hi - lo, 1.0)
    for k in sorted(sizes[-max_sizes:]):
        for w in widths:
            if w is None:
                out[f"rbf:{k}"] = RBF.from_bounds(lo, hi, k)
            elif not np.isclose(w, 1.0 / (k - 1)):
                out[f"rbf:{k}@{w:g}"] = RBF.from_bounds(lo, hi, k, sigma=w * span)
    return out


def _quiet(fn: Callable[[], Any]) -> Any:
    from ..errors import RidgeDominatesWarning
    from .estimators import UnboundedEstimateWarning

    with warnings.catch_warnings():  # the off-policy bound warning fires on most loops
        warnings.simplefilter("ignore", UnboundedEstimateWarning)
        warnings.simplefilter("ignore", RuntimeWarning)
        warnings.simplefilter("ignore", RidgeDominatesWarning)
        return fn()


def _learner(
    expert: Transitions,
    data: Transitions,
    phi: FeatureMap,
    n_actions: int,
    c: Candidate,
    *,
    irl_eps: float,
    irl_max_iter: int,
    lspi_eps: float,
    lspi_max_iter: int,
    select: str | None = None,
) -> Any:
    from .abbeel_ng import ApprenticeshipLearner
    from .base import BatchProblem

    if c.solver not in SOLVERS:
        raise DataError(f"solver: expected one of {list(SOLVERS)}, got {c.solver!r}")
    problem = BatchProblem(
        expert=expert,
        data=data,
        phi=phi,
        psi_sa=StateAction(phi, n_actions),
        gamma=c.gamma,
        ridge=c.ridge,
        lspi_eps=lspi_eps,
        lspi_max_iter=lspi_max_iter,
    )
    return ApprenticeshipLearner.from_problem(
        problem,
        eps=irl_eps,
        max_iter=irl_max_iter,
        estimator=c.estimator,
        select=select or "first",
        record_picks=False,  # the rules of RULES are picked by tune (ope's averager is slow)
        verbose=False,  # one candidate of a search
    )


def _problem(expert, data, phi, n_actions, gamma, ridge, lspi_eps, lspi_max_iter) -> Any:
    from .base import BatchProblem

    return BatchProblem(
        expert=expert, data=data, phi=phi, psi_sa=StateAction(phi, n_actions),
        gamma=0.9 if gamma is None else gamma, ridge=0.1 if ridge is None else ridge,
        lspi_eps=lspi_eps, lspi_max_iter=lspi_max_iter,
    )  # fmt: skip


def _other_learner(
    expert: Transitions, data: Transitions, phi: FeatureMap, n_actions: int, c: Candidate,
    *, lspi_eps: float, lspi_max_iter: int,
) -> Any:  # fmt: skip
    """The learner of a candidate without a loop (scirl, csi, bc), unfitted."""
    from . import ALGORITHMS as REGISTERED
    from .base import learner_from_problem

    problem = _problem(expert, data, phi, n_actions, c.gamma, c.ridge, lspi_eps, lspi_max_iter)
    return learner_from_problem(REGISTERED[c.registered], problem, **c.options)


def fit_candidate(
    candidate: Candidate,
    expert: Transitions,
    other: Transitions | None,
    phi: FeatureMap,
    n_actions: int,
    *,
    irl_eps: float = 0.01,
    irl_max_iter: int = 10,
    lspi_eps: float = 0.01,
    lspi_max_iter: int = 30,
) -> Any:
    """The fitted learner of one candidate on all the data (``expert`` + ``other``): an
    :class:`lstdmu.irl.ApprenticeshipLearner` for ``abbeel-ng``, else the candidate's
    algorithm built by its ``from_problem`` with the candidate's options."""
    data = expert if other is None or len(other) == 0 else concatenate([expert, other])
    if candidate.algorithm not in ALGORITHMS:
        raise DataError(f"algorithm: expected one of {list(ALGORITHMS)}, got "
                        f"{candidate.algorithm!r}")  # fmt: skip
    if candidate.algorithm != LOOP:
        other_learner = _other_learner(expert, data, phi, n_actions, candidate,
                                       lspi_eps=lspi_eps, lspi_max_iter=lspi_max_iter)  # fmt: skip
        return _quiet(lambda: other_learner.fit(expert))
    learner = _learner(
        expert, data, phi, n_actions, candidate, irl_eps=irl_eps, irl_max_iter=irl_max_iter,
        lspi_eps=lspi_eps, lspi_max_iter=lspi_max_iter, select=candidate.select,
    )  # fmt: skip
    return _quiet(lambda: learner.fit(expert))


def _hits(policy: Any, held: Transitions) -> np.ndarray:
    """Per held-out transition: 1 where ``policy`` takes the expert's action (its
    probability for a stochastic policy); the weighted mean is
    :func:`lstdmu.irl.action_agreement`'s agreement."""
    from .selection import action_hits

    return action_hits(policy, held)[0]


def _agreement(hits: np.ndarray, held: Transitions) -> float:
    w = held.sample_weights
    total = float(w.sum())
    if total <= 0:
        raise DataError("expert data: expected a positive total weight, got 0")
    return float(w @ hits) / total


def _scores(result: Any, pick: int, held: Transitions, phi: FeatureMap, gamma: float):
    from .estimators import trajectory_mu

    rec = result.records[pick]
    hits = _hits(rec.policy, held)
    agree = _agreement(hits, held)
    if rec.theta is None or len(result.records) < 2:
        return agree, 0.0, hits
    mu_held = trajectory_mu(held, phi, gamma)
    v_held = float(rec.theta @ mu_held)
    values = np.array([float(rec.theta @ r.mu) for r in result.records[1:]])
    return agree, float(np.mean(values <= v_held + 1e-12 * max(1.0, abs(v_held)))), hits


def paired_se(hits_a: Sequence[np.ndarray], hits_b: Sequence[np.ndarray],
              weights: Sequence[np.ndarray]) -> float:  # fmt: skip
    """Standard error of the difference of two candidates' mean held-out agreements
    (means over the folds of each fold's weighted agreement), paired on the same
    held-out transitions: ``sqrt(sum_f var_f(d) * sum(w_f^2) / W_f^2) / K`` with ``d`` the
    per-transition difference of the hits. Transitions of one episode are correlated,
    so this understates the error; it is a scale for "about as good", not a test."""
    total = 0.0
    for a, b, w in zip(hits_a, hits_b, weights, strict=True):
        d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
        w = np.asarray(w, dtype=np.float64)
        sw = float(w.sum())
        if len(d) < 2 or sw <= 0:
            continue
        mean = float(w @ d) / sw
        var = float(w @ (d - mean) ** 2) / sw * len(d) / (len(d) - 1)
        total += var * float(w @ w) / sw**2
    return float(np.sqrt(total)) / max(len(hits_a), 1)


def _best(table: list[dict[str, Any]], value_weight: float) -> dict[str, Any]:
    def key(i: int) -> tuple[float, int]:
        r = table[i]
        s = r["agreement"] + value_weight * r["value_rank"]
        return (s if np.isfinite(s) else -np.inf, -i)

    return table[max(range(len(table)), key=key)]


def tune(
    expert: Transitions,
    other: Transitions | None,
    features: Mapping[str, FeatureMap],
    n_actions: int,
    *,
    rng: np.random.Generator,
    gammas: Sequence[float] = (0.9, 0.99),
    ridges: Sequence[float] = (0.1, 1.0),
    estimators: Sequence[str] | None = None,
    rules: Sequence[str] | None = None,
    solvers: Sequence[str] = SOLVERS,
    algorithms: Sequence[str] = tuple(ALGORITHMS),
    n_folds: int = 3,
    keep: int = 1,
    value_weight: float | None = None,
    irl_eps: float = 0.01,
    irl_max_iter: int = 8,
    lspi_eps: float = 0.01,
    lspi_max_iter: int = 20,
    choose: str | None = None,
    prefer: Sequence[str] | None = None,
    se_factor: float | None = None,
    on_loop: Callable[[str, int], None] | None = None,
) -> TuningResult:
    """Choose the settings by cross-validation on the expert's held-out episodes.

    ``features``: candidate feature maps by name (their order is the tie order).
    ``rules``: default :data:`RULES` (:data:`TABULAR_RULES`, the estimate alone, when
    every map is tabular).
    ``estimators``: default ``["lstd", "averager"]`` (``["lstd"]`` for a
    :class:`Tabular` map: LSTD-mu is then the regularised empirical model); the first is
    stage 1's, as ``ridges[0]``. A loop that fails (e.g. the averager where the data
    lack an action) gives rows of NaN scores with ``failed``, its message. Stage 2
    tries the rest for the ``keep`` best (features, discount, solver) of stage 1.
    ``algorithms``: names of :data:`ALGORITHMS` (default all); those without a loop are
    fitted at stage 1 only, scored by agreement with value rank 0 (module doc), and
    stage 2 refines the ``keep`` best ``abbeel-ng`` loops whatever won stage 1.
    ``choose``: how the winner is taken from the table (:data:`CHOOSERS`; default
    :data:`TABULAR_CHOOSE` when every map is tabular, else :data:`VECTOR_CHOOSE`):
    ``"one-se"`` takes the first algorithm of ``prefer`` (names of :data:`ALGORITHMS`;
    default :data:`VECTOR_PREFER`) whose best row scores within ``se_factor`` (default
    :data:`VECTOR_SE_FACTOR`) paired standard errors of the highest score, then that row,
    else the highest score; every row gets ``se_to_top``.
    ``on_loop(description, n_done)`` is called after every projection loop or other
    fit (a progress bar). Deterministic for a given
    ``rng`` (it only shuffles the episodes into folds; behaviour cloning's own folds
    have a fixed seed).
    """
    from .selection import SelectionContext, get_rule

    if not features:
        raise DataError("features: expected at least one candidate feature map, got none")
    if not gammas or not ridges:
        raise DataError("gammas and ridges: expected at least one value each, got none")
    tabular = all(isinstance(f, Tabular) for f in features.values())
    if rules is None:
        rules = TABULAR_RULES if tabular else RULES
    for r in rules:
        if r not in RULES:
            raise DataError(f"rules: expected names among {list(RULES)}, got {r!r}")
    if not algorithms:
        raise DataError(f"algorithms: expected at least one of {list(ALGORITHMS)}, got none")
    for a in algorithms:
        if a not in ALGORITHMS:
            raise DataError(f"algorithms: expected names among {list(ALGORITHMS)}, got {a!r}")

    def estimators_of(name: str) -> list[str]:
        if estimators is not None:
            return list(estimators)
        return ["lstd"] if isinstance(features[name], Tabular) else ["lstd", "averager"]

    if value_weight is None:
        value_weight = TABULAR_VALUE_WEIGHT if tabular else VALUE_WEIGHT
    if choose is None:
        choose = TABULAR_CHOOSE if tabular else VECTOR_CHOOSE
    if choose not in CHOOSERS:
        raise DataError(f"choose: expected one of {list(CHOOSERS)}, got {choose!r}")
    prefer = VECTOR_PREFER if prefer is None else tuple(prefer)
    se_factor = VECTOR_SE_FACTOR if se_factor is None else se_factor
    for a in prefer:
        if a not in ALGORITHMS:
            raise DataError(f"prefer: expected names among {list(ALGORITHMS)}, got {a!r}")
    if not (np.isfinite(se_factor) and se_factor >= 0):
        raise DataError(f"se_factor: expected a finite number >= 0, got {se_factor!r}")
    t_start = time.perf_counter()
    several_actions = len(np.unique(expert.actions)) > 1
    folds = episode_folds(expert, n_folds, rng)
    splits = [s for f in folds for s in split_fold(expert, f, n_folds)]
    labels = [lab for _, _, lab in splits]
    other = other if other is not None and len(other) > 0 else None
    loops: dict[tuple, list[tuple[Any, Transitions]]] = {}
    seconds: dict[tuple, float] = {}
    stage_of: dict[tuple, int] = {}
    n_done = 0

    def run(key: tuple, stage: int) -> None:
        nonlocal n_done
        if key in loops:
            return
        name, gamma, ridge, est, solver = key
        c = Candidate(name, gamma, ridge, est, "first", solver)
        t0 = time.perf_counter()
        out: list[tuple[Any, Transitions]] | str = []
        try:
            for train, held, _ in splits:
                data = train if other is None else concatenate([train, other])
                learner = _learner(
                    train, data, features[name], n_actions, c, irl_eps=irl_eps,
                    irl_max_iter=irl_max_iter, lspi_eps=lspi_eps, lspi_max_iter=lspi_max_iter,
                )  # fmt: skip
                fitted = _quiet(lambda lr=learner, t=train: lr.fit(t))
                context = SelectionContext(train, fitted.estimator)
                for rule in rules:
                    fitted.result_.picks[rule] = int(get_rule(rule).pick(fitted.result_, context))
                out.append((fitted.result_, held))
        except (DataError, np.linalg.LinAlgError) as exc:  # a row saying why, not dropped
            out = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
        loops[key], seconds[key], stage_of[key] = out, time.perf_counter() - t0, stage
        n_done += 1
        if on_loop is not None:
            on_loop(f"{name} gamma {gamma:g} ridge {ridge:g} {est} {solver}", n_done)

    def rows_of(key: tuple) -> list[dict[str, Any]]:
        name, gamma, _, _, _ = key
        rows = []
        for rule in rules:
            c = Candidate(key[0], key[1], key[2], key[3], rule, key[4])
            if isinstance(loops[key], str):
                rows.append({**c.as_dict(), "stage": stage_of[key], "agreement": float("nan"),
                             "value_rank": float("nan"), "score": float("nan"),
                             "fold_agreement": [], "fold_value_rank": [],
                             "seconds": seconds[key], "failed": loops[key]})  # fmt: skip
                continue
            per_fold, hits = [], []
            for result, held in loops[key]:
                pick = result.picks.get(rule)
                if pick is None:
                    per_fold.append((float("nan"), float("nan")))
                    hits.append(np.full(len(held), np.nan))
                    continue
                *scored, h = _scores(result, pick, held, features[name], gamma)
                per_fold.append(scored)
                hits.append(h)
            arr = np.array(per_fold, dtype=np.float64)
            agree, rank = float(np.nanmean(arr[:, 0])), float(np.nanmean(arr[:, 1]))
            rows.append({
                **c.as_dict(),
                "stage": stage_of[key],
                "agreement": agree,
                "value_rank": rank,
                "score": agree + value_weight * rank,
                "fold_agreement": arr[:, 0].tolist(),
                "fold_value_rank": arr[:, 1].tolist(),
                "seconds": seconds[key],
                HITS: hits,
            })  # fmt: skip
        return rows

    def other_row(c: Candidate) -> dict[str, Any]:
        """A candidate without a loop: fitted on each fold's training part, scored by
        agreement on its held-out part (value rank 0, module doc)."""
        nonlocal n_done
        from ..policies.base import ConstantPolicy

        t0 = time.perf_counter()
        agree: list[float] = []
        hits: list[np.ndarray] = []
        constant: list[str] = []
        failed = None
        try:
            for train, held, label in splits:
                seen = np.unique(train.actions)
                if len(seen) == 1 and c.registered in CLASSIFIERS and several_actions:
                    # a classifier of one class is that constant; CSI's reward then makes
                    # the action optimal everywhere, so its re-solve is the constant too.
                    # (An expert of one action fails: the refit on all of it could not.)
                    policy: Any = ConstantPolicy(int(seen[0]), n_actions)
                    constant.append(label)
                else:
                    data = train if other is None else concatenate([train, other])
                    learner = _other_learner(
                        train, data, features[c.features], n_actions, c, lspi_eps=lspi_eps,
                        lspi_max_iter=lspi_max_iter,
                    )  # fmt: skip
                    policy = _quiet(lambda lr=learner, t=train: lr.fit(t)).policy_
                hits.append(_hits(policy, held))
                agree.append(_agreement(hits[-1], held))
        except (DataError, ValueError, np.linalg.LinAlgError) as exc:  # a row saying why
            failed = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
        n_done += 1
        if on_loop is not None:
            on_loop(f"{c.algorithm} {c.features}" + ("" if c.gamma is None else
                    f" gamma {c.gamma:g}"), n_done)  # fmt: skip
        row = {**c.as_dict(), "stage": 1, "seconds": time.perf_counter() - t0}
        if failed is not None:
            return {**row, "agreement": float("nan"), "value_rank": float("nan"),
                    "score": float("nan"), "fold_agreement": [], "fold_value_rank": [],
                    "failed": failed}  # fmt: skip
        mean = float(np.mean(agree))
        if constant:
            row["constant_folds"] = constant
        return {**row, "agreement": mean, "value_rank": 0.0, "score": mean,
                "fold_agreement": agree, "fold_value_rank": [0.0] * len(agree),
                HITS: hits}  # fmt: skip

    def other_candidates() -> list[Candidate]:
        out = []
        for alg in algorithms:
            if alg == LOOP:
                continue
            for n in features:
                if alg == "bc":  # no discount, no MDP
                    out.append(Candidate(n, None, None, NOT_APPLICABLE, NOT_APPLICABLE,
                                         NOT_APPLICABLE, alg))  # fmt: skip
                    continue
                for g in gammas:
                    if alg == "scirl":  # LSTD-mu for mu_E, LSPI for the reward
                        out.append(Candidate(n, g, ridges[0], "lstd", NOT_APPLICABLE,
                                             "lspi", alg))  # fmt: skip
                    elif alg == "csi":
                        out.append(Candidate(n, g, ridges[0], NOT_APPLICABLE, NOT_APPLICABLE,
                                             "lspi", alg))  # fmt: skip
                    else:  # csi-classifier: no solve, no LSTD system
                        out.append(Candidate(n, g, None, NOT_APPLICABLE, NOT_APPLICABLE,
                                             NOT_APPLICABLE, alg))  # fmt: skip
        return out

    loop_on = LOOP in algorithms
    stage1 = [(n, g, ridges[0], estimators_of(n)[0], s) for n in features for g in gammas
              for s in solvers] if loop_on else []  # fmt: skip
    for key in stage1:
        run(key, 1)
    table = [row for key in stage1 for row in rows_of(key)]
    table += [other_row(c) for c in other_candidates()]
    best_loops: list[tuple] = []
    loop_rows = [r for r in table if r["algorithm"] == LOOP]
    for row in sorted(loop_rows, key=lambda r: -np.nan_to_num(r["score"], nan=-np.inf)):
        k = (row["features"], row["gamma"], row["solver"])
        if k not in best_loops:
            best_loops.append(k)
    stage2 = [(n, g, r, e, s) for n, g, s in best_loops[:keep] for e in estimators_of(n)
              for r in ridges if (n, g, r, e, s) not in loops]  # fmt: skip
    for key in stage2:
        run(key, 2)
    table += [row for key in stage2 for row in rows_of(key)]
    top = _best(table, value_weight)
    weights = [held.sample_weights for _, held, _ in splits]
    top_hits = top.get(HITS)
    for r in table:  # the paired scale of "about as good as the top"; failed rows: NaN
        hits = r.get(HITS)
        ok = hits is not None and top_hits is not None
        r["se_to_top"] = paired_se(top_hits, hits, weights) if ok else float("nan")
    for r in table:
        r.pop(HITS, None)
    result = TuningResult(
        table=table, best=top, folds=labels, value_weight=value_weight,
        seconds=0.0, choose=choose, prefer=tuple(prefer), se_factor=float(se_factor), top=top,
        fit_settings={"irl_eps": irl_eps, "irl_max_iter": irl_max_iter, "lspi_eps": lspi_eps,
                      "lspi_max_iter": lspi_max_iter},
    )  # fmt: skip
    if choose == "one-se":
        result.best = _one_se(result)
    best = result.best
    result.candidate = Candidate(**{k: best[k] for k in Candidate.__dataclass_fields__})
    result.seconds = time.perf_counter() - t_start
    return result


def _one_se(result: TuningResult) -> dict[str, Any]:
    """The first algorithm of ``result.prefer`` whose best row scores within
    ``se_factor`` standard errors of the top: that row; else the top (an algorithm not
    in ``prefer`` is never preferred to it)."""
    top, by_alg = result.top, result.best_by_algorithm()
    for name in result.prefer:
        row = by_alg.get(name)
        if row is None or not np.isfinite(row["se_to_top"]):
            continue
        if row["score"] >= top["score"] - result.se_factor * row["se_to_top"] - 1e-12:
            return row
    return top


def cloning_check(
    expert: Transitions,
    other: Transitions | None,
    phi: FeatureMap,
    n_actions: int,
    policy: Any,
    *,
    rng: np.random.Generator,
    n_folds: int = 3,
) -> dict[str, Any]:
    """Does behaviour cloning explain the expert's actions better than ``policy``?

    ``bc_agreement``: behaviour cloning's agreement on held-out expert episodes (the
    ``bc`` candidate of :func:`tune` on ``phi`` alone: folds by whole episodes, as
    :func:`episode_folds`); ``policy_agreement``: ``policy``'s agreement on all the
    expert's transitions, **in-sample** (it was learnt, and often picked by agreement,
    on them: biased in its favour, so ``margin = bc_agreement - policy_agreement`` errs
    against cloning). ``failed``: why cloning could not be scored (NaN agreement), e.g.
    a fold whose training part holds a single action.
    """
    from .selection import action_agreement

    t0 = time.perf_counter()
    own = float(action_agreement(policy, expert)[0])
    result = tune(expert, other, {"features": phi}, n_actions, rng=rng, algorithms=("bc",),
                  n_folds=n_folds)  # fmt: skip
    row = result.best
    bc = float(row["agreement"])
    return {
        "bc_agreement": bc,
        "bc_fold_agreement": list(row["fold_agreement"]),
        "policy_agreement": own,
        "policy_agreement_in_sample": True,
        "margin": bc - own,
        "folds": result.folds,
        "failed": row.get("failed"),
        "seconds": time.perf_counter() - t0,
    }
