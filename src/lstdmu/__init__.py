"""lstdmu: batch, off-policy, model-free apprenticeship learning.

Klein, Geist & Pietquin (2011): Abbeel & Ng's apprenticeship learning with every
feature expectation estimated by LSTD-mu and every intermediate MDP solved by LSPI.
"""

from __future__ import annotations

from . import evaluation, exact, features, io, irl, policies, wrappers
from .collection import collect
from .data import Transitions, concatenate
from .envs import register_envs
from .errors import (
    DataError,
    IllConditionedWarning,
    LstdmuError,
    LstdmuWarning,
    RidgeDominatesWarning,
    SingularSystemError,
)
from .estimators import (
    FeatureExpectation,
    PreparedData,
    QEstimate,
    StateActionFeatureExpectation,
    ValueEstimate,
    lstd,
    lstd_mu,
    lstd_mu_q,
    lstd_q,
    lstd_statistics,
    prepare,
)
from .evaluation import Evaluation, compare, evaluate
from .irl import ApprenticeshipLearner
from .policy_iteration import LSPIResult, lspi
from .rewards import LinearReward
from .rollouts import MonteCarloEstimate, montecarlo_mu, rollout, simulate
from .solving import solve
from .statistics import RelativeRidge

__version__ = "0.1.0"

register_envs()

__all__ = [
    "ApprenticeshipLearner",
    "DataError",
    "Evaluation",
    "IllConditionedWarning",
    "FeatureExpectation",
    "LSPIResult",
    "LinearReward",
    "LstdmuError",
    "LstdmuWarning",
    "MonteCarloEstimate",
    "PreparedData",
    "QEstimate",
    "RelativeRidge",
    "RidgeDominatesWarning",
    "SingularSystemError",
    "StateActionFeatureExpectation",
    "Transitions",
    "ValueEstimate",
    "collect",
    "compare",
    "concatenate",
    "evaluate",
    "evaluation",
    "exact",
    "features",
    "io",
    "irl",
    "lspi",
    "lstd",
    "lstd_mu",
    "lstd_mu_q",
    "lstd_q",
    "lstd_statistics",
    "montecarlo_mu",
    "policies",
    "prepare",
    "register_envs",
    "rollout",
    "simulate",
    "solve",
    "wrappers",
]
