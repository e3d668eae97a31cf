"""Interaction with environments: acting, rollouts, collecting batches, evaluating policies,
and wrappers that carry a learnt reward into any agent's environment.

A simulator is used here only to measure or to record data, never to learn or to choose.
"""

from .._lazy import submodules

__getattr__ = submodules(__name__)
