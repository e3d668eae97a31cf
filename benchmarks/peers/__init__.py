"""The peers' behaviour cloning (and d3rlpy's CQL) on the quality benchmark's data (issue 21).

``python -m benchmarks.peers {build,export,run,lstdmu,table}``:

- ``build``: the peers' venv (:mod:`.build`: imitation and d3rlpy as pip resolves them,
  apart from the project's env; versions in ``peers-lock.txt``);
- ``export``: the control tasks' batches as npz files (:mod:`.export`, :mod:`.convert`);
- ``run``: :mod:`peer_run` (a plain script, numpy, gymnasium, imitation and d3rlpy
  only) in the peers' venv: trains imitation's BC, d3rlpy's DiscreteBC and DiscreteCQL
  on those files and writes their rows (``peer:...``) in the quality benchmark's CSV form;
- ``lstdmu``: lstdmu's BC and default method on the same files (the project's env);
- ``table``: the comparison table of both CSVs (``docs/quality/peers/``: the results and
  the commands that made them).

``python -m benchmarks.quality --report-only --peers FILE`` puts the peers' rows in
the quality report's tables.
"""
