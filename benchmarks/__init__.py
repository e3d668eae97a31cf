"""Benchmarks of lstdmu: estimators against the bound of their dense products and
against a per-transition loop (``bound``), streaming memory and time
(``streaming``), and the Dask speed-up (``dask_speedup``).

Run ``python -m benchmarks`` (``make bench``); ``--quick`` for a fast pass,
``--only bound,streaming,dask`` to pick. Results: ``benchmarks/RESULTS.md``.
Benchmarks are never timed assertions in the tests.
"""
