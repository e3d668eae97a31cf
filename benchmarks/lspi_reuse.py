"""LSPI's bootstrap products kept by greedy actions (issue 19): before and after in one run.

    python -m benchmarks.lspi_reuse [--rounds 3] [--xs 10 100 1000] [--tasks 0 25]
                                    [--acrobot 10] [--wide 5]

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

*Wide* (``--wide REPEATS``): where an LSPI iteration under a greedy policy not met
before goes, on Acrobot-v1 ``rbf:3`` (50,000 random transitions, 730 state and 2190
state-action features; :mod:`benchmarks.learn`'s case). Each repeat times one
iteration (its kept products dropped first), split by wrapping its parts (the greedy
actions, the row gathers into the reused buffers, the action pairs' GEMMs, the solve;
the rest is the sort keys, ``A = Gram - gamma bootstrap`` and the calls around), and
then the reference: the same GEMMs on rows grouped beforehand (bare numpy) plus one LU
solve. Medians over the repeats, interleaved with the reference.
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


def wide(repeats: int, n: int = 50_000, seed: int = 0) -> dict:
    import gymnasium as gym
    import scipy.linalg as sla

    import lstdmu
    import lstdmu.features.design as design
    from lstdmu.features import StateAction
    from lstdmu.features.spec import parse_features
    from lstdmu.policies import GreedyPolicy

    env = gym.make("Acrobot-v1")
    data = lstdmu.collect(env, "random", n_transitions=n, seed=seed)
    obs = np.concatenate([data.observations, data.next_observations])
    phi = parse_features("rbf:3", obs, observation_space=env.observation_space)
    sa = StateAction(phi, 3)
    prepared = st.prepare(data, sa)
    w = np.random.default_rng(seed).normal(size=sa.n_features)
    b = np.ones((sa.n_features, 1))
    parts: dict[str, float] = {}

    def timed(owner, name: str, label: str):
        fn = getattr(owner, name)

        def wrapper(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                parts[label] = parts.get(label, 0.0) + time.perf_counter() - t0

        setattr(owner, name, wrapper)
        return fn

    saved = [
        (design, "_dense_pairs", timed(design, "_dense_pairs", "GEMMs")),
        (design._GatherBuffer, "take", timed(design._GatherBuffer, "take", "gathers")),
        (st, "_greedy_rows", timed(st, "_greedy_rows", "greedy actions")),
        (st, "solve_system", timed(st, "solve_system", "solve")),
    ]

    def iteration(k: int) -> float:
        for qc in prepared.chunks:  # a policy not met before: its product made
            qc.bootstraps.clear()
        t0 = time.perf_counter()
        stats = st.lstd_statistics(prepared, None, sa, gamma=0.99,
                                   policy=GreedyPolicy(w + k * 1e-3, sa), with_b=False)  # fmt: skip
        st.solve_system(stats.system(0.1)[0], b)
        return time.perf_counter() - t0

    try:
        iteration(0)  # the next states' base features, computed once per batch
        f, fn = phi(data.observations), phi(data.next_observations)
        nxt = GreedyPolicy(w, sa)(data.next_observations)
        pairs = [(data.actions == a) & (nxt == c) for a in range(3) for c in range(3)]
        pairs = [(np.ascontiguousarray(f[r]), np.ascontiguousarray(fn[r])) for r in pairs]
        a_mat = st.lstd_statistics(prepared, None, sa, gamma=0.99, policy=GreedyPolicy(w, sa),
                                   with_b=False).system(0.1)[0]  # fmt: skip
        rows: dict[str, list[float]] = {}
        for k in range(1, repeats + 1):
            parts.clear()
            rows.setdefault("iteration", []).append(iteration(k))
            for label, v in parts.items():
                rows.setdefault(label, []).append(v)
            t0 = time.perf_counter()
            for x, y in pairs:
                x.T @ y
            rows.setdefault("reference GEMMs", []).append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            sla.lu_solve(sla.lu_factor(a_mat), b)
            rows.setdefault("reference solve", []).append(time.perf_counter() - t0)
    finally:
        for owner, name, fn in saved:
            setattr(owner, name, fn)
    med = {k: float(np.median(v)) for k, v in rows.items()}
    named = sum(med[k] for k in ("GEMMs", "gathers", "greedy actions", "solve"))
    med["rest"] = med["iteration"] - named
    med["ratio"] = med["iteration"] / (med["reference GEMMs"] + med["reference solve"])
    return med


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
    ap.add_argument("--wide", type=int, default=0,
                    help="repeats of the wide rbf:3 iteration split (0: skip)")  # fmt: skip
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    print(f"load at start {os.getloadavg()[0]:.1f}", flush=True)
    if args.wide:
        med = wide(args.wide)
        it = med["iteration"]
        print("wide LSPI iteration (Acrobot rbf:3, 50,000 transitions, q = 2190), medians of "
              f"{args.wide}: iteration {it:.3f} s = "
              + ", ".join(f"{k} {med[k]:.3f} s ({100 * med[k] / it:.0f}%)"
                          for k in ("GEMMs", "gathers", "greedy actions", "solve", "rest"))
              + f"; reference GEMMs {med['reference GEMMs']:.3f} s + solve "
              f"{med['reference solve']:.3f} s; iteration / reference {med['ratio']:.2f}; "
              f"load {os.getloadavg()[0]:.1f}", flush=True)  # fmt: skip
        if not (args.xs or args.tasks or args.acrobot):
            return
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
