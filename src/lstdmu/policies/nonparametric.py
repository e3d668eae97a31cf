"""Greedy policies of nonparametric Q-functions, stored as plain arrays (saved without pickle).

- :class:`TreeQPolicy`: ``Q`` a tree-ensemble regression (fitted Q-iteration with extra
  trees, :class:`lstdmu.irl.FQISolver`); the trees are flat node arrays and prediction
  is numpy alone, so a saved policy loads without scikit-learn's pickles.
- :class:`KernelQPolicy`: ``Q(s, a)`` a kernel average of the batch's backed-up values
  ``q_j`` over the ``k`` nearest transitions with ``a_j = a`` (:class:`lstdmu.irl.KernelSolver`).

Both break ties by the lowest action (:func:`lstdmu.policies.greedy_actions`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import registry
from ..errors import DataError
from . import _data
from .base import QPolicy

_TREE_ARRAYS = ("feature", "threshold", "left", "right", "value", "roots", "tree_action")
_KERNEL_ARRAYS = ("points", "actions", "q", "mean", "scale")

__all__ = ["KernelQPolicy", "TreeQPolicy", "kernel_cells"]

TREE_MODES = ("joint", "per_action")


def _int_array(x: Any, name: str) -> np.ndarray:
    a = np.asarray(x)
    if a.ndim != 1 or a.dtype.kind not in "iu":
        raise DataError(
            f"TreeQPolicy.{name}: expected a 1-d integer array, got {a.dtype} {a.shape}"
        )
    return a.astype(np.int64)


@registry.register("policy")
class TreeQPolicy(QPolicy):
    """``pi(s) = argmax_a Q(s, a)``, ``Q`` the mean of regression trees.

    Parameters
    ----------
    feature, threshold, left, right, value : ndarrays of shape (n_nodes,)
        Every tree's nodes, concatenated: a node with ``left < 0`` is a leaf predicting
        ``value``; otherwise ``x[feature] <= threshold`` goes to ``left`` (global node
        indices), else ``right`` (scikit-learn's rule, on ``x`` rounded to float32).
    roots : ndarray of shape (n_trees,), int
    tree_action : ndarray of shape (n_trees,), int
        ``mode="per_action"``: the action whose ``Q`` each tree predicts (inputs ``s``);
        ``mode="joint"``: ignored (every tree predicts all actions from ``(s, onehot(a))``).
    n_actions, n_inputs : ints
        Actions and the state's dimension.
    """

    def __init__(
        self,
        feature: np.ndarray,
        threshold: np.ndarray,
        left: np.ndarray,
        right: np.ndarray,
        value: np.ndarray,
        roots: np.ndarray,
        tree_action: np.ndarray,
        *,
        n_actions: int,
        n_inputs: int,
        mode: str,
    ) -> None:
        if mode not in TREE_MODES:
            raise DataError(f"TreeQPolicy.mode: expected one of {TREE_MODES}, got {mode!r}")
        self.mode, self.n_actions, self.n_inputs = mode, int(n_actions), int(n_inputs)
        self.feature, self.left, self.right = (
            _int_array(feature, "feature"), _int_array(left, "left"), _int_array(right, "right"),
        )  # fmt: skip
        self.threshold = np.asarray(threshold, dtype=np.float64)
        self.value = np.asarray(value, dtype=np.float64)
        self.roots, self.tree_action = (
            _int_array(roots, "roots"),
            _int_array(tree_action, "tree_action"),
        )
        n = len(self.feature)
        width = self.n_inputs + (self.n_actions if mode == "joint" else 0)
        if any(len(a) != n for a in (self.threshold, self.left, self.right, self.value)):
            raise DataError("TreeQPolicy: expected node arrays of one length")
        if len(self.tree_action) != len(self.roots) or len(self.roots) == 0:
            raise DataError("TreeQPolicy: expected one action per tree and at least one tree")
        inner = self.left >= 0
        idx = np.arange(n)
        # children after their parent and inside the arrays: every walk ends at a leaf
        if (
            np.any((self.roots < 0) | (self.roots >= n))
            or np.any(inner & ((self.left <= idx) | (self.right <= idx)))
            or np.any(inner & ((self.left >= n) | (self.right >= n)))
            or np.any(inner & ((self.feature < 0) | (self.feature >= width)))
        ):
            raise DataError("TreeQPolicy: expected valid trees (children after parents, in range)")
        if mode == "per_action":
            if np.any((self.tree_action < 0) | (self.tree_action >= self.n_actions)):
                raise DataError(f"TreeQPolicy.tree_action: expected actions in [0, {n_actions})")
            if len(np.unique(self.tree_action)) != self.n_actions:
                raise DataError("TreeQPolicy.tree_action: expected trees for every action")
        if not (np.all(np.isfinite(self.value)) and np.all(np.isfinite(self.threshold[inner]))):
            raise DataError("TreeQPolicy: expected finite thresholds and values")
        self.observation_shape = (self.n_inputs,)

    def to_data(self, arrays: dict[str, np.ndarray], prefix: str) -> dict[str, Any]:
        return {
            "mode": self.mode,
            "n_actions": self.n_actions,
            "n_inputs": self.n_inputs,
            **{k: _data.ref(arrays, prefix, k, getattr(self, k)) for k in _TREE_ARRAYS},
        }

    @classmethod
    def from_data(cls, params: dict[str, Any], arrays: dict[str, Any], where: str) -> Any:
        return cls(
            *(_data.array(params[k], arrays, where) for k in _TREE_ARRAYS),
            n_actions=params["n_actions"], n_inputs=params["n_inputs"], mode=params["mode"],
        )  # fmt: skip

    @classmethod
    def from_sklearn(cls, models: list[Any], *, n_actions: int, n_inputs: int, mode: str):
        """From fitted scikit-learn forests: one (``mode="joint"``) or one per action."""
        parts: dict[str, list[np.ndarray]] = {k: [] for k in ("f", "t", "l", "r", "v")}
        roots, owner, offset = [], [], 0
        for a, model in enumerate(models):
            for est in model.estimators_:
                t = est.tree_
                inner = t.children_left >= 0
                parts["f"].append(np.where(inner, t.feature, -1))
                parts["t"].append(np.where(inner, t.threshold, 0.0))
                parts["l"].append(np.where(inner, t.children_left + offset, -1))
                parts["r"].append(np.where(inner, t.children_right + offset, -1))
                parts["v"].append(t.value[:, 0, 0])
                roots.append(offset)
                owner.append(a)
                offset += t.node_count
        f, t, left, right, v = (np.concatenate(parts[k]) for k in ("f", "t", "l", "r", "v"))
        return cls(f, t, left, right, v, np.array(roots), np.array(owner),
                   n_actions=n_actions, n_inputs=n_inputs, mode=mode)  # fmt: skip

    def _walk(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """``(feature, threshold, children, depth)`` for :meth:`_predict`, made once: a leaf
        tests feature 0 against ``+inf`` and both its children are itself (so a walk of
        ``depth`` steps needs no test of which nodes are leaves), ``children[2 i]`` and
        ``children[2 i + 1]`` the left and right child of node ``i``."""
        walk = self.__dict__.get("_walk_arrays")
        if walk is None:
            inner = self.left >= 0
            idx = np.arange(len(self.left))
            children = np.empty(2 * len(idx), dtype=np.int64)
            children[0::2] = np.where(inner, self.left, idx)
            children[1::2] = np.where(inner, self.right, idx)
            depth, level = 0, np.unique(self.roots)
            while True:  # the deepest path from a root (children come after parents)
                level = level[inner[level]]
                if not level.size:
                    break
                level = np.unique(np.concatenate([self.left[level], self.right[level]]))
                depth += 1
            walk = (np.where(inner, self.feature, 0), np.where(inner, self.threshold, np.inf),
                    children, depth)  # fmt: skip
            self.__dict__["_walk_arrays"] = walk
        return walk

    def _predict(self, x: np.ndarray, trees: np.ndarray) -> np.ndarray:
        """Mean over ``trees`` of each tree's prediction at the rows of ``x``: all rows and
        trees walked down together, one level per step."""
        x = x.astype(np.float32).astype(np.float64)  # scikit-learn compares float32 inputs
        feature, threshold, children, depth = self._walk()
        flat = x.ravel()
        base = (np.arange(len(x)) * x.shape[1])[:, None]
        node = np.broadcast_to(self.roots[trees], (len(x), len(trees))).copy()
        for _ in range(depth):
            # not (x <= t) goes right, as scikit-learn's rule (NaN too)
            right = ~(flat[base + feature[node]] <= threshold[node])
            node = children[2 * node + right]
        return self.value[node].mean(axis=1)

    def _q(self, batch: np.ndarray) -> np.ndarray:
        x = np.asarray(batch, dtype=np.float64).reshape(len(batch), -1)
        if x.shape[1] != self.n_inputs:
            raise DataError(
                f"TreeQPolicy: expected states of {self.n_inputs} values, got {x.shape[1]}"
            )
        n, k = len(x), self.n_actions
        if self.mode == "joint":  # every action's inputs in one walk: (s, onehot(a)) rows
            inputs = np.zeros((k, n, x.shape[1] + k))
            inputs[:, :, : x.shape[1]] = x
            inputs[np.arange(k), :, x.shape[1] + np.arange(k)] = 1.0
            values = self._predict(inputs.reshape(k * n, -1), np.arange(len(self.roots)))
            return np.ascontiguousarray(values.reshape(k, n).T)
        q = np.empty((n, k))
        for a in range(k):
            q[:, a] = self._predict(x, np.flatnonzero(self.tree_action == a))
        return q

    def __repr__(self) -> str:
        return f"TreeQPolicy({len(self.roots)} trees, {self.mode}, {self.n_actions} actions)"


def kernel_cells(
    trees: list[Any],
    members: list[np.ndarray],
    queries: np.ndarray,
    k: int,
    bandwidth: float,
    weights: np.ndarray | None = None,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per action: the ``k`` nearest same-action transitions of each query (indices into
    the batch, ``(m, k)``) and their normalised kernel weights ``(m, k)``.

    ``trees[a]`` is a ``cKDTree`` over the (standardised) states of ``members[a]``. The
    kernel is ``exp(-(d / (bandwidth d_k))^2 / 2)``, ``d_k`` the query's distance to its
    k-th neighbour (scale-free, adaptive); ``bandwidth=inf`` is the plain average.
    """
    idx_out, w_out = [], []
    for tree, mem in zip(trees, members, strict=True):
        kk = min(k, len(mem))
        d, nb = tree.query(queries, k=kk)
        d, nb = np.asarray(d).reshape(len(queries), kk), np.asarray(nb).reshape(len(queries), kk)
        if np.isfinite(bandwidth):
            scale = np.maximum(d[:, -1:], 1e-12) * bandwidth
            w = np.exp(-0.5 * (d / scale) ** 2)
        else:
            w = np.ones_like(d)
        nb = mem[nb]
        if weights is not None:
            w = w * weights[nb]
        total = w.sum(axis=1, keepdims=True)
        if np.any(total <= 0):
            raise DataError("weights: expected a positive total weight in every kernel cell")
        idx_out.append(nb)
        w_out.append(w / total)
    return idx_out, w_out


@registry.register("policy")
class KernelQPolicy(QPolicy):
    """``Q(s, a) = sum_j K_a(s, j) q_j`` over the ``k`` nearest transitions ``j`` with
    ``a_j = a`` (states standardised by ``mean``, ``scale``), greedy.

    Parameters
    ----------
    points : ndarray of shape (n, d)
        The batch's states, raw.
    actions : ndarray of shape (n,), int
    q : ndarray of shape (n,)
        ``q_j ~ Q(s_j, a_j)``, the backed-up values of the transitions.
    mean, scale : ndarrays of shape (d,)
        The standardisation of the states.
    k, bandwidth : as :func:`kernel_cells`
    weights : ndarray of shape (n,), optional
        Sample weights.
    """

    def __init__(
        self,
        points: np.ndarray,
        actions: np.ndarray,
        q: np.ndarray,
        mean: np.ndarray,
        scale: np.ndarray,
        *,
        n_actions: int,
        k: int,
        bandwidth: float,
        weights: np.ndarray | None = None,
    ) -> None:
        self.points = np.asarray(points, dtype=np.float64)
        if self.points.ndim != 2:
            raise DataError(f"KernelQPolicy.points: expected shape (n, d), got {self.points.shape}")
        n, d = self.points.shape
        self.actions = np.asarray(actions).astype(np.int64)
        self.q = np.asarray(q, dtype=np.float64)
        self.mean = np.asarray(mean, dtype=np.float64)
        self.scale = np.asarray(scale, dtype=np.float64)
        self.weights = None if weights is None else np.asarray(weights, dtype=np.float64)
        self.n_actions, self.k, self.bandwidth = int(n_actions), int(k), float(bandwidth)
        if self.actions.shape != (n,) or self.q.shape != (n,):
            raise DataError(f"KernelQPolicy: expected actions and q of shape ({n},)")
        if self.mean.shape != (d,) or self.scale.shape != (d,) or np.any(self.scale <= 0):
            raise DataError(f"KernelQPolicy: expected mean and positive scale of shape ({d},)")
        if self.weights is not None and self.weights.shape != (n,):
            raise DataError(f"KernelQPolicy.weights: expected shape ({n},)")
        if self.k < 1 or not self.bandwidth > 0:
            raise DataError(
                f"KernelQPolicy: expected k >= 1 and bandwidth > 0, got {self.k}, {self.bandwidth}"
            )
        present = np.unique(self.actions)
        if not np.array_equal(present, np.arange(self.n_actions)):
            raise DataError(
                f"KernelQPolicy.actions: expected every action in [0, {self.n_actions}), "
                f"got {present.tolist()}"
            )
        self.observation_shape = (d,)
        self._trees: list[Any] | None = None

    def _index(self) -> tuple[list[Any], list[np.ndarray]]:
        from scipy.spatial import cKDTree

        members = [np.flatnonzero(self.actions == a) for a in range(self.n_actions)]
        if self._trees is None:
            z = (self.points - self.mean) / self.scale
            self._trees = [cKDTree(z[m]) for m in members]
        return self._trees, members

    def _q(self, batch: np.ndarray) -> np.ndarray:
        x = np.asarray(batch, dtype=np.float64).reshape(len(batch), -1)
        trees, members = self._index()
        nb, w = kernel_cells(trees, members, (x - self.mean) / self.scale, self.k,
                             self.bandwidth, self.weights)  # fmt: skip
        return np.column_stack(
            [(wa * self.q[na]).sum(axis=1) for na, wa in zip(nb, w, strict=True)]
        )

    def to_data(self, arrays: dict[str, np.ndarray], prefix: str) -> dict[str, Any]:
        out = {
            "n_actions": self.n_actions,
            "k": self.k,
            "bandwidth": None if np.isinf(self.bandwidth) else self.bandwidth,
            **{k: _data.ref(arrays, prefix, k, getattr(self, k)) for k in _KERNEL_ARRAYS},
        }
        if self.weights is not None:
            out["weights"] = _data.ref(arrays, prefix, "weights", self.weights)
        return out

    @classmethod
    def from_data(cls, params: dict[str, Any], arrays: dict[str, Any], where: str) -> Any:
        bw, weights = params["bandwidth"], params.get("weights")
        return cls(
            *(_data.array(params[k], arrays, where) for k in _KERNEL_ARRAYS),
            n_actions=params["n_actions"], k=params["k"],
            bandwidth=float("inf") if bw is None else bw,
            weights=None if weights is None else _data.array(weights, arrays, where),
        )  # fmt: skip

    def __repr__(self) -> str:
        return f"KernelQPolicy({len(self.q)} transitions, k={self.k}, bandwidth={self.bandwidth:g})"
