"""Shared pieces of the benchmarks: timing, the machine; and the synthetic data.

The synthetic data, their feature maps and rewards are :mod:`lstdmu.testing`'s (the
tests use the same makers), at its default truncation rates: pendulum 0.5 %, GridWorld
5 %; see that module's docstring for their shapes.
"""

from __future__ import annotations

import gc
import os
import platform
import signal
import subprocess
import time
from collections.abc import Callable

import numpy as np

# re-exported (one definition), the data makers under the benchmarks' names
from lstdmu.features import pendulum_features  # noqa: F401
from lstdmu.testing import (  # noqa: F401
    SyntheticChunks,
    gridworld_features,
    gridworld_reward,
    pendulum_reward,
)
from lstdmu.testing import gridworld_transitions as gridworld_chunk  # noqa: F401
from lstdmu.testing import pendulum_transitions as pendulum_chunk  # noqa: F401

GAMMA = 0.9
RIDGE = 0.1


def median_time(fn: Callable[[], object], repeats: int, warmup: int = 1) -> float:
    """Median wall time of ``fn()`` in seconds over ``repeats`` runs (after ``warmup``)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        gc.collect()
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def interleaved_medians(
    fns: dict[str, Callable[[], object]], repeats: int, warmup: bool = True
) -> dict[str, float]:
    """Median times of several functions run in turn (round robin), so that the machine's
    load drifts affect all of them alike and their ratios are fair."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    for fn in fns.values() if warmup else ():
        fn()  # warm-up
    for _ in range(repeats):
        for name, fn in fns.items():
            gc.collect()
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {k: float(np.median(v)) for k, v in times.items()}


def _run(cmd: list[str]) -> str:
    try:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def machine_description() -> str:
    """``lscpu | head``, memory, Python, numpy and its BLAS, thread settings."""
    import scipy

    lines = ["```", _run(["sh", "-c", "lscpu | head -n 16"])]
    mem = _run(["sh", "-c", "free -g | head -n 2"])
    if mem:
        lines.append(mem)
    lines.append("```")
    lines.append(
        f"- Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}"
    )
    try:
        cfg = np.show_config(mode="dicts")
        blas = cfg["Build Dependencies"]["blas"]
        conf = blas.get("openblas configuration", "")
        lines.append(f"- BLAS: {blas.get('name')} {blas.get('version')} ({conf})")
    except Exception:  # pragma: no cover - older numpy
        pass
    try:
        from threadpoolctl import threadpool_info

        for info in threadpool_info():
            lines.append(
                f"- threadpool: {info.get('internal_api')} {info.get('version')} "
                f"threads={info.get('num_threads')} arch={info.get('architecture')}"
            )
    except ImportError:
        lines.append("- threadpoolctl: not installed")
    env = {
        k: os.environ[k]
        for k in ("OPENBLAS_CORETYPE", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")
        if k in os.environ
    }
    lines.append(f"- environment: {env or 'no BLAS thread or core-type variables set'}")
    try:
        import dask
        import distributed

        lines.append(f"- dask {dask.__version__}, distributed {distributed.__version__}")
    except ImportError:
        pass
    return "\n".join(lines)


def ctrl_c_reaches_the_child() -> None:
    """``preexec_fn`` of a child to be sent Ctrl-C: a shell's background job (nohup, ``&``)
    ignores SIGINT and a child inherits that, so Python would install no KeyboardInterrupt."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
