"""Policies: callables from observations to integer actions.

A deterministic policy is any callable ``pi(obs) -> actions``. A stochastic one
also has ``probabilities(obs)`` (used in expectation by the off-policy estimators)
and ``sample(obs, rng)``.

One observation or a batch
--------------------------
Every policy here accepts one observation as Gymnasium gives it (an int for a
``Discrete`` space, an array of shape ``obs_shape`` for a ``Box``) and then
returns one ``int``, or a batch ``(n, *obs_shape)`` and then returns ``(n,)``
int64 actions. :func:`split_batch` decides from the observation's shape and the
policy's ``observation_shape``, which comes from its feature map (``()`` for
``Tabular``, ``(d,)`` for ``RBF`` and ``Fourier`` in ``d`` dimensions):

- ``shape == observation_shape``: one observation;
- ``shape == (n, *observation_shape)``: a batch; so are ``(n, 1)`` where one
  observation is a scalar and ``(n,)`` where it is ``(1,)`` (the forms the
  feature maps accept), hence for a 1-d Box ``(1,)`` is one observation and
  ``(1, 1)`` a batch of one;
- ``observation_shape`` unknown (``None``: a greedy policy over a user's callable
  feature map, a ``ConstantPolicy`` or ``UniformPolicy`` not given
  ``observation_shape=``): a 0-d observation is one, anything else a batch
  along its first axis.

Any other shape is a :class:`~lstdmu.DataError`. A one-observation call gives
exactly the action of the one-row batch ``obs[None]`` (it is computed so).

:class:`Actor` turns anything accepted as a policy (these; a plain
``obs -> action`` callable written for one Gymnasium observation or for a batch;
an object with ``sample``; ``"random"``; a mixture) into one function of a
batch; :func:`lstdmu.collect`, :func:`lstdmu.rollout` and
:func:`lstdmu.evaluate` act through it.
"""

from __future__ import annotations

import functools
import inspect
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import DataError
from ..features.design import matmul
from ..features.maps import RBF, Fourier, Tabular

__all__ = [
    "Actor",
    "ConstantPolicy",
    "GreedyBank",
    "GreedyPolicy",
    "MixturePolicy",
    "Policy",
    "QPolicy",
    "TabularPolicy",
    "TabularStochasticPolicy",
    "UniformPolicy",
    "act",
    "check_action",
    "check_actions",
    "check_fits",
    "feature_observation_shape",
    "greedy_actions",
    "policy_name",
    "split_batch",
]


# ------------------------------------------------------------------ helpers
def policy_name(policy: Any) -> str:
    """How errors name a policy: a function's qualified name, else its ``repr`` (cut at 80)."""
    if isinstance(policy, functools.partial):
        return f"partial({policy_name(policy.func)})"
    if inspect.isfunction(policy) or inspect.ismethod(policy) or inspect.isbuiltin(policy):
        return getattr(policy, "__qualname__", policy.__name__)
    try:
        text = repr(policy)
    except Exception:  # a user's broken __repr__ must not hide the real error
        text = f"<{type(policy).__name__}>"
    return text if len(text) <= 80 else text[:77] + "..."


def _describe_value(x: Any) -> str:
    if isinstance(x, np.ndarray):
        return f"a {x.dtype} array of shape {x.shape}"
    text = repr(x)
    return f"{type(x).__name__} {text if len(text) <= 40 else text[:37] + '...'}"


def check_actions(actions: Any, n: int, n_actions: int | None, who: str = "policy") -> np.ndarray:
    """Validate a policy's output on a batch: ``n`` integer actions in ``[0, n_actions)``."""
    try:
        a = np.asarray(actions)
    except ValueError:  # a ragged sequence
        raise DataError(
            f"{who}: expected {n} integer actions of shape ({n},), got {_describe_value(actions)}"
        ) from None
    if a.shape != (n,) or a.dtype.kind not in "iu":
        raise DataError(
            f"{who}: expected {n} integer actions of shape ({n},), got {a.dtype} {a.shape}"
        )
    if n and n_actions is not None and (a.min() < 0 or a.max() >= n_actions):
        bad = a[(a < 0) | (a >= n_actions)][0]
        raise DataError(f"{who}: expected actions in [0, {n_actions}), got {bad}")
    return a.astype(np.int64, copy=False)


def _is_integer(x: Any) -> bool:
    if isinstance(x, np.ndarray) and x.shape == ():
        x = x[()]
    return isinstance(x, int | np.integer) and not isinstance(x, bool | np.bool_)


def check_action(action: Any, n_actions: int | None, who: str = "policy") -> int:
    """Validate a policy's output on one observation: an integer (not a bool) in range."""
    if not _is_integer(action):
        raise DataError(f"{who}: expected one integer action, got {_describe_value(action)}")
    a = int(action[()] if isinstance(action, np.ndarray) else action)
    if n_actions is not None and not 0 <= a < n_actions:
        raise DataError(f"{who}: expected actions in [0, {n_actions}), got {a}")
    return a


def split_batch(
    observations: Any, observation_shape: tuple[int, ...] | None, who: str = "policy"
) -> tuple[np.ndarray, bool]:
    """``(batch, single)``: the observations as a batch, and whether one was given.

    The rule of the module docstring: one observation has ``observation_shape``
    (or is 0-d when that is unknown), a batch has one more leading axis.
    """
    x = np.asarray(observations)
    shape = observation_shape
    if shape is None:
        return (x[None], True) if x.ndim == 0 else (x, False)
    shape = tuple(shape)
    if x.shape == shape:
        return x[None], True
    if x.shape[1:] == shape and x.ndim == len(shape) + 1:
        return x, False
    if shape == () and x.ndim == 2 and x.shape[1] == 1:
        return x[:, 0], False
    if shape == (1,) and x.ndim == 1:
        return x[:, None], False
    batch = "(" + ", ".join(["n", *map(str, shape)]) + ("," if not shape else "") + ")"
    raise DataError(
        f"{who}: expected one observation of shape {shape} or a batch of shape {batch}, "
        f"got shape {x.shape}"
    )


def feature_observation_shape(fmap: Any) -> tuple[int, ...] | None:
    """Shape of one observation of a feature map: ``()`` for Tabular, ``(d,)`` for RBF and
    Fourier, else its ``observation_shape`` attribute if it has one, else None (unknown)."""
    shape = getattr(fmap, "observation_shape", None)
    if shape is not None:
        return tuple(int(s) for s in shape)
    if isinstance(fmap, Tabular):
        return ()
    if isinstance(fmap, RBF):
        return (int(fmap.centers.shape[1]),)
    if isinstance(fmap, Fourier):
        return (len(fmap.low),)
    return None


def _shape_arg(shape: Any) -> tuple[int, ...] | None:
    return None if shape is None else tuple(int(s) for s in np.atleast_1d(shape))


TIE_TOLERANCE = 1e-9


def greedy_actions(q: np.ndarray, tol: float = TIE_TOLERANCE) -> np.ndarray:
    """Row-wise argmax of ``q`` (n, A); values within ``tol`` (relative) of the best tie,
    and ties go to the lowest action, so rounding noise cannot pick among equals."""
    q = np.asarray(q, dtype=np.float64)
    n, n_a = q.shape
    if n_a > 8:
        best = q.max(axis=1, keepdims=True)
        return np.argmax(q >= best - tol * np.maximum(1.0, np.abs(best)), axis=1).astype(np.int64)
    # few actions: column by column (row-wise reductions over 2-8 columns are slow)
    best = q[:, 0].copy()
    for a in range(1, n_a):
        np.maximum(best, q[:, a], out=best)
    threshold = best - tol * np.maximum(1.0, np.abs(best))
    out = np.full(n, n_a - 1, dtype=np.int64)
    for a in range(n_a - 2, -1, -1):  # the lowest tied action is written last
        out[q[:, a] >= threshold] = a
    return out


# ------------------------------------------------------------------ policies
class Policy:
    """Base of the policies here: ``n_actions`` and ``observation_shape`` (None if unknown),
    and one observation or a batch as the module docstring says."""

    n_actions: int | None = None
    observation_shape: tuple[int, ...] | None = None

    def _split(self, observations: Any) -> tuple[np.ndarray, bool]:
        return split_batch(observations, self.observation_shape, type(self).__name__)


class QPolicy(Policy):
    """Base of the greedy policies of a ``Q``: a subclass gives ``_q(batch) -> (n, n_actions)``;
    ``pi(s) = argmax_a Q(s, a)``, ties broken by the lowest action index."""

    def _q(self, batch: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def q_values(self, observations: np.ndarray) -> np.ndarray:
        """``Q(s, a)`` for every action: ``(n, n_actions)``, or ``(n_actions,)`` for one ``s``."""
        x, single = self._split(observations)
        q = self._q(x)
        return q[0] if single else q

    def __call__(self, observations: np.ndarray) -> np.ndarray | int:
        x, single = self._split(observations)
        a = greedy_actions(self._q(x))
        return int(a[0]) if single else a


class GreedyPolicy(QPolicy):
    """``pi(s) = argmax_a w . psi(s, a)``, ties broken by the lowest action index.

    Parameters
    ----------
    weights : ndarray of shape (k * n_actions,)
    psi_sa : lstdmu.features.StateAction
    observation_shape : tuple, optional
        Shape of one observation, when the base feature map cannot tell it (a
        user's callable); taken from the feature map otherwise.
    """

    def __init__(self, weights: np.ndarray, psi_sa: Any, *, observation_shape: Any = None) -> None:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (psi_sa.n_features,):
            raise DataError(
                f"GreedyPolicy: expected weights of shape ({psi_sa.n_features},), got {w.shape}"
            )
        self.weights, self.psi_sa, self.n_actions = w, psi_sa, psi_sa.n_actions
        shape = _shape_arg(observation_shape)
        self.observation_shape = (
            shape if shape is not None else feature_observation_shape(psi_sa.base)
        )

    def _q(self, batch: np.ndarray) -> np.ndarray:
        base = self.psi_sa.base.design(batch)
        return matmul(base, self.weights.reshape(self.n_actions, -1).T)

    def __repr__(self) -> str:
        return f"GreedyPolicy({self.psi_sa!r})"


class TabularPolicy(Policy):
    """A deterministic policy over integer states given as a table ``actions[s]``.

    One observation is a scalar state; a batch is ``(n,)`` (or ``(n, 1)``).
    """

    observation_shape = ()

    def __init__(self, actions: np.ndarray, n_actions: int | None = None) -> None:
        a = np.asarray(actions)
        if a.ndim != 1 or a.dtype.kind not in "iu":
            raise DataError(
                f"TabularPolicy: expected integer actions of shape (S,), got {a.dtype} {a.shape}"
            )
        self.table = a.astype(np.int64)
        self.n_actions = int(a.max()) + 1 if n_actions is None else int(n_actions)
        check_actions(self.table, len(self.table), self.n_actions, "TabularPolicy")

    @property
    def n_states(self) -> int:
        return len(self.table)

    def __call__(self, observations: np.ndarray) -> np.ndarray | int:
        s, single = self._split(observations)
        if s.dtype.kind not in "iu" or (s.size and (s.min() < 0 or s.max() >= len(self.table))):
            raise DataError(
                f"TabularPolicy: expected states in [0, {len(self.table)}), got {s[:5]}"
            )
        a = self.table[s]
        return int(a[0]) if single else a

    def __repr__(self) -> str:
        return f"TabularPolicy({len(self.table)} states, {self.n_actions} actions)"


class ConstantPolicy(Policy):
    """The same action everywhere (``pi^(0)`` of the apprenticeship loop: action 0).

    ``observation_shape`` (optional) tells one observation from a batch for a Box
    space; without it only a 0-d observation counts as one.
    """

    def __init__(
        self, action: int = 0, n_actions: int | None = None, *, observation_shape: Any = None
    ) -> None:
        self.action, self.n_actions = int(action), n_actions
        self.observation_shape = _shape_arg(observation_shape)

    def __call__(self, observations: np.ndarray) -> np.ndarray | int:
        x, single = self._split(observations)
        return self.action if single else np.full(len(x), self.action, dtype=np.int64)

    def __repr__(self) -> str:
        return f"ConstantPolicy({self.action})"


class UniformPolicy(Policy):
    """Uniformly random actions (a stochastic policy: call ``sample(obs, rng)``).

    On one observation ``sample`` returns one int, the draw of the one-row batch;
    ``probabilities`` returns ``(n_actions,)``.
    """

    def __init__(self, n_actions: int, *, observation_shape: Any = None) -> None:
        self.n_actions = int(n_actions)
        self.observation_shape = _shape_arg(observation_shape)

    def probabilities(self, observations: np.ndarray) -> np.ndarray:
        x, single = self._split(observations)
        p = np.full((len(x), self.n_actions), 1.0 / self.n_actions)
        return p[0] if single else p

    def sample(self, observations: np.ndarray, rng: np.random.Generator) -> np.ndarray | int:
        x, single = self._split(observations)
        a = rng.integers(self.n_actions, size=len(x)).astype(np.int64)
        return int(a[0]) if single else a

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        raise DataError("UniformPolicy is stochastic: call sample(observations, rng)")

    def __repr__(self) -> str:
        return f"UniformPolicy({self.n_actions})"


class TabularStochasticPolicy(Policy):
    """A stochastic policy over integer states, ``probs[s, a] = pi(a | s)`` (LPAL's).

    One observation is a scalar state (``sample`` returns one int, ``probabilities``
    ``(n_actions,)``); a batch is ``(n,)``.
    """

    observation_shape = ()

    def __init__(self, probs: np.ndarray) -> None:
        p = np.asarray(probs, dtype=np.float64)
        if p.ndim != 2 or not np.all(np.isfinite(p)) or np.any(p < 0):
            raise DataError(
                f"TabularStochasticPolicy: expected (S, A) non-negative probabilities, got "
                f"shape {p.shape}"
            )
        if not np.allclose(p.sum(axis=1), 1.0):
            raise DataError("TabularStochasticPolicy: expected rows summing to 1")
        self.table, self.n_actions = p, p.shape[1]

    @property
    def n_states(self) -> int:
        return len(self.table)

    def _states(self, observations: Any) -> tuple[np.ndarray, bool]:
        s, single = self._split(observations)
        if s.dtype.kind not in "iu" or (s.size and (s.min() < 0 or s.max() >= len(self.table))):
            raise DataError(
                f"TabularStochasticPolicy: expected states in [0, {len(self.table)}), got {s[:5]}"
            )
        return s, single

    def probabilities(self, observations: np.ndarray) -> np.ndarray:
        s, single = self._states(observations)
        p = self.table[s]
        return p[0] if single else p

    def sample(self, observations: np.ndarray, rng: np.random.Generator) -> np.ndarray | int:
        s, single = self._states(observations)
        p = self.table[s]
        u = rng.random((len(p), 1))
        a = np.minimum((p.cumsum(axis=1) < u).sum(axis=1), self.n_actions - 1).astype(np.int64)
        return int(a[0]) if single else a

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        raise DataError("TabularStochasticPolicy is stochastic: call sample(observations, rng)")

    def __repr__(self) -> str:
        return f"TabularStochasticPolicy({len(self.table)} states, {self.n_actions} actions)"


class GreedyBank:
    """Many greedy policies on one state-action basis, evaluated together.

    Row ``i`` of a batch follows policy ``groups[i]``: one vectorised call acts for
    every policy, which is what batched evaluation of many runs needs.
    ``act_grouped(obs, group)`` on one observation and an int group returns one int.
    """

    def __init__(self, policies: list[GreedyPolicy]) -> None:
        if not policies:
            raise DataError("GreedyBank: expected at least one GreedyPolicy, got none")
        psi_sa = policies[0].psi_sa
        if any(not isinstance(p, GreedyPolicy) or p.psi_sa is not psi_sa for p in policies):
            raise DataError("GreedyBank: expected GreedyPolicy objects sharing one psi_sa")
        self.psi_sa, self.n_actions = psi_sa, psi_sa.n_actions
        self.observation_shape = policies[0].observation_shape
        self.components = list(policies)
        # (C, n_actions, k): W[c, a] are the weights of action a's block
        self.stacked = np.stack([p.weights.reshape(self.n_actions, -1) for p in policies])

    def act_on_features(self, features: np.ndarray, groups: np.ndarray) -> np.ndarray:
        """Greedy actions from base features ``(n, k)`` with row ``i`` using ``groups[i]``."""
        g = np.asarray(groups)
        if g.size > 1 and np.all(g[1:] >= g[:-1]):
            # rows sorted by policy (as rollouts keep them): one product per policy's block
            cuts = np.flatnonzero(g[1:] != g[:-1]) + 1
            q = np.empty((len(g), self.n_actions))
            for lo, hi in zip([0, *cuts.tolist()], [*cuts.tolist(), len(g)], strict=True):
                q[lo:hi] = features[lo:hi] @ self.stacked[g[lo]].T
            return greedy_actions(q)
        return greedy_actions(np.einsum("nk,nak->na", features, self.stacked[g]))

    def act_grouped(self, observations: np.ndarray, groups: Any) -> np.ndarray | int:
        x, single = split_batch(observations, self.observation_shape, "GreedyBank")
        g = np.asarray(groups)
        if g.shape != (len(x),) and not (single and g.ndim == 0):
            raise DataError(
                f"GreedyBank: expected groups of shape ({len(x)},), got shape {g.shape}"
            )
        g = g.reshape(len(x))
        if g.dtype.kind not in "iu" or (g.size and (g.min() < 0 or g.max() >= len(self.stacked))):
            raise DataError(
                f"GreedyBank: expected integer groups in [0, {len(self.stacked)}), got {g[:5]}"
            )
        a = self.act_on_features(self.psi_sa.base(x), g)
        return int(a[0]) if single else a

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        raise DataError("GreedyBank acts per group: use act_grouped(observations, groups)")

    def __repr__(self) -> str:
        return f"GreedyBank({len(self.components)} policies, {self.psi_sa!r})"


class MixturePolicy:
    """Abbeel & Ng's mixed policy: one component drawn per episode with probabilities ``weights``.

    ``rollout``, ``collect`` and ``evaluate`` draw the component of each episode
    at its start (:meth:`draw`); each component acts on one observation or a
    batch. As a plain callable (without an episode) it is undefined, so it raises.
    """

    def __init__(self, components: Sequence[Any], weights: np.ndarray) -> None:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (len(components),) or np.any(w < 0) or not np.isclose(w.sum(), 1.0):
            raise DataError(
                f"MixturePolicy: expected {len(components)} non-negative weights summing to 1, "
                f"got {w}"
            )
        self.components, self.weights = list(components), w

    @property
    def observation_shape(self) -> tuple[int, ...] | None:
        """The components' common observation shape (None if one is unknown or they differ)."""
        shapes = {getattr(c, "observation_shape", None) for c in self.components}
        return shapes.pop() if len(shapes) == 1 else None

    def draw(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """The component index of each of ``n`` episodes."""
        return rng.choice(len(self.components), size=int(n), p=self.weights)

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        raise DataError(
            "MixturePolicy draws one component per episode: use lstdmu.evaluate, lstdmu.collect "
            "or lstdmu.rollout, or draw() and call the components"
        )

    def __repr__(self) -> str:
        return f"MixturePolicy({len(self.components)} components, weights={self.weights.round(3)})"


# ------------------------------------------------------------------ acting
def act(
    policy: Any,
    obs: np.ndarray,
    rng: np.random.Generator | None,
    n_actions: int | None,
    who: str = "policy",
) -> np.ndarray:
    """Actions of ``policy`` on a batch: sampled if stochastic (needs ``rng``)."""
    sample = getattr(policy, "sample", None)
    if callable(sample):
        if rng is None:
            raise DataError(f"{who}: a stochastic policy needs a numpy.random.Generator")
        out = sample(obs, rng)
    else:
        out = policy(obs)
    return check_actions(out, len(obs), n_actions, who)


class Actor:
    """Anything accepted as a policy, as one function of a batch of observations.

    ``actor(obs, rng=None, components=None) -> (n,) int64`` for ``obs`` of shape
    ``(n, *obs_shape)``. Accepted:

    - ``"random"``: uniform actions from ``rng``;
    - an object with ``sample(obs, rng)`` (stochastic), a policy of this module,
      a bank with ``act_grouped(obs, groups)`` (``components`` are the groups);
    - a :class:`MixturePolicy`: row ``i`` acts with component ``components[i]``,
      which the caller draws once per episode;
    - any other callable, written either for a batch or for one Gymnasium
      observation. The first call decides which (a *probe*): the callable is
      called on the batch, and if it returns an array of shape ``(n,)`` it is a
      batch policy from then on. Otherwise (it raised, or returned anything
      else, e.g. one int) it is called on the batch's first observation; if
      that returns one integer it is a one-observation policy, called row by
      row from then on. If not, a :class:`DataError` names the policy and says
      what each call gave. So a one-observation callable is called once more
      than it acts at the first step.

    Every output is checked: integers (not bools) in ``[0, n_actions)``, one per
    row; anything else is a ``DataError`` naming the policy.
    """

    def __init__(self, policy: Any, n_actions: int | None = None) -> None:
        self.policy = policy
        self.n_actions = None if n_actions is None else int(n_actions)
        self.name = policy_name(policy)
        self.who = f"{self.name}: policy"  # errors name the policy, then the field
        self.components: list[Actor] = []
        if isinstance(policy, str):
            if policy != "random":
                raise DataError(
                    f"policy: expected a callable or 'random' (or a policy object), got {policy!r}"
                )
            if self.n_actions is None:
                raise DataError("policy 'random': expected a known number of actions, got none")
            self.kind = "random"
        elif isinstance(policy, MixturePolicy):
            self.kind = "mixture"
            self.components = [Actor(c, n_actions) for c in policy.components]
        elif callable(getattr(policy, "act_grouped", None)):
            self.kind = "bank"
        elif callable(getattr(policy, "sample", None)):
            self.kind = "stochastic"
        elif isinstance(policy, Policy):
            self.kind = "batch"
        elif callable(policy):
            self.kind = "probe"
        else:
            raise DataError(
                "policy: expected a callable, an object with sample(obs, rng), a policy object "
                f"or 'random', got {type(policy).__name__}"
            )

    @property
    def uses_rng(self) -> bool:
        """Whether the actions are drawn from ``rng`` (per step, not per episode)."""
        if self.kind == "mixture":
            return any(c.uses_rng for c in self.components)
        return self.kind in ("random", "stochastic")

    def __call__(
        self,
        observations: np.ndarray,
        rng: np.random.Generator | None = None,
        components: np.ndarray | None = None,
    ) -> np.ndarray:
        obs = np.asarray(observations)
        n = len(obs)
        kind = self.kind
        if kind in ("mixture", "bank") and components is None:
            raise DataError(
                f"{self.who}: expected the component of each row (one drawn per episode), got none"
            )
        if kind == "random":
            if rng is None:
                raise DataError("policy 'random': expected a numpy.random.Generator, got none")
            return rng.integers(self.n_actions, size=n).astype(np.int64)
        if kind == "stochastic":
            return act(self.policy, obs, rng, self.n_actions, self.who)
        if kind == "batch":
            return check_actions(self.policy(obs), n, self.n_actions, self.who)
        if kind == "single":
            return np.array([check_action(self.policy(o), self.n_actions, self.who) for o in obs],
                            dtype=np.int64)  # fmt: skip
        if kind == "probe":
            return self._probe(obs)
        comps = np.asarray(components)
        if comps.shape != (n,):
            raise DataError(f"{self.who}: expected components of shape ({n},), got {comps.shape}")
        if kind == "bank":
            return check_actions(self.policy.act_grouped(obs, comps), n, self.n_actions, self.who)
        out = np.empty(n, dtype=np.int64)
        for c in np.unique(comps):
            rows = comps == c
            out[rows] = self.components[int(c)](obs[rows], rng)
        return out

    def _probe(self, obs: np.ndarray) -> np.ndarray:
        n = len(obs)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a one-observation callable may warn on a batch
            try:
                out, err = self.policy(obs), None
            except Exception as exc:  # any failure of the user's code on a batch: try one
                out, err = None, exc
        if err is None:
            try:
                arr = np.asarray(out)
            except ValueError:
                arr = None
            if arr is not None and arr.shape == (n,):
                self.kind = "batch"
                return check_actions(arr, n, self.n_actions, self.who)
        on_batch = (
            f"raised {type(err).__name__}: {err}" if err is not None
            else f"returned {_describe_value(out)}"
        )  # fmt: skip
        expected = (
            f"{self.who}: expected a function of a batch of observations {obs.shape} returning "
            f"({n},) integer actions, or of one observation {obs.shape[1:]} returning one "
            f"integer; on the batch it {on_batch}"
        )
        try:
            one = self.policy(obs[0])
        except Exception as exc:
            raise DataError(
                f"{expected}, on one observation it raised {type(exc).__name__}: {exc}"
            ) from exc
        if not _is_integer(one):
            raise DataError(f"{expected}, on one observation it returned {_describe_value(one)}")
        self.kind = "single"
        first = check_action(one, self.n_actions, self.who)
        rest = [check_action(self.policy(o), self.n_actions, self.who) for o in obs[1:]]
        return np.array([first, *rest], dtype=np.int64)


def _n_states(policy: Any) -> int | None:
    if isinstance(policy, TabularPolicy | TabularStochasticPolicy):
        return policy.n_states
    psi_sa = getattr(policy, "psi_sa", None)
    base = getattr(psi_sa, "base", None)
    return base.n_states if isinstance(base, Tabular) else None


def check_fits(policy: Any, observation_space: Any, action_space: Any) -> None:
    """:class:`DataError` unless ``policy`` fits an environment's (single) spaces.

    Checked where the policy knows them: its action count (``n_actions``, or a
    ``ConstantPolicy``'s action) against the Discrete ``action_space.n``; its
    ``observation_shape`` against ``observation_space.shape``; a tabular policy's
    states against a ``Discrete(n)`` observation space (states ``0 .. n-1``). A
    mixture is checked component by component. What a policy does not tell (a
    plain callable) is left to the first call (:class:`Actor`'s probe).
    """
    if isinstance(policy, MixturePolicy):
        for i, c in enumerate(policy.components):
            try:
                check_fits(c, observation_space, action_space)
            except DataError as exc:
                raise DataError(f"MixturePolicy component {i}: {exc}") from None
        return
    if isinstance(policy, str) or not hasattr(policy, "observation_shape"):
        return
    who = policy_name(policy)
    n_env = int(action_space.n)
    n_pol = getattr(policy, "n_actions", None)
    if n_pol is not None and int(n_pol) != n_env:
        raise DataError(
            f"{who}: expected an environment with {n_pol} actions, got action space "
            f"{action_space} ({n_env} actions)"
        )
    if isinstance(policy, ConstantPolicy) and not 0 <= policy.action < n_env:
        raise DataError(
            f"{who}: expected an environment with more than {policy.action} actions, got action "
            f"space {action_space}"
        )
    want = policy.observation_shape
    got = getattr(observation_space, "shape", None)
    if want is not None and (got is None or tuple(got) != tuple(want)):
        raise DataError(
            f"{who}: expected observations of shape {tuple(want)}, got observation space "
            f"{observation_space} (shape {got})"
        )
    n_states = _n_states(policy)
    if n_states is not None:
        n_obs, start = getattr(observation_space, "n", None), getattr(observation_space, "start", 0)
        if n_obs is None or int(n_obs) != n_states or int(start) != 0:
            raise DataError(
                f"{who}: expected a Discrete({n_states}) observation space (states 0 to "
                f"{n_states - 1}), got {observation_space}"
            )
