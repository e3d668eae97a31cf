"""A cloned policy: a multinomial logistic model of the expert's actions, kept as arrays.

:class:`LogisticModel` is the fitted model (standardisation, coefficients, intercepts);
:class:`ClonedPolicy` acts greedily on its probabilities. Both are plain arrays, so a
saved clone loads without scikit-learn's pickles. :class:`lstdmu.irl.BehaviourCloning`
fits them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._params import short_repr
from ..errors import DataError
from ..features.maps import FeatureMap, known_n_features
from .base import Policy, feature_observation_shape, greedy_actions

__all__ = ["ClonedPolicy", "LogisticModel"]


@dataclass(frozen=True, eq=False)
class LogisticModel:
    """A fitted multinomial logistic regression on standardised features, as arrays.

    ``z = (x - mean) / scale``; scores ``z @ coef.T + intercept``; ``p(class | x)`` their
    softmax, or for two classes (one row of ``coef``) the logistic function of the one
    score, as scikit-learn's ``LogisticRegression.predict_proba``. Saved as these arrays
    by :func:`lstdmu.policies.serialize.save_policy` (no pickle).
    """

    __repr__ = short_repr

    mean: np.ndarray  # (k,)
    scale: np.ndarray  # (k,)
    coef: np.ndarray  # (1, k) for two classes, else (n_classes, k)
    intercept: np.ndarray  # (1,) or (n_classes,)

    def __post_init__(self) -> None:
        for name in ("mean", "scale", "coef", "intercept"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=np.float64))
        k = self.mean.shape[0] if self.mean.ndim == 1 else -1
        rows = self.coef.shape[0] if self.coef.ndim == 2 else -1
        if (
            self.scale.shape != (k,)
            or self.coef.shape != (rows, k)
            or self.intercept.shape != (rows,)
            or rows < 1
        ):
            raise DataError(
                "LogisticModel: expected mean (k,), scale (k,), coef (r, k), intercept (r,), "
                f"got {self.mean.shape}, {self.scale.shape}, {self.coef.shape}, "
                f"{self.intercept.shape}"
            )

    @classmethod
    def from_pipeline(cls, model: Any) -> LogisticModel:
        """From scikit-learn's ``make_pipeline(StandardScaler(), LogisticRegression*())``."""
        scaler, clf = model[0], model[-1]
        return cls(scaler.mean_, scaler.scale_, clf.coef_, clf.intercept_)

    @property
    def n_classes(self) -> int:
        return 2 if self.coef.shape[0] == 1 else self.coef.shape[0]

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        from scipy.special import expit, softmax

        scores = ((x - self.mean) / self.scale) @ self.coef.T + self.intercept
        if self.coef.shape[0] == 1:
            p1 = expit(scores[:, 0])
            return np.column_stack([1.0 - p1, p1])
        return softmax(scores, axis=1)


class ClonedPolicy(Policy):
    """``pi(s) = argmax_a log p(a | s)`` of a fitted classifier (ties: lowest action).

    ``q_values(obs)`` are the scores, shape ``(n, n_actions)``: the log-probabilities
    (``-inf`` for actions the expert never took); ``action_probabilities(obs)`` the
    model's ``p(a | s)``. The policy is deterministic, as a cloned controller is run;
    ``stochastic()`` gives the one that samples ``p(a | s)`` (with ``probabilities`` and
    ``sample``, which lstdmu's estimators and rollouts read as a stochastic policy).

    ``model`` is a :class:`LogisticModel` (a scikit-learn pipeline is converted to one):
    the policy computes with its arrays, so a saved and loaded policy gives the same
    actions and probabilities, bit for bit.
    """

    def __init__(self, model: Any, features: FeatureMap, classes: np.ndarray, n_actions: int):
        self.model = (
            model if isinstance(model, LogisticModel) else LogisticModel.from_pipeline(model)
        )
        self.features = features
        self.classes, self.n_actions = np.asarray(classes, dtype=np.int64), int(n_actions)
        if self.classes.ndim != 1 or len(self.classes) != self.model.n_classes:
            raise DataError(
                f"ClonedPolicy: expected {self.model.n_classes} classes (as the model), got "
                f"{self.classes.tolist()}"
            )
        if (
            np.any(np.diff(self.classes) <= 0)
            or np.any(self.classes < 0)
            or np.any(self.classes >= self.n_actions)
        ):
            raise DataError(
                f"ClonedPolicy: expected increasing classes in [0, {self.n_actions}), got "
                f"{self.classes.tolist()}"
            )
        k = known_n_features(features)
        if k is not None and self.model.mean.shape[0] != k:
            raise DataError(
                f"ClonedPolicy: expected a model over {k} features, got one over "
                f"{self.model.mean.shape[0]}"
            )
        self.observation_shape = feature_observation_shape(features)

    def _probabilities(self, batch: np.ndarray) -> np.ndarray:
        out = np.zeros((len(batch), self.n_actions))
        if len(batch):
            out[:, self.classes] = self.model.predict_proba(self.features(batch))
        return out

    def action_probabilities(self, observations: np.ndarray) -> np.ndarray:
        """``p(a | s)``, shape ``(n, n_actions)`` (zero for actions never taken), or
        ``(n_actions,)`` for one observation."""
        x, single = self._split(observations)
        p = self._probabilities(x)
        return p[0] if single else p

    def q_values(self, observations: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore"):
            return np.log(self.action_probabilities(observations))

    def __call__(self, observations: np.ndarray) -> np.ndarray | int:
        x, single = self._split(observations)
        if len(x) == 0:
            return np.zeros(0, dtype=np.int64)
        with np.errstate(divide="ignore"):
            q = np.log(self._probabilities(x))
        a = greedy_actions(np.where(np.isfinite(q), q, -1e300))
        return int(a[0]) if single else a

    def stochastic(self) -> _SampledClone:
        return _SampledClone(self)

    def __repr__(self) -> str:
        return f"ClonedPolicy({self.n_actions} actions, classes {self.classes.tolist()})"


class _SampledClone:
    """A cloned policy that samples its actions from ``p(a | s)``."""

    def __init__(self, clone: ClonedPolicy) -> None:
        self.clone, self.n_actions = clone, clone.n_actions

    def probabilities(self, observations: np.ndarray) -> np.ndarray:
        return self.clone.action_probabilities(observations)

    def sample(self, observations: np.ndarray, rng: np.random.Generator) -> np.ndarray | int:
        x, single = self.clone._split(observations)
        p = self.clone._probabilities(x)
        u = rng.random((len(p), 1))
        a = np.minimum((p.cumsum(axis=1) < u).sum(axis=1), self.n_actions - 1).astype(np.int64)
        return int(a[0]) if single else a

    def q_values(self, observations: np.ndarray) -> np.ndarray:
        return self.clone.q_values(observations)

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        raise DataError("a stochastic cloned policy: call sample(observations, rng)")

    def __repr__(self) -> str:
        return f"stochastic {self.clone!r}"
