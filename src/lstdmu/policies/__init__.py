"""Policies and rewards, and saving them as data.

- :mod:`~lstdmu.policies.base`: the policy contract and the linear policies;
- :mod:`~lstdmu.policies.nonparametric`: greedy policies of tree and kernel Q-functions;
- :mod:`~lstdmu.policies.cloned`: a cloned policy (a logistic model as arrays);
- :mod:`~lstdmu.policies.rewards`: linear rewards and their terminal conventions;
- :mod:`~lstdmu.policies.serialize`: policies and rewards to and from files (no pickle).
"""

from .._lazy import submodules
from .base import (
    TIE_TOLERANCE,
    Actor,
    ConstantPolicy,
    GreedyBank,
    GreedyPolicy,
    MixturePolicy,
    Policy,
    QPolicy,
    TabularPolicy,
    TabularStochasticPolicy,
    UniformPolicy,
    act,
    check_action,
    check_actions,
    check_fits,
    feature_observation_shape,
    greedy_actions,
    policy_name,
    split_batch,
)

__all__ = [
    "TIE_TOLERANCE",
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

__getattr__ = submodules(__name__)
