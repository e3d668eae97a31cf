"""CSI: cascaded supervised inverse reinforcement learning.

Klein, Piot, Geist & Pietquin, "A Cascaded Supervised Learning Approach to Inverse
Reinforcement Learning", ECML/PKDD 2013. Two supervised steps, no MDP solved:

1. **Classification.** A score-based classifier trained on the expert's ``(s_i, a_i)``
   gives a score function ``q(s, a)`` and its decision rule
   ``pi_C(s) = argmax_a q(s, a)``. CSI reads ``q`` as the optimal action-value
   function of some reward for which ``pi_C`` is optimal.
2. **Regression.** Inverting the Bellman optimality equation on the expert's
   transitions gives reward targets (the paper's Eq. (3))::

       r_hat_i = q(s_i, a_i) - gamma c_i q(s'_i, pi_C(s'_i))

   (``c_i = 0`` for an absorbing transition, whose next state has no value). The
   heuristic adds, for every sample and every action ``a != a_i``, the pair
   ``(s_i, a)`` with target ``min_j r_hat_j - 1`` (the expert's action is better
   than the others). A regressor fitted on these gives ``R_hat(s, a)``.

The policy (``policy="solve"``, the default) is the solver's for ``R_hat``: LSPI on
a batch whose rewards are ``r_t = R_hat(s_t, a_t)`` (:func:`lstdmu.lspi` with
recorded rewards, the convention ``Q(s, a) = r + gamma c Q(s', pi(s'))``), or value
iteration on a finite model with
``Q(s, a) = R(s, a) + gamma sum_s' P(s' | s, a) (1 - term(s')) V(s')``. These are the
conventions under which ``q`` is exactly ``Q*`` of the regressed reward when the
regression is exact. ``policy="classifier"`` hands over ``pi_C`` itself instead (no
MDP solved): by the construction below it is optimal for CSI's reward before the
regression, so it is what the re-solve approximates; for a linear classifier (the
default logistic regression) it is kept as a
:class:`~lstdmu.policies.cloned.ClonedPolicy` (plain arrays, saved and loaded by
``lstdmu learn`` / ``evaluate``), with the same actions as ``classifier_policy_``.

When the scores lie in ``[0, 1]`` (``predict_proba``), the classifier is right on
every state and the regression exact, the heuristic makes ``pi_C`` optimal for
``R_hat``: ``Q^{pi_C}(s, a != pi_C(s)) = min r_hat - 1 + gamma E q`` is below
``Q^{pi_C}(s, pi_C(s)) = r_hat(s) + gamma E q`` because ``gamma |E q - E q'| <= gamma < 1``.

Regressor: any scikit-learn regressor, or by name ``"ridge"`` (the default,
``Ridge(alpha=0.1, fit_intercept=False)``: ``R_hat = theta . psi``) or ``"svr"``
(``SVR(C=1, epsilon=0.2, gamma=kernel_gamma)``, a Gaussian kernel on ``psi(s, a)``, as the
authors' RBF-kernel SVR: their regressor; its reward is a
:class:`~lstdmu.policies.rewards.KernelStateActionReward`, saved by ``lstdmu learn``).
On the authors' mountain car (fig6's data, 100 expert samples, LSPI) the ridge needs
94.5 steps to the goal and ``"svr"`` 70.9 (runs 0-19; published 64.5), and from
``lstdmu learn`` (100 start states per run, 20 runs) 97.9 and 62.8 (66.7 on the 10
runs not used to choose ``kernel_gamma``; ``benchmarks/MOUNTAINCAR21.md``):
the linear reward on the 7 x 7 grid spreads the expert's targets over the whole box, the
kernel keeps them at the expert's state-actions.

Scores: ``decision_function`` or ``predict_proba`` of any scikit-learn classifier
(``scores="auto"`` takes ``decision_function`` where it exists); a binary
``decision_function`` ``d`` is read as the scores ``(-d/2, d/2)`` (the logits of a
two-class softmax). Actions the expert never took score ``-inf`` (never chosen).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._params import progress
from ..data import Transitions
from ..errors import DataError
from ..features.maps import FeatureMap, StateAction, as_feature_map
from ..policies.base import TabularPolicy, greedy_actions
from ..policies.rewards import KernelStateActionReward
from ..registry import register
from ..td.lspi import lspi
from ..td.statistics import check_params
from .learner import LearnerMixin
from .solvers import LSPISolver, ValueIterationSolver

__all__ = [
    "CSI",
    "ClassifierPolicy",
    "StateActionReward",
    "classifier_scores",
    "csi_regression_set",
    "csi_targets",
    "value_iteration_sa",
]

SCORES = ("auto", "decision_function", "predict_proba")
REGRESSORS = ("ridge", "svr")
POLICIES = ("solve", "classifier")  # CSI's policy: the reward re-solved, or pi_C itself


def _as_cloned(policy_c: ClassifierPolicy) -> Any:
    """``pi_C`` as a :class:`ClonedPolicy` (saved as arrays) when its classifier is
    linear with scores ``x @ coef.T + intercept`` read by their argmax (logistic
    regression): the same greedy actions, ties to the lowest action alike; else
    ``policy_c`` itself."""
    from ..policies.cloned import ClonedPolicy, LogisticModel

    clf = policy_c.classifier
    coef, intercept = getattr(clf, "coef_", None), getattr(clf, "intercept_", None)
    classes = getattr(clf, "classes_", None)
    linear = type(clf).__name__.startswith("LogisticRegression")
    if not linear or coef is None or intercept is None or classes is None:
        return policy_c
    coef = np.asarray(coef, dtype=np.float64)
    k = coef.shape[1]
    model = LogisticModel(np.zeros(k), np.ones(k), coef, np.asarray(intercept, dtype=np.float64))
    return ClonedPolicy(model, policy_c.features, classes, policy_c.n_actions)


def _score_method(classifier: Any, scores: str) -> str:
    if scores not in SCORES:
        raise DataError(f"scores: expected one of {SCORES}, got {scores!r}")
    has = [m for m in SCORES[1:] if callable(getattr(classifier, m, None))]
    if scores == "auto":
        if not has:
            raise DataError(
                "classifier: expected a classifier with scores, i.e. a predict_proba or "
                f"decision_function method, got {type(classifier).__name__} with neither"
            )
        return has[0]
    if scores not in has:
        raise DataError(
            f"classifier: expected a {scores} method (scores={scores!r}), got "
            f"{type(classifier).__name__} without one"
        )
    return scores


def classifier_scores(classifier: Any, x: np.ndarray, n_actions: int, method: str) -> np.ndarray:
    """``q(s, a)`` for every action from a fitted classifier, shape ``(n, n_actions)``.

    ``x`` is the classifier's input ``(n, k)``; ``method`` is ``"decision_function"`` or
    ``"predict_proba"``. Columns of actions the classifier never saw are ``-inf``.
    """
    classes = np.asarray(classifier.classes_)
    d = np.asarray(getattr(classifier, method)(x), dtype=np.float64)
    if d.ndim == 1:  # binary decision_function: the score of classes_[1]
        d = np.column_stack([-0.5 * d, 0.5 * d])
    if d.shape != (len(x), len(classes)):
        raise DataError(
            f"classifier.{method}: expected shape ({len(x)}, {len(classes)}), got {d.shape}"
        )
    out = np.full((len(x), int(n_actions)), -np.inf)
    out[:, classes.astype(np.int64)] = d
    return out


def csi_targets(
    q_taken: np.ndarray, q_next: np.ndarray, absorbing: np.ndarray, *, gamma: float
) -> np.ndarray:
    """``r_hat_i = q(s_i, a_i) - gamma c_i max_a q(s'_i, a)`` (module doc, Eq. 3).

    ``q_taken`` (n,), ``q_next`` (n, n_actions) (rows of absorbing transitions unread),
    ``absorbing`` (n,) bool; returns (n,).
    """
    boot = np.zeros(len(q_taken))
    alive = ~np.asarray(absorbing, dtype=bool)
    boot[alive] = q_next[alive].max(axis=1)
    return np.asarray(q_taken, dtype=np.float64) - gamma * boot


def csi_regression_set(
    observations: np.ndarray,
    actions: np.ndarray,
    targets: np.ndarray,
    weights: np.ndarray,
    n_actions: int,
    *,
    heuristic: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The regression samples ``(observations, actions, targets, weights)``.

    The expert's ``(s_i, a_i, r_hat_i, w_i)``, then with ``heuristic`` every
    ``(s_i, a, min_j r_hat_j - 1, w_i)`` for ``a != a_i``, in sample order then action
    order: ``n`` rows, or ``n * n_actions``.
    """
    if not heuristic:
        return observations, actions, targets, weights
    n = len(actions)
    other = np.tile(np.arange(int(n_actions)), n).reshape(n, -1)
    mask = other != np.asarray(actions)[:, None]
    rows = np.repeat(np.arange(n), int(n_actions)).reshape(n, -1)[mask]
    low = float(np.min(targets)) - 1.0
    obs = np.concatenate([observations, observations[rows]])
    act = np.concatenate([actions, other[mask]])
    tgt = np.concatenate([targets, np.full(rows.size, low)])
    w = np.concatenate([weights, weights[rows]])
    return obs, act, tgt, w


def value_iteration_sa(
    p: np.ndarray,
    rewards: np.ndarray,
    gamma: float,
    terminal: np.ndarray | None = None,
    *,
    tol: float = 1e-12,
    max_iter: int = 100_000,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Optimal ``(V*, Q*, greedy policy)`` of a finite MDP for a state-action reward.

    ``Q(s, a) = R(s, a) + gamma sum_s' P[s, a, s'] (1 - term(s')) V(s')``, ``V = max_a Q``
    (a terminal state ends the episode with no value, as LSPI on recorded rewards
    does). ``p`` (S, A, S), ``rewards`` (S, A); ties to the lowest action.
    """
    p = np.asarray(p, dtype=np.float64)
    r = np.asarray(rewards, dtype=np.float64)
    if p.ndim != 3 or r.shape != p.shape[:2]:
        raise DataError(f"rewards: expected shape {p.shape[:2]} (as P's (S, A)), got {r.shape}")
    term = np.zeros(p.shape[0], bool) if terminal is None else np.asarray(terminal, bool)
    v = np.zeros(p.shape[0])
    for _ in range(int(max_iter)):
        q = r + gamma * p @ np.where(term, 0.0, v)
        v_new = q.max(axis=1)
        done = np.max(np.abs(v_new - v)) < tol
        v = v_new
        if done:
            break
    q = r + gamma * p @ np.where(term, 0.0, v)
    return q.max(axis=1), q, greedy_actions(q)


class StateActionReward:
    """``R_hat(s, a)``: a fitted scikit-learn regressor on the features ``psi(s, a)``.

    ``theta`` is the regressor's ``coef_`` (shape ``(q,)``) when it is linear without
    intercept, so that ``R_hat(s, a) = theta . psi(s, a)``; None otherwise.
    """

    terminal = "absorbing"  # no action in s_T, so no term for it

    def __init__(self, regressor: Any, psi_sa: StateAction, *, gamma: float | None = None) -> None:
        self.regressor, self.psi_sa, self.gamma = regressor, psi_sa, gamma
        coef = getattr(regressor, "coef_", None)
        intercept = np.asarray(getattr(regressor, "intercept_", 0.0))
        linear = coef is not None and np.ndim(coef) == 1 and np.all(intercept == 0)
        self.theta = np.asarray(coef, dtype=np.float64) if linear else None

    def __call__(self, observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """``R_hat(s_t, a_t)``, shape ``(n,)``."""
        x = self.psi_sa(observations, np.asarray(actions))
        return np.asarray(self.regressor.predict(x), dtype=np.float64).reshape(len(x))

    def all_actions(self, observations: np.ndarray) -> np.ndarray:
        """``R_hat(s, a)`` for every action, shape ``(n, n_actions)``."""
        n = len(observations)
        cols = [
            self(observations, np.full(n, a, dtype=np.int64)) for a in range(self.psi_sa.n_actions)
        ]
        return np.column_stack(cols)

    def __repr__(self) -> str:
        return f"StateActionReward({type(self.regressor).__name__}, {self.psi_sa!r})"


class ClassifierPolicy:
    """``pi_C(s) = argmax_a q(s, a)`` of a fitted classifier (the behavioural-cloning policy)."""

    def __init__(self, classifier: Any, features: FeatureMap, n_actions: int, method: str):
        self.classifier, self.features = classifier, features
        self.n_actions, self.method = int(n_actions), method

    def scores(self, observations: np.ndarray) -> np.ndarray:
        """``q(s, a)``, shape ``(n, n_actions)``."""
        return classifier_scores(
            self.classifier, self.features(observations), self.n_actions, self.method
        )

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        return greedy_actions(self.scores(observations))

    def __repr__(self) -> str:
        return f"ClassifierPolicy({type(self.classifier).__name__}, {self.n_actions} actions)"


def _fit_weighted(model: Any, x: np.ndarray, y: np.ndarray, w: np.ndarray | None, who: str):
    if w is None:
        return model.fit(x, y)
    from sklearn.utils.validation import has_fit_parameter

    if not has_fit_parameter(model, "sample_weight"):
        raise DataError(
            f"{who}: expected fit(X, y, sample_weight=...) for weighted expert data, got "
            f"{type(model).__name__} without sample_weight"
        )
    return model.fit(x, y, sample_weight=w)


def _solve(solver: Any, reward: StateActionReward) -> Any:
    """The solver's policy for a state-action reward."""
    if isinstance(solver, LSPISolver):
        if not isinstance(solver.data, Transitions):
            raise DataError(
                "solver: expected LSPISolver.data as Transitions (CSI writes R_hat(s_t, a_t) "
                f"as its rewards), got {type(solver.data).__name__}"
            )
        batch = solver.data.replace(rewards=reward(solver.data.observations, solver.data.actions))
        return lspi(
            batch,
            None,
            solver.psi_sa,
            gamma=solver.gamma,
            ridge=solver.ridge,
            eps=solver.eps,
            max_iter=solver.max_iter,
            truncation_as_terminal=solver.truncation_as_terminal,
            stop=solver.stop,
        ).policy
    if isinstance(solver, ValueIterationSolver):
        n_s, n_a = solver.transition_matrix.shape[:2]
        r = reward.all_actions(np.arange(n_s))
        _, _, best = value_iteration_sa(solver.transition_matrix, r, solver.gamma, solver.terminal)
        return TabularPolicy(best, n_actions=n_a)
    solve_sa = getattr(solver, "solve_state_action", None)
    if callable(solve_sa):
        return solve_sa(reward)
    raise DataError(
        "solver: expected LSPISolver, ValueIterationSolver or an object with "
        f"solve_state_action(reward) (CSI's reward is R(s, a)), got {type(solver).__name__}"
    )


@register("algorithm", "csi")
class CSI(LearnerMixin):
    """Cascaded Supervised IRL (Klein et al. 2013; equations in the module doc).

    Parameters
    ----------
    features : feature map ``(n, k)``
        The classifier's inputs (state features).
    n_actions : int
    gamma : float
    solver : LSPISolver, ValueIterationSolver, or an object with
        ``solve_state_action(reward)``: gives ``policy_`` for ``R_hat(s, a)``.
    classifier : scikit-learn classifier, optional
        With ``predict_proba`` or ``decision_function``; cloned before fitting.
        Default ``LogisticRegression(C=1.0, max_iter=1000)``.
    regressor : scikit-learn regressor, "ridge" or "svr", optional
        Cloned before fitting; default (``"ridge"``) ``Ridge(alpha=0.1,
        fit_intercept=False)``, so that ``R_hat(s, a) = theta . psi(s, a)``; ``"svr"``:
        ``SVR(C=1.0, epsilon=0.2, gamma=kernel_gamma)`` (module doc).
    kernel_gamma : float
        The ``"svr"`` kernel's ``g`` in ``exp(-g ||psi - psi'||^2)``; > 0.
    reward_features : StateAction, optional
        The regressor's inputs ``psi(s, a)``; default ``StateAction(features, n_actions)``.
    scores : "auto", "decision_function" or "predict_proba"
    heuristic : bool
        Add the non-expert actions with target ``min r_hat - 1``.
    policy : "solve" or "classifier"
        ``policy_``: the solver's for ``R_hat`` (the paper's), or ``pi_C`` (module doc;
        no MDP solved).
    truncation_as_terminal : bool
        Treat a truncated transition as absorbing in the targets.

    Attributes (after ``fit``)
    --------------------------
    classifier_, regressor_ : the fitted clones
    classifier_policy_ : ClassifierPolicy, ``pi_C``
    scores_method_ : str
    targets_ : ndarray of shape (n,), ``r_hat`` of the expert transitions
    reward_ : StateActionReward, ``R_hat(s, a)`` (``reward_.theta`` for a linear regressor)
    policy_ : the solver's policy for ``reward_`` (``policy="solve"``), or ``pi_C``
        (``"classifier"``: a ClonedPolicy for a logistic classifier)
    """

    def __init__(
        self,
        features: Any,
        *,
        n_actions: int,
        gamma: float,
        solver: Any,
        classifier: Any = None,
        regressor: Any = "ridge",
        kernel_gamma: float = 10.0,
        reward_features: StateAction | None = None,
        scores: str = "auto",
        heuristic: bool = True,
        policy: str = "solve",
        truncation_as_terminal: bool = False,
        verbose: bool = False,
    ) -> None:
        self.features = features
        self.verbose = verbose
        self.n_actions = n_actions
        self.gamma = gamma
        self.solver = solver
        self.classifier = classifier
        self.regressor = regressor
        self.kernel_gamma = kernel_gamma
        self.reward_features = reward_features
        self.scores = scores
        self.heuristic = heuristic
        self.policy = policy
        self.truncation_as_terminal = truncation_as_terminal

    def _models(self) -> tuple[Any, Any, str]:
        """Unfitted clones of the classifier and regressor, and the score method."""
        from sklearn.base import clone
        from sklearn.linear_model import LogisticRegression

        clf = (
            LogisticRegression(C=1.0, max_iter=1000) if self.classifier is None else self.classifier
        )
        reg = "ridge" if self.regressor is None else self.regressor  # None: as before
        if isinstance(reg, str):
            reg = self._named_regressor(reg)
        method = _score_method(clf, self.scores)
        if not callable(getattr(reg, "predict", None)) or not callable(getattr(reg, "fit", None)):
            raise DataError(
                f"regressor: expected fit and predict methods, got {type(reg).__name__}"
            )
        out = []
        for who, model in (("classifier", clf), ("regressor", reg)):
            try:
                out.append(clone(model))
            except TypeError as exc:
                raise DataError(
                    f"{who}: expected a scikit-learn estimator (with get_params), got "
                    f"{type(model).__name__}"
                ) from exc
        return out[0], out[1], method

    def _named_regressor(self, name: str) -> Any:
        from sklearn.linear_model import Ridge
        from sklearn.svm import SVR

        if name not in REGRESSORS:
            raise DataError(
                f"regressor: expected one of {REGRESSORS} or a scikit-learn regressor, got {name!r}"
            )
        if name == "ridge":
            return Ridge(alpha=0.1, fit_intercept=False)
        g = self.kernel_gamma
        if isinstance(g, bool) or not isinstance(g, (int, float)) or not (np.isfinite(g) and g > 0):
            raise DataError(f"kernel_gamma: expected a positive number, got {g!r}")
        return SVR(C=1.0, epsilon=0.2, gamma=float(g))

    @classmethod
    def from_problem(cls, problem: Any, **options: Any) -> CSI:
        """CSI on a :class:`~lstdmu.irl.BatchProblem`: the classifier on the reward
        features, the regressor on ``psi_sa``, the reward solved by LSPI on the batch."""
        solver = problem.mdp_solver()
        return cls(
            problem.phi,
            n_actions=problem.psi_sa.n_actions,
            gamma=problem.gamma,
            solver=solver,
            reward_features=problem.psi_sa,
            truncation_as_terminal=problem.truncation_as_terminal,
            **options,
        )

    def fit(self, expert_data: Transitions, *, expert_policy: Any = None) -> CSI:
        """Classify, then regress the inverted Bellman targets; returns ``self``.

        ``expert_policy`` is not used (CSI needs only the expert's transitions).
        """
        with progress(self.verbose, "CSI: classifier, regressor, solve", 1) as advance:
            self._fit(expert_data)
            advance()
        return self

    def _fit(self, expert_data: Transitions) -> CSI:
        if not isinstance(expert_data, Transitions):
            raise DataError(
                f"expert_data: expected lstdmu.Transitions, got {type(expert_data).__name__}"
            )
        check_params(self.gamma, 0.0)
        if self.policy not in POLICIES:
            raise DataError(f"policy: expected one of {list(POLICIES)}, got {self.policy!r}")
        n_a = int(self.n_actions)
        expert_data.check_actions(n_a)
        features = as_feature_map(self.features)
        psi_sa = (
            StateAction(features, n_a) if self.reward_features is None else self.reward_features
        )
        if not isinstance(psi_sa, StateAction):
            raise DataError(f"reward_features: expected a StateAction, got {type(psi_sa).__name__}")
        clf, reg, method = self._models()
        seen = np.unique(expert_data.actions)
        if seen.size < 2:
            raise DataError(
                "expert data: expected at least 2 distinct actions for the classifier, got "
                f"only action {int(seen[0])}"
            )
        w = expert_data.weights
        x = features(expert_data.observations)
        _fit_weighted(clf, x, expert_data.actions, w, "classifier")
        policy_c = ClassifierPolicy(clf, features, n_a, method)
        n = len(expert_data)
        q_taken = policy_c.scores(expert_data.observations)[np.arange(n), expert_data.actions]
        absorbing = expert_data.terminations
        if self.truncation_as_terminal:
            absorbing = absorbing | expert_data.truncations
        q_next = np.zeros((n, n_a))
        alive = np.flatnonzero(~absorbing)
        if alive.size:
            q_next[alive] = policy_c.scores(expert_data.next_observations[alive])
        r_hat = csi_targets(q_taken, q_next, absorbing, gamma=float(self.gamma))
        obs, act, tgt, wr = csi_regression_set(
            expert_data.observations,
            expert_data.actions,
            r_hat,
            expert_data.sample_weights,
            n_a,
            heuristic=self.heuristic,
        )
        _fit_weighted(reg, psi_sa(obs, act), tgt, None if w is None else wr, "regressor")
        self.classifier_, self.regressor_ = clf, reg
        self.classifier_policy_ = policy_c
        self.scores_method_ = method
        self.targets_ = r_hat
        if isinstance(self.regressor, str) and self.regressor == "svr":  # a reward lstdmu saves
            self.reward_ = KernelStateActionReward(
                reg.support_vectors_,
                reg.dual_coef_[0],
                float(reg.intercept_[0]),
                float(self.kernel_gamma),
                psi_sa,
                gamma=float(self.gamma),
            )
        else:
            self.reward_ = StateActionReward(reg, psi_sa, gamma=float(self.gamma))
        if self.policy == "classifier":
            self.policy_ = _as_cloned(policy_c)
        else:
            self.policy_ = _solve(self.solver, self.reward_)
        return self
