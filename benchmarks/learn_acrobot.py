"""``lstdmu learn`` on Acrobot user data (issue 19): time, profile, before and after.

The data: 10 episodes of the quality benchmark's scripted Acrobot expert
(:func:`benchmarks.quality.control.acrobot_expert`, seed 0) as the expert file, and
random-action Acrobot-v1 transitions (seed 1) as ``--other``, 30,849 in all; ``rbf:2``
(65 state, 195 state-action features), gamma 0.99, eps 0.1 absolute (``stop``), at
most ``--iters`` iterations, the default estimator (the averager) and rule.

``python -m benchmarks.learn_acrobot --iters 40`` times the Python path of ``learn``
(``ApprenticeshipLearner.from_problem`` on the CLI's batch); ``--profile`` prints a
cProfile of one fit; ``--before OLD/src`` runs the same fit with another tree's
``lstdmu`` in turn with this one (a fresh process per fit, ``--rounds`` rounds,
medians), and says how far apart their records are; ``--cli`` times ``lstdmu learn``
itself instead (its default relative eps; a fresh output folder per run).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
N_TOTAL = 30_849


def make_data(folder: Path) -> tuple[Path, Path]:
    """Write ``expert.npz`` and ``random.npz`` in ``folder`` (once; reused)."""
    expert_path, other_path = folder / "expert.npz", folder / "random.npz"
    if expert_path.exists() and other_path.exists():
        return expert_path, other_path
    import gymnasium as gym

    import lstdmu
    import lstdmu.io

    from .quality.control import acrobot_expert

    env = gym.make("Acrobot-v1")
    expert = lstdmu.collect(env, acrobot_expert, n_episodes=10, seed=0)
    other = lstdmu.collect(env, "random", n_transitions=N_TOTAL - len(expert), seed=1)
    lstdmu.io.save(expert, expert_path)
    lstdmu.io.save(other, other_path)
    return expert_path, other_path


def fit(folder: Path, iters: int, profile: bool = False) -> dict:
    """One fit of ``learn``'s Python path; its time and what it found."""
    import numpy as np

    from lstdmu.cli.learn import load_batch
    from lstdmu.irl import ALGORITHMS, BatchProblem

    expert_path, other_path = make_data(folder)
    batch = load_batch(str(expert_path), [str(other_path)], "rbf:2", "Acrobot-v1", None)
    problem = BatchProblem(
        expert=batch.expert, data=batch.pool, phi=batch.phi, psi_sa=batch.psi_sa,
        gamma=0.99, ridge=0.1, lspi_eps=0.1, lspi_max_iter=20, solver="lspi",
    )  # fmt: skip
    learner = ALGORITHMS["abbeel-ng"].from_problem(
        problem, eps=0.1, stop="absolute", max_iter=iters
    )
    start = time.perf_counter()
    if profile:
        import cProfile
        import pstats

        prof = cProfile.Profile()
        prof.runcall(learner.fit, batch.expert)
        seconds = time.perf_counter() - start
        pstats.Stats(prof).sort_stats("cumulative").print_stats(45)
    else:
        learner.fit(batch.expert)
        seconds = time.perf_counter() - start
    res = learner.result_
    return {
        "seconds": seconds,
        "n": len(batch.pool),
        "iterations": len(res.records),
        "t": [float(r.t) for r in res.records],
        "error": [float(r.estimated_error) for r in res.records],
        "selected": res.selected,
        "picks": res.picks,
        "mu": [r.mu.tolist() for r in res.records],
        "weights": [getattr(r.policy, "weights", np.zeros(0)).tolist() for r in res.records],
    }


def _child(src: str, folder: Path, iters: int) -> dict:
    code = (
        "import json, sys; from pathlib import Path; from benchmarks.learn_acrobot import fit; "
        f"print('RESULT', json.dumps(fit(Path({str(folder)!r}), {iters})))"
    )
    env = {**os.environ, "PYTHONPATH": f"{src}:{HERE.parent}", "OPENBLAS_NUM_THREADS": "1"}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout
    line = [x for x in out.splitlines() if x.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT ") :])


def _cli(src: str, folder: Path, iters: int) -> dict:
    """``lstdmu learn`` itself (its defaults: the relative eps) in a fresh process and an
    empty output folder: wall time and what its summary says."""
    out = Path(tempfile.mkdtemp(prefix="lstdmu-learn-"))
    code = "import sys; from lstdmu.cli import main; sys.argv[0] = 'lstdmu'; main()"
    cmd = [sys.executable, "-c", code, "learn", str(folder / "expert.npz"), "--other",
           str(folder / "random.npz"), "--env", "Acrobot-v1", "--features", "rbf:2",
           "--gamma", "0.99", "--max-iter", str(iters), "--out", str(out / "run"),
           "--no-progress"]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": src, "OPENBLAS_NUM_THREADS": "1"}
    start = time.perf_counter()
    subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    seconds = time.perf_counter() - start
    summary = json.loads((out / "run" / "summary.json").read_text())
    keep = ("converged", "final_t", "chosen_iteration", "chosen_by")
    return {"seconds": seconds, **{k: summary.get(k) for k in keep}}


def _compare(before: dict, after: dict) -> None:
    """How far the two sides' records are apart (bit for bit, or the largest relative gap)."""
    import numpy as np

    print(f"records {before['iterations']} / {after['iterations']}; selected "
          f"{before['selected']} / {after['selected']}; picks equal: "
          f"{before['picks'] == after['picks']} ({after['picks']})")  # fmt: skip
    for k in ("t", "error", "mu", "weights"):
        if before["iterations"] != after["iterations"]:
            break
        a, b = (np.concatenate([np.ravel(np.asarray(x, dtype=float)) for x in side[k]])
                for side in (before, after))  # fmt: skip
        if np.array_equal(a, b, equal_nan=True):
            print(f"  {k}: identical bit for bit")
            continue
        gap = np.nanmax(np.abs(a - b)) / max(np.nanmax(np.abs(a)), 1e-300)
        print(f"  {k}: largest gap {gap:.3g} of the largest |value|")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iters", type=int, default=40)
    ap.add_argument("--data", type=Path, default=None, help="folder of the data (default: temp)")
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--before", default=None, help="another tree's src/ to compare with")
    ap.add_argument("--after", default=str(HERE.parent / "src"), help="this side's src/")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--cli", action="store_true", help="time `lstdmu learn` itself")
    args = ap.parse_args(argv)
    folder = args.data or Path(tempfile.mkdtemp(prefix="lstdmu-acrobot-"))
    folder.mkdir(parents=True, exist_ok=True)
    make_data(folder)
    print(f"load before {os.getloadavg()}", flush=True)
    if args.before is None:
        r = fit(folder, args.iters, profile=args.profile)
        print(json.dumps({k: r[k] for k in ("seconds", "n", "iterations", "selected")}))
        print(f"load after {os.getloadavg()}")
        return 0
    sides = {"before": args.before, "after": args.after}
    times: dict[str, list[float]] = {k: [] for k in sides}
    found: dict[str, dict] = {}
    for rnd in range(args.rounds):
        for name, src in sides.items():
            r = (_cli if args.cli else _child)(src, folder, args.iters)
            times[name].append(r["seconds"])
            found[name] = r
            what = r if args.cli else f"{r['iterations']} records"
            print(f"round {rnd} {name}: {r['seconds']:.1f} s, {what}, "
                  f"load {os.getloadavg()[0]:.1f}", flush=True)  # fmt: skip
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"median before {med['before']:.1f} s, after {med['after']:.1f} s, "
          f"after / before {med['after'] / med['before']:.3f}")  # fmt: skip
    if not args.cli:
        _compare(found["before"], found["after"])
    print(f"load after {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
