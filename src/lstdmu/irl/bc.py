"""Baselines a user would try first: behaviour cloning.

:class:`BehaviourCloning` fits a multinomial logistic regression (scikit-learn) of the
expert's actions on the same features as the apprenticeship learner (a lstdmu
feature map of the observations), its inverse regularisation ``C`` chosen by
cross-validation on the expert's data only (``LogisticRegressionCV``; folds by episode
where there are enough episodes, so that a fold's states are not next to its training
states). Its ``policy_`` is a policy like any other. ``BASELINES`` names it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._params import progress
from ..data import Transitions
from ..errors import DataError
from ..features.maps import FeatureMap, as_feature_map
from ..policies.cloned import ClonedPolicy, LogisticModel
from .learner import LearnerMixin

__all__ = ["BASELINES", "BehaviourCloning", "ClonedPolicy", "LogisticModel"]



def _current_defaults() -> dict[str, Any]:
    """Arguments newer scikit-learn versions ask for explicitly (plain L2, new attributes);
    older ones (>= 1.3) have neither parameter."""
    import inspect

    from sklearn.linear_model import LogisticRegressionCV

    params = inspect.signature(LogisticRegressionCV.__init__).parameters
    out: dict[str, Any] = {}
    if "use_legacy_attributes" in params:
        out["use_legacy_attributes"] = False
        out["l1_ratios"] = (0.0,)
    return out


class BehaviourCloning(LearnerMixin):
    """Multinomial logistic regression of the expert's actions on ``features(s)``.

    Parameters
    ----------
    features : feature map ``obs -> (n, k)``
        The same features as the learner's (e.g. the reward features ``phi``); they are
        standardised before the regression.
    n_actions : int, optional
        Default: one more than the largest expert action.
    Cs : int or sequence of float
        The grid of inverse regularisations searched by cross-validation (an int:
        that many values log-spaced in ``c_range``).
    c_range : (float, float)
        Where an int ``Cs`` spreads its values: ``[1e-2, 1e3]`` by default. The former
        default, 10 values over scikit-learn's ``[1e-4, 1e4]``, fitted 50 models for the
        same held-out accuracy on CartPole's 4^4 Gaussian grid (6 values here: 30 models,
        about half the time; ``benchmarks/RESULTS.md``, ``python -m benchmarks.bc_search``).
    n_splits : int
        Cross-validation folds (at most the number of groups available).
    large : int or None
        From this many transitions on, at most 3 folds (each fold's fit has data enough,
        and each costs in proportion to the data); None: always ``n_splits``.
    folds : "auto", "episodes" or "transitions"
        ``"episodes"``: folds by episode (needs at least two episodes); ``"transitions"``:
        stratified folds of transitions; ``"auto"``: by episode when there are at least
        ``n_splits`` episodes, else by transition.
    scoring : str
        The cross-validation score (scikit-learn's name): ``"neg_log_loss"`` by default
        (on a few dozen expert transitions accuracy ties across most ``C`` and the tie
        goes to the strongest regularisation), ``"accuracy"`` the alternative.
    max_iter : int
        Iterations of the solver (lbfgs, warm-started along the path of ``C``).
    seed : int
        Shuffling of the transition folds.
    verbose : bool
        A progress bar on stderr during ``fit`` (shown on a terminal only).

    Attributes (after ``fit``)
    --------------------------
    policy_ : ClonedPolicy
    C_ : float, the chosen inverse regularisation
    model_ : the fitted scikit-learn pipeline
    """

    def __init__(
        self,
        features: FeatureMap | Any,
        *,
        n_actions: int | None = None,
        Cs: int | Any = 6,
        c_range: tuple[float, float] = (1e-2, 1e3),
        n_splits: int = 5,
        large: int | None = 20_000,
        folds: str = "auto",
        scoring: str = "neg_log_loss",
        max_iter: int = 1000,
        seed: int = 0,
        verbose: bool = False,
    ) -> None:
        self.verbose = verbose
        self.features, self.n_actions, self.Cs, self.c_range = features, n_actions, Cs, c_range
        self.large = large
        self.n_splits, self.folds, self.max_iter, self.seed = n_splits, folds, max_iter, seed
        self.scoring = scoring

    def _splits(self, data: Transitions, y: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        from sklearn.model_selection import GroupKFold, StratifiedKFold

        if self.folds not in ("auto", "episodes", "transitions"):
            raise DataError(
                f"folds: expected one of ['auto', 'episodes', 'transitions'], got {self.folds!r}"
            )
        if int(self.n_splits) < 2:
            raise DataError(f"n_splits: expected at least 2 folds, got {self.n_splits}")
        n_splits = int(self.n_splits)
        if self.large is not None and len(y) >= int(self.large):
            n_splits = min(n_splits, 3)
        episodes = np.cumsum(data.episode_starts) - 1
        n_ep = int(episodes.max()) + 1 if len(episodes) else 0
        by_episode = self.folds == "episodes" or (self.folds == "auto" and n_ep >= n_splits)
        if by_episode:
            if n_ep < 2:
                raise DataError(
                    f"BehaviourCloning(folds='episodes'): expected at least 2 expert episodes "
                    f"for a held-out split, got {n_ep}"
                )
            k = min(n_splits, n_ep)
            return list(GroupKFold(n_splits=k).split(y, y, groups=episodes))
        smallest = int(np.bincount(y)[np.unique(y)].min())
        k = min(n_splits, smallest)
        if k < 2:
            from sklearn.model_selection import KFold

            k = min(n_splits, len(y))
            if k < 2:
                raise DataError(f"BehaviourCloning: expected at least 2 transitions, got {len(y)}")
            split = KFold(n_splits=k, shuffle=True, random_state=int(self.seed)).split(y)
            # a fold whose training part misses a class cannot score it: keep the others
            kept = [(tr, te) for tr, te in split if len(np.unique(y[tr])) == len(np.unique(y))]
            if not kept:
                raise DataError(
                    "BehaviourCloning: expected every action in the training part of some "
                    "fold, got actions taken only once"
                )
            return kept
        return list(
            StratifiedKFold(n_splits=k, shuffle=True, random_state=int(self.seed)).split(y, y)
        )

    def _grid(self) -> Any:
        if not isinstance(self.Cs, int | np.integer):
            return self.Cs
        try:
            low, high = (float(c) for c in self.c_range)
        except (TypeError, ValueError):
            low = high = float("nan")
        if not (0 < low <= high < np.inf) or int(self.Cs) < 1:
            raise DataError(
                f"Cs, c_range: expected a positive number of values in 0 < low <= high, got "
                f"Cs={self.Cs!r}, c_range={self.c_range!r}"
            )
        return np.logspace(np.log10(low), np.log10(high), int(self.Cs))

    def fit(self, expert_data: Transitions) -> BehaviourCloning:
        """Fit on the expert's transitions (their observations and actions); returns self."""
        from sklearn.linear_model import LogisticRegressionCV
        from sklearn.pipeline import make_pipeline
        from sklearn.preprocessing import StandardScaler

        if not isinstance(expert_data, Transitions):
            raise DataError(
                f"BehaviourCloning.fit: expected Transitions, got {type(expert_data).__name__}"
            )
        y = expert_data.actions
        classes = np.unique(y)
        if len(classes) < 2:
            raise DataError(
                f"BehaviourCloning: expected at least two distinct actions in the expert data, "
                f"got only action {int(classes[0])} in {len(y)} transitions (a classifier would "
                "be the constant policy)"
            )
        n_actions = int(y.max()) + 1 if self.n_actions is None else int(self.n_actions)
        expert_data.check_actions(n_actions)
        features = as_feature_map(self.features)
        x = features(expert_data.observations)
        model = make_pipeline(
            StandardScaler(),
            LogisticRegressionCV(
                Cs=self._grid(),
                cv=self._splits(expert_data, y),
                scoring=self.scoring,
                max_iter=int(self.max_iter),
                **_current_defaults(),
            ),
        )
        with progress(self.verbose, "behaviour cloning: choosing C", 1) as advance:
            model.fit(x, y, logisticregressioncv__sample_weight=expert_data.weights)
            advance()
        self.model_ = model
        self.C_ = float(np.ravel(model[-1].C_)[0])
        self.policy_ = ClonedPolicy(model, features, model[-1].classes_, n_actions)
        return self


BASELINES: dict[str, type] = {"bc": BehaviourCloning}
