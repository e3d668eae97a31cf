"""Features: maps from observations to ``(n, k)`` arrays.

- :mod:`~lstdmu.features.maps`: the maps (``Tabular``, ``RBF``, ``Fourier``, ...);
- :mod:`~lstdmu.features.design`: their structured forms (one-hot, blocks) the LSTD
  engine uses to skip dense products;
- :mod:`~lstdmu.features.bases`: named bases (the paper's pendulum basis);
- :mod:`~lstdmu.features.spec`: the ``--features`` specifications of the CLI.
"""

from .._lazy import submodules
from .bases import pendulum_features
from .maps import (
    MAX_FOURIER_FEATURES,
    MAX_RBF_CENTERS,
    RBF,
    FeatureMap,
    Fourier,
    ScaledFeatures,
    StateAction,
    Tabular,
    as_feature_map,
    from_description,
    grid,
    known_n_features,
)

__all__ = [
    "MAX_FOURIER_FEATURES",
    "MAX_RBF_CENTERS",
    "RBF",
    "FeatureMap",
    "Fourier",
    "ScaledFeatures",
    "StateAction",
    "Tabular",
    "as_feature_map",
    "from_description",
    "grid",
    "known_n_features",
    "pendulum_features",
]

__getattr__ = submodules(__name__)
