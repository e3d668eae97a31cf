"""Temporal-difference machinery: the LSTD engine and what is built on it.

- :mod:`~lstdmu.td.statistics`: the sums A and B, prepared data, the checked solve;
- :mod:`~lstdmu.td.lstd`: LSTD, LSTD-Q, LSTD-mu and LSTD-mu-Q (the paper's estimators);
- :mod:`~lstdmu.td.averagers`: kernel averagers (a batch as a finite MDP);
- :mod:`~lstdmu.td.lspi`: least-squares policy iteration;
- :mod:`~lstdmu.td.exact`: exact answers on finite MDPs (linear algebra);
- :mod:`~lstdmu.td.distributed`: the same statistics summed over Dask workers.
"""

from .._lazy import submodules

__getattr__ = submodules(__name__)
