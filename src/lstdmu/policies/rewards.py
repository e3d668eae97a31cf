"""Linearly parameterised rewards: ``R(s) = theta . phi(s)`` (Abbeel & Ng 2004) and
``R(s, a) = theta . psi(s, a)`` (CSI's regression on state-action features), and CSI's
kernel regression ``R(s, a) = sum_i c_i exp(-g ||psi(s, a) - x_i||^2) + b``.

A learnt reward carries the convention it was learnt under, so that it can be
optimised again (:func:`lstdmu.solve`) or handed to an online agent
(:class:`lstdmu.interaction.wrappers.LearntReward`) with the same meaning:

- ``terminal``: how a terminal state ``s_T`` (the one a ``terminated`` transition
  lands in) is counted. ``"absorbing"`` (SPEC 2, the default): once, ``gamma^T R(s_T)``,
  nothing after it. ``"self_loop"`` (SCIRL's and MWAL's option): it repeats forever,
  ``gamma^T R(s_T) / (1 - gamma)``. A state-action reward ``R(s, a)`` has no term for
  ``s_T`` (no action is taken there).
- ``gamma``: the discount it was learnt with (None when unknown, as in files of older
  versions); the terminal term depends on it.

:func:`transition_rewards` turns either into one reward per transition ``r_t``, with
``sum_t gamma^t r_t`` the return the reward defines.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import registry
from ..errors import DataError
from ..features.design import matmul
from ..features.maps import (
    FeatureMap,
    StateAction,
    as_feature_map,
    described_size,
    known_n_features,
)
from . import _data

__all__ = [
    "TERMINAL_CONVENTIONS",
    "KernelStateActionReward",
    "LinearReward",
    "LinearStateActionReward",
    "transition_rewards",
]

TERMINAL_CONVENTIONS = ("absorbing", "self_loop")


def check_convention(terminal: Any, gamma: Any, who: str) -> tuple[str, float | None]:
    """Validate a reward's ``terminal`` convention and its ``gamma`` (None or in [0, 1))."""
    if terminal not in TERMINAL_CONVENTIONS:
        raise DataError(
            f"{who}: terminal: expected one of {TERMINAL_CONVENTIONS}, got {terminal!r}"
        )
    if gamma is None:
        return terminal, None
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float, np.floating)):
        raise DataError(f"{who}: gamma: expected a discount in [0, 1) or None, got {gamma!r}")
    if not (np.isfinite(gamma) and 0.0 <= gamma < 1.0):
        raise DataError(f"{who}: gamma: expected a discount in [0, 1), got {gamma}")
    return terminal, float(gamma)


@registry.register("reward")
class LinearReward:
    """``R(s) = theta . phi(s)``; a callable from a batch of observations to ``(n,)``.

    Parameters
    ----------
    theta : ndarray of shape (p,)
    phi : feature map with ``p`` features
    terminal : "absorbing" or "self_loop"
        How the terminal state's reward counts (module docstring).
    gamma : float, optional
        The discount the reward was learnt with.
    """

    def __init__(
        self,
        theta: np.ndarray,
        phi: FeatureMap | Any,
        *,
        terminal: str = "absorbing",
        gamma: float | None = None,
    ) -> None:
        self.terminal, self.gamma = check_convention(terminal, gamma, "LinearReward")
        t = np.asarray(theta, dtype=np.float64)
        if t.ndim != 1 or not np.all(np.isfinite(t)):
            raise DataError(f"LinearReward: expected finite theta of shape (p,), got {t.shape}")
        self.phi = as_feature_map(phi)
        p = known_n_features(self.phi)
        if p is not None and t.shape != (p,):
            raise DataError(f"LinearReward: expected theta of shape ({p},), got {t.shape}")
        self.theta = t

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        x = self.phi.design(observations)
        if x.size != self.theta.shape[0]:  # a callable phi learns its width on first use
            raise DataError(
                f"LinearReward: expected phi with {self.theta.shape[0]} features (as theta), "
                f"got {x.size}"
            )
        return matmul(x, self.theta)

    def to_data(self, arrays: dict[str, np.ndarray], prefix: str) -> dict[str, Any]:
        return {
            "phi": _data.features_of(self.phi, "LinearReward.phi"),
            "theta": _data.ref(arrays, prefix, "theta", self.theta),
            "terminal": self.terminal,
            "gamma": self.gamma,
        }

    @classmethod
    def from_data(cls, params: dict[str, Any], arrays: dict[str, Any], where: str) -> Any:
        theta, phi = _linear(params, "phi", arrays, where)
        terminal, gamma = check_convention(
            params.get("terminal", "absorbing"), params.get("gamma"), where
        )
        return cls(theta, phi, terminal=terminal, gamma=gamma)

    def __repr__(self) -> str:
        return f"LinearReward(theta={np.array2string(self.theta, precision=3)}, phi={self.phi!r})"


def _linear(params: dict[str, Any], key: str, arrays: dict[str, Any], where: str) -> Any:
    """``theta`` checked against the size its features' description gives, then the map."""
    n = described_size(params.get(key), f"{where}: {key}")
    theta = _data.sized(_data.array(params.get("theta"), arrays, where), n, where, "theta")
    return theta, _data.feature_map(params[key], f"{where}: {key}")


@registry.register("reward")
class LinearStateActionReward:
    """``R(s, a) = theta . psi(s, a)``.

    Parameters
    ----------
    theta : ndarray of shape (q,)
    psi_sa : StateAction with ``q`` features
    gamma : float, optional
        The discount the reward was learnt with.
    """

    terminal = "absorbing"  # no action in s_T, so no term for it

    def __init__(
        self, theta: np.ndarray, psi_sa: StateAction, *, gamma: float | None = None
    ) -> None:
        _, self.gamma = check_convention("absorbing", gamma, "LinearStateActionReward")
        t = np.asarray(theta, dtype=np.float64)
        if not isinstance(psi_sa, StateAction):
            raise DataError(
                f"LinearStateActionReward: expected a StateAction basis, got {psi_sa!r}"
            )
        q = known_n_features(psi_sa)
        if t.ndim != 1 or not np.all(np.isfinite(t)) or (q is not None and t.shape != (q,)):
            raise DataError(
                f"LinearStateActionReward: expected finite theta of shape ({q},), got {t.shape}"
            )
        self.theta, self.psi_sa = t, psi_sa

    def __call__(self, observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """``R(s_t, a_t)``, shape ``(n,)``."""
        return matmul(self.psi_sa.design(observations, actions=np.asarray(actions)), self.theta)

    def all_actions(self, observations: np.ndarray) -> np.ndarray:
        """``R(s, a)`` for every action, shape ``(n, n_actions)``."""
        base = self.psi_sa.base.design(observations)
        return matmul(base, self.theta.reshape(self.psi_sa.n_actions, -1).T)

    def to_data(self, arrays: dict[str, np.ndarray], prefix: str) -> dict[str, Any]:
        return {
            "psi_sa": _data.features_of(self.psi_sa, "LinearStateActionReward.psi_sa"),
            "theta": _data.ref(arrays, prefix, "theta", self.theta),
            "terminal": "absorbing",
            "gamma": self.gamma,
        }

    @classmethod
    def from_data(cls, params: dict[str, Any], arrays: dict[str, Any], where: str) -> Any:
        theta, psi_sa = _linear(params, "psi_sa", arrays, where)
        terminal, gamma = check_convention(
            params.get("terminal", "absorbing"), params.get("gamma"), where
        )
        if terminal != "absorbing":
            raise DataError(
                f"{where}: terminal: expected 'absorbing' for R(s, a), got {terminal!r}"
            )
        return cls(theta, psi_sa, gamma=gamma)

    def __repr__(self) -> str:
        return f"LinearStateActionReward({self.psi_sa!r})"


def is_state_action(reward: Any) -> bool:
    """Whether ``reward`` is ``R(s, a)`` (it has a state-action basis ``psi_sa``)."""
    return isinstance(getattr(reward, "psi_sa", None), StateAction)


@registry.register("reward")
class KernelStateActionReward:
    """``R(s, a) = sum_i c_i exp(-g ||psi(s, a) - x_i||^2) + b``: a Gaussian-kernel
    regression on state-action features (CSI's ``regressor="svr"``, an SVR's support
    vectors ``x_i``, dual coefficients ``c_i`` and intercept ``b``).

    Parameters
    ----------
    support : ndarray (m, q), coef : ndarray (m,), intercept : float, kernel_gamma : g > 0
    psi_sa : StateAction with ``q`` features
    gamma : float, optional, the discount the reward was learnt with
    """

    terminal = "absorbing"  # no action in s_T, so no term for it
    theta = None  # not linear: nothing for a checkpoint to recognise it by

    def __init__(
        self,
        support: np.ndarray,
        coef: np.ndarray,
        intercept: float,
        kernel_gamma: float,
        psi_sa: StateAction,
        *,
        gamma: float | None = None,
    ) -> None:
        who = "KernelStateActionReward"
        _, self.gamma = check_convention("absorbing", gamma, who)
        if not isinstance(psi_sa, StateAction):
            raise DataError(f"{who}: expected a StateAction basis, got {psi_sa!r}")
        x = np.asarray(support, dtype=np.float64)
        c = np.asarray(coef, dtype=np.float64).reshape(-1)
        q = known_n_features(psi_sa)
        if x.ndim != 2 or (q is not None and x.shape[1] != q) or c.shape != (len(x),):
            raise DataError(
                f"{who}: expected support (m, {q}) and coef (m,), got {x.shape} and {c.shape}"
            )
        g, b = float(kernel_gamma), float(intercept)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(c)) and np.isfinite(b)):
            raise DataError(f"{who}: expected finite support, coef and intercept")
        if not (np.isfinite(g) and g > 0):
            raise DataError(f"{who}: kernel_gamma: expected a positive number, got {g}")
        self.support, self.coef, self.intercept, self.kernel_gamma = x, c, b, g
        self.psi_sa = psi_sa
        self._sq = np.einsum("ij,ij->i", x, x)

    def _predict(self, z: np.ndarray) -> np.ndarray:
        # ||z - x||^2 = |z|^2 + |x|^2 - 2 z.x, clipped at 0 against rounding
        d2 = np.einsum("ij,ij->i", z, z)[:, None] + self._sq[None, :] - 2.0 * (z @ self.support.T)
        return np.exp(-self.kernel_gamma * np.maximum(d2, 0.0)) @ self.coef + self.intercept

    def __call__(self, observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """``R(s_t, a_t)``, shape ``(n,)``."""
        return self._predict(self.psi_sa(observations, np.asarray(actions)))

    def all_actions(self, observations: np.ndarray) -> np.ndarray:
        """``R(s, a)`` for every action, shape ``(n, n_actions)``."""
        n = len(observations)
        return np.column_stack(
            [
                self(observations, np.full(n, a, dtype=np.int64))
                for a in range(self.psi_sa.n_actions)
            ]
        )

    def to_data(self, arrays: dict[str, np.ndarray], prefix: str) -> dict[str, Any]:
        return {
            "psi_sa": _data.features_of(self.psi_sa, "KernelStateActionReward.psi_sa"),
            "support": _data.ref(arrays, prefix, "support", self.support),
            "coef": _data.ref(arrays, prefix, "coef", self.coef),
            "intercept": self.intercept,
            "kernel_gamma": self.kernel_gamma,
            "terminal": "absorbing",
            "gamma": self.gamma,
        }

    @classmethod
    def from_data(cls, params: dict[str, Any], arrays: dict[str, Any], where: str) -> Any:
        terminal, gamma = check_convention(
            params.get("terminal", "absorbing"), params.get("gamma"), where
        )
        if terminal != "absorbing":
            raise DataError(
                f"{where}: terminal: expected 'absorbing' for R(s, a), got {terminal!r}"
            )
        psi_sa = _data.feature_map(params["psi_sa"], f"{where}: psi_sa")
        support = _data.array(params.get("support"), arrays, where)
        coef = _data.array(params.get("coef"), arrays, where)
        for key in ("intercept", "kernel_gamma"):
            value = params.get(key)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise DataError(f"{where}: {key}: expected a number, got {value!r}")
        return cls(support, coef, params["intercept"], params["kernel_gamma"], psi_sa, gamma=gamma)

    def __repr__(self) -> str:
        return f"KernelStateActionReward({len(self.support)} support vectors, {self.psi_sa!r})"


def transition_rewards(
    reward: Any,
    observations: np.ndarray,
    actions: np.ndarray,
    next_observations: np.ndarray,
    terminations: np.ndarray,
    *,
    gamma: float,
) -> np.ndarray:
    """One reward per transition, ``r_t``, in the reward's terminal convention.

    ``R(s_t, a_t)`` for a state-action reward; for a state reward
    ``R(s_t) + c gamma term_t R(s'_t)`` with ``c = 1`` (``"absorbing"``) or
    ``1 / (1 - gamma)`` (``"self_loop"``). ``sum_t gamma^t r_t`` over an episode is then
    the discounted sum the reward was learnt for (``theta . mu``).
    """
    if is_state_action(reward):
        return np.asarray(reward(observations, np.asarray(actions)), dtype=np.float64)
    r = np.array(reward(observations), dtype=np.float64)
    term = np.flatnonzero(np.asarray(terminations, dtype=bool))
    if term.size:
        scale = 1.0 if getattr(reward, "terminal", "absorbing") == "absorbing" else 1 / (1 - gamma)
        r[term] += scale * gamma * np.asarray(reward(np.asarray(next_observations)[term]))
    return r
