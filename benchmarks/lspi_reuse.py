"""LSPI's bootstrap products kept by greedy actions (issue 19): before and after in one run.

    python -m benchmarks.lspi_reuse [--rounds 3] [--xs 10 100 1000] [--tasks 0 25]
                                    [--acrobot 10]

*Fig. 6*: one fit of every method (``fit_methods``) on run 0's data of the committed
MountainCar reproduction (``docs/reproduction/mountaincar/config.json``) at each N in
``--xs``: Abbeel & Ng's 40 iterations, each a full LSPI call from zero weights on the
same prepared batch. *Acrobot* (``--acrobot ITERS``): ``learn``'s Python path of
:mod:`benchmarks.learn_acrobot` (30,849 transitions, ``rbf:2``, gamma 0.99) for ITERS
Abbeel & Ng iterations. *Before*: the kept products switched off (every bootstrap
product made again, the code path of ``main``); *after*: as shipped. The two sides run
in turn in this process, ``--rounds`` times; medians of the wall and CPU seconds, the
load average printed at the start and the end, and the share of bootstrap products
that repeated one already kept. The fits are also compared: the same policies' weights
bit for bit on both sides (a repeated product is the same array).
"""

from __future__ import annotations

import argparse
import json
import os
import time
import warnings
from pathlib import Path

import numpy as np

import lstdmu.td.statistics as st

HERE = Path(__file__).resolve().parent
CONFIG = HERE.parent / "docs" / "reproduction" / "mountaincar" / "config.json"


class Switch:
    """Turns the kept bootstrap products off (nothing remembered) or on, and counts."""

    def __init__(self) -> None:
        self.remember = st._remember
        self.made = self.reused = 0

    def set(self, on: bool) -> None:
        def counting(cache, key, value):
            if key in cache:
                self.reused += 1
            else:
                self.made += 1
            if on:
                self.remember(cache, key, value)

        st._remember = counting

    def restore(self) -> None:
        st._remember = self.remember


def _weights(obj) -> list[np.ndarray]:
    """The weight arrays of the fitted policies (for the bit-for-bit comparison)."""
    out = []
    for pol in obj.values() if isinstance(obj, dict) else [obj]:
        w = getattr(pol, "weights", None)
        if isinstance(w, np.ndarray):
            out.append(w)
    return out


def fig6_case(x: int):
    from lstdmu.experiments.mountaincar import (
        MountainCarExperiment,
        first_transitions,
        fit_methods,
        run_data,
    )

    meta = json.loads(CONFIG.read_text(encoding="utf-8"))
    cfg = MountainCarExperiment.from_dict(meta["mountaincar"])
    episodes, batch, _ = run_data(cfg, int(meta["seed"]), 0)
    d_e = first_transitions(episodes, x)
    return lambda: _weights(fit_methods(cfg, d_e, batch)[0])


def fig6_task(index: int):
    """The sweep's task ``index`` of the committed fig6 table (10 runs, their evaluation)."""
    from benchmarks.check_reproduction import load_reference, reference_tasks
    from lstdmu.experiments.mountaincar import mountaincar_run

    _, meta = load_reference(CONFIG.parent)
    task = reference_tasks(meta)[index]

    def run() -> list[np.ndarray]:
        rows = mountaincar_run(task.params, task.seed)
        return [np.array([r["value"] for r in rows], dtype=float)]

    return task.key, run


def acrobot_case(iters: int):
    import tempfile

    from .learn_acrobot import fit

    folder = Path(tempfile.mkdtemp(prefix="lstdmu-acrobot-"))

    def run() -> list[np.ndarray]:
        out = fit(folder, iters)
        return [np.asarray(w) for w in out["weights"]] + [np.asarray(out["t"])]

    return run


def measure(name: str, fit, rounds: int) -> dict:
    switch = Switch()
    times = {False: [], True: []}
    cpu = {False: [], True: []}
    shares, results = [], {}
    try:
        for r in range(rounds):
            for on in (False, True) if r % 2 == 0 else (True, False):
                switch.set(on)
                switch.made = switch.reused = 0
                t0, c0 = time.perf_counter(), time.process_time()
                results[on] = fit()
                times[on].append(time.perf_counter() - t0)
                cpu[on].append(time.process_time() - c0)
                if on:
                    shares.append(switch.reused / max(1, switch.made + switch.reused))
    finally:
        switch.restore()
    same = len(results[False]) == len(results[True]) and all(
        np.array_equal(a, b, equal_nan=True)
        for a, b in zip(results[False], results[True], strict=True)
    )
    med = {k: float(np.median(v)) for k, v in (("before", times[False]), ("after", times[True]))}
    mcpu = {k: float(np.median(v)) for k, v in (("before", cpu[False]), ("after", cpu[True]))}
    return {
        "case": name,
        "before_s": med["before"],
        "after_s": med["after"],
        "ratio": med["after"] / med["before"],
        "cpu_before_s": mcpu["before"],
        "cpu_after_s": mcpu["after"],
        "cpu_ratio": mcpu["after"] / mcpu["before"],
        "reused_share": float(np.median(shares)),
        "same_weights": same,
        "n_policies": len(results[True]),
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--xs", type=int, nargs="*", default=[10, 100, 1000])
    ap.add_argument("--acrobot", type=int, default=0, help="Abbeel & Ng iterations (0: skip)")
    ap.add_argument("--tasks", type=int, nargs="*", default=[], help="fig6 sweep tasks (index)")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    print(f"load at start {os.getloadavg()[0]:.1f}", flush=True)
    cases = [(f"fig6 x={x}", fig6_case(x)) for x in args.xs]
    for index in args.tasks:
        key, run = fig6_task(index)
        cases.append((f"fig6 task {key}", run))
    if args.acrobot:
        cases.append((f"acrobot rbf:2, {args.acrobot} iterations", acrobot_case(args.acrobot)))
    for name, fit in cases:
        fit()  # warm-up: imports, caches of the feature maps
        row = measure(name, fit, args.rounds)
        print(
            f"{row['case']}: before {row['before_s']:.2f} s, after {row['after_s']:.2f} s "
            f"(after / before {row['ratio']:.2f}; CPU {row['cpu_before_s']:.2f} -> "
            f"{row['cpu_after_s']:.2f} s, {row['cpu_ratio']:.2f}); bootstrap products "
            f"reused {100 * row['reused_share']:.0f}%; {row['n_policies']} arrays (weights, values)"
            " "
            f"{'bit for bit the same' if row['same_weights'] else 'DIFFERENT'}; "
            f"load {os.getloadavg()[0]:.1f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
