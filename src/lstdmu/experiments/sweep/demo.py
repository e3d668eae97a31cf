"""A small seeded task, ``"lstdmu.experiments.sweep.demo:demo_task"``."""

from __future__ import annotations

import math
import os
import time
import uuid
import warnings
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["demo_task"]


def demo_task(params: dict[str, Any], seed: int) -> list[dict[str, Any]]:
    """A small seeded NumPy run, for the tests and for smoke checks of a cluster.

    params (all optional): ``n`` (size of the linear system, 30), ``figure``, ``variant``,
    ``x``, ``run`` (copied into the rows), ``sleep`` (seconds), ``fail`` (raise),
    ``calls_dir`` (a folder where each call leaves a file, to count calls across
    processes), ``env`` (names of environment variables reported as extra rows),
    ``after`` (``[folder, n]``: first wait, at most a minute, until ``folder`` holds ``n``
    run files: an order across worker processes that no sleep guarantees under load),
    ``warn`` (a message raised as an :class:`~lstdmu.errors.LstdmuWarning`), ``exit``
    (end the process at once, as a worker killed by the system).
    """
    if params.get("exit"):
        os._exit(70)
    if params.get("warn"):
        from ...errors import LstdmuWarning

        warnings.warn(str(params["warn"]), LstdmuWarning, stacklevel=2)
    if params.get("calls_dir"):
        Path(params["calls_dir"]).mkdir(parents=True, exist_ok=True)
        Path(params["calls_dir"], f"{seed}-{os.getpid()}-{uuid.uuid4().hex}").touch()
    if params.get("after"):
        folder, n = Path(params["after"][0]), int(params["after"][1])
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            done = [p for p in folder.rglob("*.json") if not p.name.startswith(".")]
            if len(done) >= n:
                break
            time.sleep(0.01)
    if params.get("sleep"):
        time.sleep(float(params["sleep"]))
    if params.get("fail"):
        raise RuntimeError(f"demo task asked to fail (seed {seed})")
    rng = np.random.default_rng(seed)
    n = int(params.get("n", 30))
    a = rng.standard_normal((n, n))
    b = rng.standard_normal(n)
    sol = np.linalg.solve(a @ a.T + n * np.eye(n), b)
    metrics: list[tuple[str, Any]] = [
        ("norm", float(np.linalg.norm(sol))),
        ("mean", float(sol.mean())),
        ("max_abs", float(np.abs(sol).max())),
        ("draws", int(rng.integers(0, 2**62))),
        ("third", math.fsum(sol.tolist()) / 3.0),
    ]
    metrics += [(f"env:{name}", os.environ.get(name)) for name in params.get("env", ())]
    base = {k: params.get(k, d) for k, d in (("figure", "demo"), ("variant", "demo"))}
    base |= {"x": params.get("x", 0), "run": params.get("run", 0), "seed": seed}
    return [base | {"metric": m, "value": v} for m, v in metrics]
