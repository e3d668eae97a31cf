"""SCIRL: inverse reinforcement learning through structured classification.

Klein, Geist, Piot & Pietquin, "Inverse Reinforcement Learning through Structured
Classification", NIPS 2012. For a linear reward ``R_theta(s) = theta . phi(s)`` the
action-value function of the expert's policy is linear in ``theta``,

    Q^{pi_E}_theta(s, a) = theta . mu_E(s, a),
    mu_E(s, a) = E[sum_t gamma^t phi(s_t) | s_0 = s, a_0 = a, then pi_E]        (1)

so a linear classifier with the score function ``q_theta(s, a) = theta . mu_E(s, a)``
trained on the expert's ``(s_i, a_i)`` gives a reward: when its decision rule
``argmax_a q_theta(s, a)`` is the expert's, ``pi_E`` is greedy with respect to its own
``Q`` for ``R_theta``, hence optimal for it (policy improvement). No MDP is solved
inside the loop; the learnt reward is handed to an RL solver once, at the end.

Steps (the paper's Algorithm 1 with the settings of its experiments):

1. ``mu_E(s_i, a_i)`` by state-action LSTD-mu on the expert transitions alone, the
   bootstrap action being the expert's next action ``a_{i+1}`` (ridge 0.1)::

       A = sum_i w_i psi(s_i, a_i) (psi(s_i, a_i) - gamma c_i psi(s'_i, a_{i+1}))^T + ridge I
       B = sum_i w_i psi(s_i, a_i) (phi(s_i) + gamma term_i phi(s'_i))^T,  Xi = A^{-1} B

   (``c_i = 0`` for an absorbing transition), or by Monte Carlo along whole expert
   trajectories, ``mu_E(s_t, a_t) = sum_{k >= t} gamma^{k-t} phi(s_k)`` (plus the
   terminal state's features, once).
2. The heuristic for actions the expert did not take (no data for them):
   ``mu_E(s, a) = gamma mu_E(s, a_E)`` for ``a != a_E``.
3. The structured large-margin classifier (the paper's Eq. (4), Taskar et al. 2005)::

       J(theta) = sum_i w_i [max_a (theta . mu_E(s_i, a) + L(s_i, a)) - theta . mu_E(s_i, a_i)]
                  / sum_i w_i + (l2 / 2) ||theta||^2,       L(s_i, a) = 1[a != a_i]

   minimised by normalised subgradient steps ``theta_{t+1} = theta_t - (3 / (t + 1))
   g_t / ||g_t||`` from ``theta_0 = 0``, with
   ``g_t = sum_i w_i (mu_E(s_i, a*_i) - mu_E(s_i, a_i)) / sum_i w_i + l2 theta_t`` and
   ``a*_i`` the loss-augmented argmax (ties to the lowest action); 40 iterations,
   keeping the ``theta`` of the smallest subgradient norm.
4. ``R(s) = theta . phi(s)``; the policy from the solver (LSPI on the non-expert
   batch, or value iteration where a model exists).

Expert transitions without a next action
----------------------------------------
LSTD-mu bootstraps through ``psi(s'_i, a_{i+1})``; the next action is that of the
following transition of the same episode (checked: ``next_observations[i] ==
observations[i + 1]``). An absorbing (terminated) transition needs none. The last
transition of an episode that was cut (truncated, or the end of the batch) has
none, and ``missing_next`` says what to do with it:

- ``"raise"`` (default): a :class:`DataError` naming how many and the first index;
- ``"drop"``: left out of the LSTD-mu system (kept as a classifier sample, its
  ``mu_E`` from the fitted estimate); the count is ``n_missing_next_``;
- ``"absorbing"``: treated as the end of the episode (no bootstrap), as the
  authors' code treats a cut episode.

With ``expert_policy=`` given to ``fit``, every bootstrap action comes from that
policy instead (in expectation when it is stochastic): plain
:func:`lstdmu.lstd_mu_q` with the expert as target, which needs no ordering.

The terminal state: ``terminal="self_loop"`` (default) or ``"absorbing"``
-------------------------------------------------------------------------
The heuristic of step 2 makes the learnt reward positive along the expert's path:
the margin of step 3 asks ``theta . mu_E(s_i, a_i) - gamma theta . mu_E(s_i, a_i) >= 1``,
that is ``Q^{pi_E}_theta(s_i, a_i) >= 1 / (1 - gamma)`` at every expert state (and with
a constant feature in ``phi`` a constant reward ``theta_0 >= 1`` satisfies every margin).
The heuristic's fiction (another action only delays the expert's future) is that of a
task that never ends, where adding a constant to the reward changes no policy. Where
reaching the goal ends the episode with nothing after it (SPEC's convention, the
terminal state's features counted once), that constant is the value of *not*
ending, and the optimal policy for the learnt reward avoids the goal (on mountain car
it stays away for most of the 300 steps).

- ``"self_loop"``: the terminal state repeats forever. In ``mu_E`` its features count
  ``gamma^k phi(s_T) / (1 - gamma)`` instead of ``gamma^k phi(s_T)`` (LSTD-mu:
  ``B += gamma term_i phi(s'_i) / (1 - gamma)``; Monte Carlo likewise), and the reward
  is solved in the same MDP: LSPI on the batch's rewards
  ``r_t = R(s_t) + gamma term_t R(s'_t) / (1 - gamma)`` (no bootstrap after a
  termination), value iteration with every terminal state made a self-loop. This is
  exactly the MDP in which the goal is absorbing *and rewarding*; the authors' code
  reaches the same end by bootstrapping through the goal transition as if the episode
  went on (their LSTD-mu and LSPI have no terminal case), which, with features
  smooth over the goal region, makes that region a self-loop.
- ``"absorbing"``: SPEC's convention throughout (``mu`` counts the terminal state
  once; the solver's ``solve(reward)`` as it is). Exact when ``mu_E`` is exact at every
  action (``mu=`` callable, ``heuristic=False`` on covering data), for any solver.

``reward_`` is ``R(s) = theta . phi(s)`` in the chosen convention: to use a
``"self_loop"`` reward where the goal ends the episode, give the terminal state the
value ``R(s_T) / (1 - gamma)`` (or subtract ``R(s_T)`` from the reward when every
terminal state has the same one: then ending is worth 0 in both conventions).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._params import progress, short_repr
from ..data import Transitions
from ..errors import DataError
from ..features.design import cross, matmul
from ..features.maps import FeatureMap, StateAction, as_feature_map
from ..policies.base import TabularPolicy, greedy_actions
from ..policies.rewards import LinearReward
from ..td import exact
from ..td.lspi import lspi
from ..td.lstd import StateActionFeatureExpectation
from ..td.statistics import check_params, next_design, solve_system
from .learner import LearnerMixin

__all__ = [
    "SCIRL",
    "MarginResult",
    "expert_sa_feature_expectations",
    "montecarlo_sa_feature_expectations",
    "recorded_next_actions",
    "scirl_features",
    "solve_self_loop",
    "structured_margin",
    "terminal_weight",
]

MISSING_NEXT = ("raise", "drop", "absorbing")
TERMINAL = ("self_loop", "absorbing")


def _check_terminal(terminal: str) -> None:
    if terminal not in TERMINAL:
        raise DataError(f"terminal: expected one of {TERMINAL}, got {terminal!r}")


def terminal_weight(terminal: str, gamma: float) -> float:
    """How many times a terminal state's features count: 1 (``"absorbing"``, SPEC) or
    ``1 / (1 - gamma)`` (``"self_loop"``: the state repeats forever)."""
    _check_terminal(terminal)
    return 1.0 / (1.0 - gamma) if terminal == "self_loop" else 1.0


def _absorbing(data: Transitions, truncation_as_terminal: bool) -> np.ndarray:
    return data.terminations | data.truncations if truncation_as_terminal else data.terminations


def _check_consecutive(data: Transitions, follow: np.ndarray) -> None:
    idx = np.flatnonzero(follow)
    if idx.size == 0:
        return
    a = data.next_observations[idx].reshape(idx.size, -1)
    b = data.observations[idx + 1].reshape(idx.size, -1)
    same = np.all(a == b, axis=1)
    if not same.all():
        bad = int(idx[~same][0])
        raise DataError(
            "expert data: expected consecutive transitions within an episode "
            f"(next_observations[t] == observations[t + 1]), got a mismatch at index {bad}; "
            "mark the episode starts, or pass expert_policy to take next actions from it"
        )


def recorded_next_actions(
    data: Transitions, *, truncation_as_terminal: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """The expert's next action of every transition, from the data's own order.

    Returns ``(next_actions, missing)``, both of shape ``(n,)``: ``next_actions[t] =
    actions[t + 1]`` where transition ``t + 1`` continues the episode (its observation
    checked equal to ``next_observations[t]``), ``-1`` elsewhere; ``missing[t]`` is
    True where a non-absorbing transition has no next action (an episode cut by
    truncation or by the end of the batch).
    """
    n = len(data)
    follow = np.zeros(n, dtype=bool)
    follow[:-1] = ~data.episode_starts[1:]
    absorbing = _absorbing(data, truncation_as_terminal)
    follow &= ~absorbing
    _check_consecutive(data, follow)
    nxt = np.full(n, -1, dtype=np.int64)
    idx = np.flatnonzero(follow)
    nxt[idx] = data.actions[idx + 1]
    return nxt, ~follow & ~absorbing


def expert_sa_feature_expectations(
    data: Transitions,
    next_actions: np.ndarray | None,
    phi: FeatureMap | Any,
    psi_sa: StateAction,
    *,
    gamma: float,
    ridge: float = 0.1,
    absorbing: np.ndarray | None = None,
    terminal: str = "absorbing",
    policy: Any = None,
) -> StateActionFeatureExpectation:
    """State-action LSTD-mu with the recorded next actions as the target policy.

    The system of the module docstring (step 1): ``psi(s'_t, next_actions[t])`` in the
    bootstrap term of every transition that is not absorbing (``absorbing``, default
    ``data.terminations``; their ``next_actions`` are not read). A terminated
    transition's next state adds ``gamma w phi(s'_t)`` to ``B``, ``w`` =
    :func:`terminal_weight` (1 for ``"absorbing"``, ``1 / (1 - gamma)`` for
    ``"self_loop"``). The result's ``policy`` is None: call it with explicit actions, or
    use ``all_actions``.

    With ``policy`` (``obs -> (n,) int``, or with ``probabilities``) instead of
    ``next_actions`` (pass None), the bootstrap is ``psi(s'_t, pi(s'_t))`` (its
    expectation for a stochastic ``pi``): :func:`lstdmu.lstd_mu_q` with that target
    policy, in either terminal convention; the result's ``policy`` is it.

    Parameters
    ----------
    data : Transitions of the expert, ``n`` of them
    next_actions : ndarray of shape (n,), int
    phi : feature map ``(n, p)``
    psi_sa : StateAction with ``q`` features
    gamma, ridge : floats

    Returns
    -------
    StateActionFeatureExpectation with ``weights`` of shape ``(q, p)``.
    """
    gamma, ridge = check_params(gamma, ridge)
    if not isinstance(psi_sa, StateAction):
        raise DataError(f"psi_sa: expected a StateAction, got {type(psi_sa).__name__}")
    weight = terminal_weight(terminal, gamma)
    phi = as_feature_map(phi)
    n = len(data)
    absorb = data.terminations if absorbing is None else np.asarray(absorbing, dtype=bool)
    nxt = np.full(n, 0) if policy is not None else np.asarray(next_actions)
    if nxt.shape != (n,) or absorb.shape != (n,):
        raise DataError(
            f"next_actions, absorbing: expected shape ({n},), got {nxt.shape}, {absorb.shape}"
        )
    data.check_actions(psi_sa.n_actions)
    alive = np.flatnonzero(~absorb)
    if (
        policy is None
        and alive.size
        and (nxt[alive].min() < 0 or nxt[alive].max() >= psi_sa.n_actions)
    ):
        bad = int(alive[(nxt[alive] < 0) | (nxt[alive] >= psi_sa.n_actions)][0])
        raise DataError(
            f"next_actions: expected actions in [0, {psi_sa.n_actions}) for every "
            f"non-absorbing transition, got {int(nxt[bad])} at index {bad}"
        )
    w = data.weights
    x = psi_sa.design(data.observations, actions=data.actions)
    a = cross(x, x, w)
    if alive.size:
        nobs = data.next_observations[alive]
        if policy is not None:
            xn = next_design(psi_sa, policy, nobs)
        else:
            xn = psi_sa.design(nobs, actions=nxt[alive].astype(np.int64))
        a -= gamma * cross(x, xn, w, rows=alive)
    b = cross(x, phi.design(data.observations), w)
    term = np.flatnonzero(data.terminations)
    if term.size:
        b += (gamma * weight) * cross(x, phi.design(data.next_observations[term]), w, rows=term)
    xi, cond = solve_system(a + ridge * np.eye(a.shape[0]), b)
    return StateActionFeatureExpectation(
        xi, psi_sa, policy, gamma, cond, n, data.start_observations
    )


def montecarlo_sa_feature_expectations(
    data: Transitions, phi: FeatureMap | Any, *, gamma: float, terminal: str = "absorbing"
) -> np.ndarray:
    """``mu_E(s_t, a_t)`` of every transition by Monte Carlo along its trajectory.

    ``sum_{k=t}^{T} gamma^{k-t} phi(s_k)`` over the rest of the episode, plus
    ``gamma^{T+1-t} w phi(s'_T)`` when it ends terminated (``w`` =
    :func:`terminal_weight`: the terminal state counted once, or forever); a cut
    episode just stops (the truncated sum). Needs whole, ordered episodes (checked).
    Returns an ndarray of shape ``(n, p)``.
    """
    gamma, _ = check_params(gamma, 0.0)
    weight = terminal_weight(terminal, gamma)
    n = len(data)
    follow = np.zeros(n, dtype=bool)
    follow[:-1] = ~data.episode_starts[1:]
    follow &= ~data.terminations
    _check_consecutive(data, follow)
    fmap = as_feature_map(phi)
    g = np.array(fmap(data.observations), dtype=np.float64)
    term = np.flatnonzero(data.terminations)
    if term.size:
        g[term] += (gamma * weight) * fmap(data.next_observations[term])
    # backward over time, all positions with a successor at once per step would need
    # episode alignment; one pass in reverse order is O(n p) and simple
    for t in np.flatnonzero(follow)[::-1]:
        g[t] += gamma * g[t + 1]
    return g


def scirl_features(
    mu_taken: np.ndarray, actions: np.ndarray, n_actions: int, *, gamma: float
) -> np.ndarray:
    """The heuristic ``mu_E(s_i, a) = gamma mu_E(s_i, a_i)`` for ``a != a_i``.

    ``mu_taken`` of shape ``(n, p)`` (``mu_E(s_i, a_i)``), ``actions`` of shape ``(n,)``;
    returns ``(n, n_actions, p)``.
    """
    mu = np.asarray(mu_taken, dtype=np.float64)
    out = np.repeat((gamma * mu)[:, None, :], int(n_actions), axis=1)
    out[np.arange(len(mu)), actions] = mu
    return out


@dataclass(frozen=True)
class MarginResult:
    """What :func:`structured_margin` returns.

    Attributes
    ----------
    theta : ndarray of shape (p,)
        The iterate of smallest subgradient norm.
    gradient_norms : ndarray of shape (n_evaluated,)
        ``||g_t||`` at every iterate visited.
    best_iteration : int
        Index of ``theta`` in that sequence.
    objective : float
        ``J(theta)``.
    """

    __repr__ = short_repr

    theta: np.ndarray
    gradient_norms: np.ndarray
    best_iteration: int
    objective: float


def structured_margin(
    mus: np.ndarray,
    actions: np.ndarray,
    weights: np.ndarray | None = None,
    *,
    l2: float = 0.0,
    n_iter: int = 40,
    step: float = 3.0,
) -> MarginResult:
    """SCIRL's classifier: normalised subgradient descent on ``J(theta)`` (module doc, step 3).

    Parameters
    ----------
    mus : ndarray of shape (n, n_actions, p)
        ``mu_E(s_i, a)`` for every sample and action.
    actions : ndarray of shape (n,), int
        The expert's actions ``a_i``.
    weights : ndarray of shape (n,), optional
        Sample weights (default 1).
    l2 : float >= 0
        The L2 term ``(l2 / 2) ||theta||^2``.
    n_iter : int >= 1
        Subgradient evaluations.
    step : float > 0
        ``alpha_t = step / (t + 1)``.
    """
    m = np.asarray(mus, dtype=np.float64)
    if m.ndim != 3:
        raise DataError(f"mus: expected shape (n, n_actions, p), got {m.shape}")
    n, n_a, p = m.shape
    a = np.asarray(actions)
    if a.shape != (n,) or a.dtype.kind not in "iu" or (n and (a.min() < 0 or a.max() >= n_a)):
        raise DataError(f"actions: expected {n} integer actions in [0, {n_a}), got {a.shape}")
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (n,) or np.any(w < 0) or not w.sum() > 0:
        raise DataError(f"weights: expected {n} non-negative weights, not all 0, got {w.shape}")
    if not (np.isfinite(l2) and l2 >= 0):
        raise DataError(f"l2: expected a finite number >= 0, got {l2}")
    if int(n_iter) < 1 or not (np.isfinite(step) and step > 0):
        raise DataError(f"n_iter, step: expected >= 1 and > 0, got {n_iter}, {step}")
    w = w / w.sum()
    rows = np.arange(n)
    loss = np.ones((n, n_a))
    loss[rows, a] = 0.0
    taken = m[rows, a]  # (n, p)

    def subgradient(theta: np.ndarray) -> tuple[np.ndarray, float]:
        scores = m @ theta + loss
        best = greedy_actions(scores)
        g = w @ (m[rows, best] - taken) + l2 * theta
        obj = float(w @ (scores[rows, best] - scores[rows, a])) + 0.5 * l2 * float(theta @ theta)
        return g, obj

    theta = np.zeros(p)
    norms: list[float] = []
    best_theta, best_obj, best_t = theta, float("nan"), 0
    for t in range(int(n_iter)):
        g, obj = subgradient(theta)
        norm = float(np.linalg.norm(g))
        norms.append(norm)
        if norm < min(norms[:-1], default=np.inf):
            best_theta, best_obj, best_t = theta, obj, t
        if norm == 0.0:  # a minimiser
            break
        theta = theta - (step / (t + 1)) * g / norm
    return MarginResult(best_theta.copy(), np.asarray(norms), best_t, best_obj)


def solve_self_loop(solver: Any, reward: LinearReward) -> Any:
    """The solver's policy for ``reward`` with every terminal state a rewarding self-loop.

    - :class:`~lstdmu.irl.LSPISolver` (on ``Transitions``): LSPI on the recorded rewards
      ``r_t = R(s_t) + gamma term_t R(s'_t) / (1 - gamma)``, no bootstrap after a
      termination (``Q(s, a) = r + gamma c Q(s', pi(s'))``), which is LSTD-Q in the MDP
      whose terminal states repeat forever;
    - :class:`~lstdmu.irl.ValueIterationSolver`: value iteration on the model with
      ``P[s_T, a, s_T] = 1`` for every terminal ``s_T`` and no terminal state;
    - any other solver: its own ``solve_self_loop(reward)``.
    """
    from .solvers import LSPISolver, ValueIterationSolver

    if isinstance(solver, LSPISolver):
        data = solver.data
        if not isinstance(data, Transitions):
            raise DataError(
                "solver: expected LSPISolver.data as Transitions for terminal='self_loop' "
                f"(the terminal reward is rewritten), got {type(data).__name__}"
            )
        g = float(solver.gamma)
        r = reward(data.observations)
        term = np.flatnonzero(data.terminations)
        if term.size:
            r = r.copy()
            r[term] += g / (1.0 - g) * reward(data.next_observations[term])
        return lspi(
            data.replace(rewards=r),
            None,
            solver.psi_sa,
            gamma=g,
            ridge=solver.ridge,
            eps=solver.eps,
            max_iter=solver.max_iter,
            truncation_as_terminal=solver.truncation_as_terminal,
            stop=solver.stop,
        ).policy
    if isinstance(solver, ValueIterationSolver):
        p = np.array(solver.transition_matrix, dtype=np.float64)
        term = np.asarray(solver.terminal, dtype=bool)
        idx = np.flatnonzero(term)
        p[idx] = 0.0
        p[idx, :, idx] = 1.0
        r = np.asarray(solver.phi_matrix) @ reward.theta
        _, _, best = exact.value_iteration(p, r, solver.gamma, np.zeros(len(term), dtype=bool))
        return TabularPolicy(best, n_actions=p.shape[1])
    own = getattr(solver, "solve_self_loop", None)
    if callable(own):
        return own(reward)
    raise DataError(
        "solver: expected LSPISolver, ValueIterationSolver or an object with "
        "solve_self_loop(reward) for terminal='self_loop' (or terminal='absorbing' with "
        f"any MDP solver), got {type(solver).__name__}"
    )


def _check(est: SCIRL, expert_data: Any) -> None:
    if not isinstance(expert_data, Transitions):
        raise DataError(
            f"expert_data: expected lstdmu.Transitions, got {type(expert_data).__name__}"
        )
    if not isinstance(est.psi_sa, StateAction):
        raise DataError(f"psi_sa: expected a StateAction, got {type(est.psi_sa).__name__}")
    if not callable(est.mu) and est.mu not in ("lstd", "montecarlo"):
        raise DataError(
            f"mu: expected 'lstd', 'montecarlo' or a callable obs -> (n, n_actions, p), "
            f"got {est.mu!r}"
        )
    if est.missing_next not in MISSING_NEXT:
        raise DataError(f"missing_next: expected one of {MISSING_NEXT}, got {est.missing_next!r}")
    _check_terminal(est.terminal)
    if est.mu == "montecarlo" and not est.heuristic:
        raise DataError(
            "heuristic: expected True with mu='montecarlo' (Monte Carlo gives mu_E only at "
            "the expert's actions), got False"
        )
    if est.solver is None or not callable(getattr(est.solver, "solve", None)):
        raise DataError(
            "solver: expected an MDP solver with solve(reward) (LSPISolver, "
            f"ValueIterationSolver), got {type(est.solver).__name__}"
        )


class SCIRL(LearnerMixin):
    """Structured Classification for IRL (Klein et al. 2012; equations in the module doc).

    Parameters
    ----------
    phi : feature map, ``(n, p)``
        Reward features, ``R(s) = theta . phi(s)``.
    psi_sa : StateAction
        Features of the LSTD-mu approximation of ``mu_E(s, a)``.
    gamma : float
    solver : MDPSolver
        Turns the learnt reward into ``policy_`` (LSPISolver on the non-expert batch,
        or ValueIterationSolver on a finite model).
    mu : "lstd", "montecarlo" or callable
        How ``mu_E(s_i, a_i)`` is estimated; a callable ``obs -> (n, n_actions, p)``
        gives ``mu_E(s, a)`` at every action itself (e.g. exact, from a model; no
        heuristic then).
    ridge : float
        Of the LSTD-mu system.
    heuristic : bool
        ``mu_E(s, a != a_E) = gamma mu_E(s, a_E)``; False: the LSTD-mu estimate at every
        action (meaningful when the expert data cover the other actions).
    l2, n_iter, step : classifier settings (:func:`structured_margin`).
    missing_next : "raise", "drop" or "absorbing" (module doc).
    terminal : "self_loop" (default) or "absorbing"
        The terminal state repeats forever, in ``mu_E`` and in the solve, or is counted
        once (SPEC); module doc. With the heuristic only ``"self_loop"`` is consistent.
    truncation_as_terminal : bool

    Attributes (after ``fit``)
    --------------------------
    reward_ : LinearReward, in the ``terminal`` convention
    policy_ : the solver's policy for ``reward_`` (in that convention)
    theta_ : ndarray of shape (p,)
    mu_expert_ : ndarray of shape (n, n_actions, p), the classifier's inputs
    mu_estimate_ : StateActionFeatureExpectation or None (Monte Carlo)
    classifier_ : MarginResult
    n_missing_next_ : int, transitions without a next action (see ``missing_next``)
    training_error_ : float, weighted share of samples the classifier gets wrong
    """

    def __init__(
        self,
        phi: Any,
        *,
        psi_sa: StateAction,
        gamma: float,
        solver: Any,
        mu: str = "lstd",
        ridge: float = 0.1,
        heuristic: bool = True,
        l2: float = 0.0,
        n_iter: int = 40,
        step: float = 3.0,
        missing_next: str = "raise",
        terminal: str = "self_loop",
        truncation_as_terminal: bool = False,
        verbose: bool = False,
    ) -> None:
        self.phi = phi
        self.psi_sa = psi_sa
        self.verbose = verbose
        self.gamma = gamma
        self.solver = solver
        self.mu = mu
        self.ridge = ridge
        self.heuristic = heuristic
        self.l2 = l2
        self.n_iter = n_iter
        self.step = step
        self.missing_next = missing_next
        self.terminal = terminal
        self.truncation_as_terminal = truncation_as_terminal

    @classmethod
    def from_problem(cls, problem: Any, **options: Any) -> SCIRL:
        """SCIRL on a :class:`~lstdmu.irl.BatchProblem`: ``mu_E`` by LSTD-mu on the expert
        transitions, the reward solved by LSPI on the whole batch, both with the goal a
        rewarding self-loop (``terminal="self_loop"``, the default); an episode's last
        transition without a next action is dropped from the LSTD-mu system (counted)."""
        solver = problem.mdp_solver()
        options = {"missing_next": "drop", "ridge": problem.ridge, **options}
        return cls(
            problem.phi,
            psi_sa=problem.psi_sa,
            gamma=problem.gamma,
            solver=solver,
            truncation_as_terminal=problem.truncation_as_terminal,
            **options,
        )

    def _mu_taken(self, data: Transitions, expert_policy: Any) -> tuple[np.ndarray, Any, int]:
        """``mu_E`` at every expert sample (all actions or the taken ones), the estimate,
        and the number of transitions without a next action."""
        phi = as_feature_map(self.phi)
        if callable(self.mu):
            out = np.asarray(self.mu(data.observations), dtype=np.float64)
            want = (len(data), self.psi_sa.n_actions)
            if out.ndim != 3 or out.shape[:2] != want:
                raise DataError(f"mu(observations): expected shape {(*want, 'p')}, got {out.shape}")
            return out, None, 0
        if self.mu == "montecarlo":
            mc = montecarlo_sa_feature_expectations(
                data, phi, gamma=self.gamma, terminal=self.terminal
            )
            return mc, None, 0
        if expert_policy is not None:
            est = expert_sa_feature_expectations(
                data,
                None,
                phi,
                self.psi_sa,
                gamma=self.gamma,
                ridge=self.ridge,
                absorbing=_absorbing(data, self.truncation_as_terminal),
                terminal=self.terminal,
                policy=expert_policy,
            )
            n_missing = 0
        else:
            nxt, missing = recorded_next_actions(
                data, truncation_as_terminal=self.truncation_as_terminal
            )
            n_missing = int(missing.sum())
            absorbing = _absorbing(data, self.truncation_as_terminal)
            system = data
            if n_missing and self.missing_next == "raise":
                first = int(np.flatnonzero(missing)[0])
                raise DataError(
                    "expert data: expected a next action (the following transition of the "
                    "episode) for every non-terminated transition, got "
                    f"{n_missing} without one (first at index {first}: an episode cut by "
                    "truncation or by the end of the batch); pass missing_next='drop' or "
                    "'absorbing', or expert_policy"
                )
            if n_missing and self.missing_next == "absorbing":
                absorbing = absorbing | missing
            elif n_missing:  # drop: out of the system only
                keep = ~missing
                if not keep.any():
                    raise DataError(
                        "expert data: expected at least one transition with a next action "
                        f"or a termination for LSTD-mu, got none of {len(data)}"
                    )
                system, nxt, absorbing = data[keep], nxt[keep], absorbing[keep]
            est = expert_sa_feature_expectations(
                system,
                nxt,
                phi,
                self.psi_sa,
                gamma=self.gamma,
                ridge=self.ridge,
                absorbing=absorbing,
                terminal=self.terminal,
            )
        if self.heuristic:
            taken = matmul(self.psi_sa.design(data.observations, actions=data.actions), est.weights)
            return taken, est, n_missing
        return est.all_actions(data.observations), est, n_missing

    def fit(self, expert_data: Transitions, *, expert_policy: Any = None) -> SCIRL:
        """Learn ``theta`` from the expert's transitions; returns ``self``.

        ``expert_policy``: the expert itself, if known, as the target policy of LSTD-mu
        (every bootstrap action from it).
        """
        _check(self, expert_data)
        check_params(self.gamma, self.ridge)
        expert_data.check_actions(self.psi_sa.n_actions)
        with progress(self.verbose, "SCIRL: mu_E, classifier, solve", 3) as advance:
            mu, est, n_missing = self._mu_taken(expert_data, expert_policy)
            if mu.ndim == 2:
                mu = scirl_features(
                    mu, expert_data.actions, self.psi_sa.n_actions, gamma=self.gamma
                )
            advance()
            res = structured_margin(
                mu,
                expert_data.actions,
                expert_data.weights,
                l2=self.l2,
                n_iter=self.n_iter,
                step=self.step,
            )
            advance()
            self._fit_rest(expert_data, mu, est, n_missing, res)
            advance()
        return self

    def _fit_rest(self, expert_data: Any, mu: Any, est: Any, n_missing: int, res: Any) -> None:
        self.mu_expert_ = mu
        self.mu_estimate_ = est
        self.n_missing_next_ = n_missing
        self.classifier_ = res
        self.theta_ = res.theta
        w = expert_data.sample_weights
        wrong = greedy_actions(mu @ res.theta) != expert_data.actions
        self.training_error_ = float(w @ wrong / w.sum())
        self.reward_ = LinearReward(
            res.theta, as_feature_map(self.phi), terminal=self.terminal, gamma=float(self.gamma)
        )
        if self.terminal == "self_loop":
            self.policy_ = solve_self_loop(self.solver, self.reward_)
        else:
            self.policy_ = self.solver.solve(self.reward_)
