"""``python -m benchmarks.mountaincar21 [--seeds 10] [--out FOLDER]``: the authors' mountain car
from the command line (issue 21): ``lstdmu learn --algorithm scirl`` and ``--algorithm csi``
on 100 expert transitions and the random batch, then ``lstdmu evaluate``; mean steps to the
goal per data seed, with a 95% bootstrap CI over the seeds.

Data of seed ``r``: ``examples/mountaincar_authors.py --seed r`` (the fig6 experiment's run
``r``, base seed 0): the first 100 transitions of the expert's episodes (the last one marked
truncated) and 1000 random-action episodes of 5 steps from uniform start states, each in an
``.npz``. Every command is the real CLI in a child process, from the repository's folder;
``lstdmu evaluate --import examples.mountaincar_authors`` runs each policy on
``examples/MountainCarAuthors-v0``: start states uniform outside the goal (fig6's box) and
episodes cut at 300 steps (fig6's cap), so the mean episode length is fig6's mean steps to
the goal (on 100 start states per seed, where fig6 draws 10 per run). ``scirl-rbf7`` is
SCIRL with the grid-spacing width (``rbf:7``, 1/6 of the range), ``csi-ridge`` CSI with its
default ridge regressor.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from examples.mountaincar_authors import AUTHORS_ID, write

#: lstdmu learn's settings: fig6's (gamma, ridge, LSPI threshold and cap), the authors' width
LEARN = [
    "--features", "rbf:7@0.1", "--env", "lstdmu/MountainCar-v0", "--gamma", "0.9",
    "--ridge", "0.1", "--lspi-eps", "0.01", "--lspi-max-iter", "20", "--no-progress",
]  # fmt: skip
ALGORITHMS = {
    "scirl": ["--algorithm", "scirl"],
    "csi": ["--algorithm", "csi", "--option", "regressor=svr"],
    "csi-ridge": ["--algorithm", "csi"],
    "scirl-rbf7": ["--algorithm", "scirl", "--features", "rbf:7"],  # the last --features wins
}
PUBLISHED = {"scirl": 58.8, "csi": 64.5, "csi-ridge": 64.5, "scirl-rbf7": 58.8}


def cli(*args: str) -> str:
    out = subprocess.run(
        [sys.executable, "-m", "lstdmu.cli", *args], capture_output=True, text=True, check=False
    )
    if out.returncode:
        raise RuntimeError(f"lstdmu {' '.join(args)} failed:\n{out.stdout}\n{out.stderr}")
    return out.stdout


def one_seed(run: int, folder: Path, episodes: int) -> dict[str, float]:
    """Mean steps to the goal of each algorithm's policy, data of ``run``."""
    folder.mkdir(parents=True, exist_ok=True)
    expert, other = write(run, 100, str(folder / "mcar"))
    compare = []
    for name, flags in ALGORITHMS.items():
        out = folder / name
        cli("learn", str(expert), "--other", str(other), *LEARN, *flags, "--out", str(out))
        compare.append(f"{name}={out / 'policy.json'}")
    res = folder / "evaluate.json"
    first, *rest = compare
    args = [first, AUTHORS_ID, "--import", "examples.mountaincar_authors", "--episodes"]
    args += [str(episodes), "--seed", str(run), "--out", str(res)]
    cli("evaluate", *args, *[x for c in rest for x in ("--compare", c)])
    results = json.loads(res.read_text())["results"]
    return {name: float(np.mean(results[name]["lengths"])) for name in ALGORITHMS}


def ci(values: np.ndarray, seed: int = 0) -> tuple[float, float]:
    """95% bootstrap CI of the mean (9999 resamples)."""
    rng = np.random.default_rng(seed)
    means = rng.choice(values, size=(9999, len(values))).mean(axis=1)
    return float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    root = args.out or Path(tempfile.mkdtemp(prefix="mcar21-"))
    per = []
    t0 = time.perf_counter()
    for run in range(args.seeds):
        row = one_seed(run, root / f"seed-{run:02d}", args.episodes)
        per.append(row)
        print(run, {k: round(v, 1) for k, v in row.items()}, flush=True)
    print(f"{args.seeds} seeds x {args.episodes} episodes, {time.perf_counter() - t0:.0f} s")
    print("| algorithm | mean steps [95% CI over seeds] | published |")
    print("| --- | --- | --- |")
    for name in ALGORITHMS:
        v = np.array([r[name] for r in per])
        lo, hi = ci(v)
        print(f"| {name} | {v.mean():.1f} [{lo:.1f}, {hi:.1f}] | {PUBLISHED[name]} |")


if __name__ == "__main__":
    main()
