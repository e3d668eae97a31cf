"""lstdmu: batch, off-policy, model-free apprenticeship learning.

Klein, Geist & Pietquin (2011): Abbeel & Ng's apprenticeship learning with every
feature expectation estimated by LSTD-mu and every intermediate MDP solved by LSPI.
"""

from __future__ import annotations

import sys

# name -> the module that defines it, imported on first use (PEP 562): ``import lstdmu``
# loads no numpy, scipy, gymnasium, cvxpy or matplotlib until a name asks for them
_LAZY = {
    "evaluation": ".interaction.evaluation",
    "exact": ".td.exact",
    "features": ".features",
    "io": ".io",
    "irl": ".irl",
    "policies": ".policies",
    "wrappers": ".interaction.wrappers",
    "LearntReward": ".interaction.wrappers",
    "collect": ".interaction.collection",
    "Transitions": ".data",
    "concatenate": ".data",
    "register_envs": ".envs",
    "DataError": ".errors",
    "IllConditionedWarning": ".errors",
    "LstdmuError": ".errors",
    "LstdmuWarning": ".errors",
    "RidgeDominatesWarning": ".errors",
    "SingularSystemError": ".errors",
    "FeatureExpectation": ".td.lstd",
    "PreparedData": ".td.lstd",
    "QEstimate": ".td.lstd",
    "StateActionFeatureExpectation": ".td.lstd",
    "ValueEstimate": ".td.lstd",
    "lstd": ".td.lstd",
    "lstd_mu": ".td.lstd",
    "lstd_mu_q": ".td.lstd",
    "lstd_q": ".td.lstd",
    "lstd_statistics": ".td.lstd",
    "prepare": ".td.lstd",
    "Evaluation": ".interaction.evaluation",
    "compare": ".interaction.evaluation",
    "evaluate": ".interaction.evaluation",
    "ApprenticeshipLearner": ".irl",
    "LSPIResult": ".td.lspi",
    "lspi": ".td.lspi",
    "LinearReward": ".policies.rewards",
    "MonteCarloEstimate": ".interaction.rollouts",
    "montecarlo_mu": ".interaction.rollouts",
    "rollout": ".interaction.rollouts",
    "simulate": ".interaction.rollouts",
    "solve": ".irl.solving",
    "RelativeRidge": ".td.statistics",
}

# the names of _LAZY that are modules (the rest are attributes of theirs)
_MODULES = frozenset({"evaluation", "exact", "features", "io", "irl", "policies", "wrappers"})


def __getattr__(name: str) -> object:
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version("lstd-mu")
        except PackageNotFoundError:  # a source tree that was never installed
            return "unknown"
    import importlib

    target = _LAZY.get(name)
    if target is None:  # a submodule, as ``lstdmu.errors`` was after ``import lstdmu``
        if name.startswith("_"):
            raise AttributeError(f"module 'lstdmu' has no attribute {name!r}")
        try:
            return importlib.import_module(f".{name}", __name__)
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":
                raise
            raise AttributeError(f"module 'lstdmu' has no attribute {name!r}") from None
    module = importlib.import_module(target, __name__)
    value = module if name in _MODULES else getattr(module, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY, "__version__"})


def _register_envs_with_gymnasium() -> None:
    """The environments' ids are registered with Gymnasium as ``import lstdmu`` always did,
    without importing it (0.3-1 s): now if it is loaded, else right after it loads."""
    if "gymnasium" in sys.modules:
        from .envs import register_envs

        register_envs()
        return

    class _AfterGymnasium:  # a meta path finder (PEP 451) that finds nothing itself
        def find_spec(self, name, path, target=None):
            if name != "gymnasium":
                return None
            sys.meta_path.remove(self)
            spec = next(
                (s for f in sys.meta_path if (s := f.find_spec(name, path, target)) is not None),
                None,
            )
            if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
                return spec
            run = spec.loader.exec_module

            def exec_module(module):
                run(module)
                envs = sys.modules.get(f"{__name__}.envs")
                if envs is None or hasattr(envs, "register_envs"):  # else: it registers itself
                    from .envs import register_envs

                    register_envs()

            spec.loader.exec_module = exec_module
            return spec

    sys.meta_path.insert(0, _AfterGymnasium())


_register_envs_with_gymnasium()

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
