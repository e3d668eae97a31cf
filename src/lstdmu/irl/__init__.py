"""Inverse reinforcement learning from feature expectations, on one LSTD-mu core.

The package is laid out by its axes of variation (contracts in :mod:`.base`):

- algorithms, one module each: :mod:`.abbeel_ng` (projection and max-margin
  apprenticeship learning, Abbeel & Ng 2004; the batch LSTD variant of Klein et
  al. 2011), :mod:`.scirl` (structured classification, Klein et al. 2012),
  :mod:`.csi` (cascaded supervised IRL, Klein et al. 2013), :mod:`.mwal`
  (multiplicative weights, Syed & Schapire 2007), :mod:`.lpal` (the linear
  program over occupancy measures, Syed, Bowling & Schapire 2008);
- feature-expectation estimators: :mod:`.estimators` (LSTD-mu, the kNN averager, Monte
  Carlo, exact; ``ESTIMATORS`` names the batch ones);
- MDP solvers: :mod:`.solvers` (LSPI, fitted Q-iteration, the kernel solver, value
  iteration; ``SOLVERS`` names the batch ones, :func:`make_solver` builds one);
- selection rules (which policy of a run to keep, from the batch only):
  :mod:`.selection` (``SELECTION_RULES``).

``ALGORITHMS`` maps each algorithm's name (as ``lstdmu learn --algorithm`` takes
it) to its class.
"""

from __future__ import annotations

from ..policies.base import MixturePolicy
from .abbeel_ng import (
    DEFAULT_SELECT,
    ApprenticeshipLearner,
    ApprenticeshipResult,
    IterationRecord,
    attach_truth,
    max_margin_step,
    mixture_weights,
    projection_step,
    resolve_estimator,
    run_apprenticeship,
    run_apprenticeship_batch,
)
from .base import Algorithm, BatchProblem, FeatureExpectationEstimator, MDPSolver
from .csi import CSI, StateActionReward
from .estimators import (
    DEFAULT_ESTIMATOR,
    ESTIMATORS,
    AveragerEstimator,
    ExactEstimator,
    LSTDEstimator,
    MonteCarloEstimator,
    UnboundedEstimateWarning,
    make_estimator,
    trajectory_mu,
)
from .lpal import LPAL, TabularStochasticPolicy
from .mwal import MWAL, ScaledFeatures
from .scirl import SCIRL
from .selection import (
    SELECTION_RULES,
    AgreementRule,
    EstimateRule,
    FirstRule,
    MixtureRule,
    OPERule,
    SelectionContext,
    action_agreement,
    get_rule,
)
from .solvers import (
    SOLVERS,
    FQISolver,
    KernelSolver,
    LSPISolver,
    ValueIterationSolver,
    make_solver,
    solver_options,
)

ALGORITHMS: dict[str, type] = {
    "abbeel-ng": ApprenticeshipLearner,
    "scirl": SCIRL,
    "csi": CSI,
    "mwal": MWAL,
    "lpal": LPAL,
}

__all__ = [
    "ALGORITHMS",
    "DEFAULT_ESTIMATOR",
    "DEFAULT_SELECT",
    "ESTIMATORS",
    "SELECTION_RULES",
    "SOLVERS",
    "AgreementRule",
    "Algorithm",
    "AveragerEstimator",
    "ApprenticeshipLearner",
    "ApprenticeshipResult",
    "BatchProblem",
    "CSI",
    "EstimateRule",
    "ExactEstimator",
    "FQISolver",
    "FeatureExpectationEstimator",
    "FirstRule",
    "IterationRecord",
    "KernelSolver",
    "LPAL",
    "LSPISolver",
    "LSTDEstimator",
    "MDPSolver",
    "MWAL",
    "MixturePolicy",
    "MixtureRule",
    "OPERule",
    "SelectionContext",
    "MonteCarloEstimator",
    "SCIRL",
    "ScaledFeatures",
    "StateActionReward",
    "TabularStochasticPolicy",
    "UnboundedEstimateWarning",
    "ValueIterationSolver",
    "action_agreement",
    "attach_truth",
    "get_rule",
    "make_estimator",
    "make_solver",
    "max_margin_step",
    "mixture_weights",
    "projection_step",
    "resolve_estimator",
    "run_apprenticeship",
    "run_apprenticeship_batch",
    "solver_options",
    "trajectory_mu",
]
