"""Streaming: peak memory and time of the estimators on chunked sources, per size.

Each measurement runs in a fresh subprocess (``python -m benchmarks.streaming
--child ...``) so that its peak resident set size is its own (``VmHWM`` of
``/proc/self/status``; ``getrusage(RUSAGE_SELF).ru_maxrss`` where there is no
``/proc``, but on Linux that one inherits the parent's peak across fork and exec).
Sources: pendulum transitions generated chunk by chunk (never all in memory;
:class:`benchmarks._common.SyntheticChunks`), and the same
transitions written to a ``.npz`` and a Parquet file and read back with
:func:`lstdmu.io.read_chunks`. A second subprocess per point measures the peak of
the Python heap with ``tracemalloc`` (numpy's buffers included), which leaves out
the interpreter and the shared libraries; a thread samples ``RssAnon`` (resident
memory that no file backs: a memory-mapped input file's pages are not in it).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ESTIMATORS = ("lstd_mu", "lstd_mu_q", "lspi")
LSPI_ITERATIONS = 2


@dataclass
class Point:
    source: str
    estimator: str
    n: int
    chunk: int
    seconds: float  # median over runs
    peak_rss_mib: float
    setup_rss_mib: float  # peak RSS after imports and set-up, before the estimator runs
    anon_peak_mib: float  # peak RssAnon (sampled): resident memory that no file backs
    heap_peak_mib: float | None
    runs: int


def peak_rss_kib() -> int:
    """Peak resident set size of this process in KiB: ``VmHWM`` from ``/proc/self/status``
    (reset by ``exec``), else ``ru_maxrss`` (which on Linux keeps the parent's peak
    across fork and exec, so it would report the benchmark driver's size)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def _status_kib(field: str) -> int | None:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


class AnonPeak:
    """The peak of ``RssAnon`` (resident memory not backed by files, e.g. not the pages of a
    memory-mapped input file), sampled every few milliseconds in a thread."""

    def __init__(self, interval: float = 0.002) -> None:
        import threading

        self.peak = _status_kib("RssAnon") or 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(interval,), daemon=True)

    def _run(self, interval: float) -> None:
        while not self._stop.wait(interval):
            self.peak = max(self.peak, _status_kib("RssAnon") or 0)

    def __enter__(self) -> AnonPeak:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, _status_kib("RssAnon") or 0)


def _child(args: argparse.Namespace) -> None:
    import time
    import tracemalloc

    import numpy as np

    from lstdmu import lspi, lstd_mu, lstd_mu_q
    from lstdmu.policies import GreedyPolicy

    from ._common import GAMMA, SyntheticChunks, pendulum_features, pendulum_reward

    f, sa = pendulum_features()
    if args.source == "synthetic":
        source = SyntheticChunks(args.n, args.chunk, seed=3)
    else:
        from lstdmu.io import read_chunks

        source = read_chunks(args.path, args.chunk)
    policy = GreedyPolicy(np.random.default_rng(0).normal(size=sa.n_features), sa)
    setup = peak_rss_kib()
    if args.tracemalloc:
        tracemalloc.start()
    with AnonPeak() as anon:
        t0 = time.perf_counter()
        if args.estimator == "lstd_mu":
            out = lstd_mu(source, f, f, gamma=GAMMA).n_transitions
        elif args.estimator == "lstd_mu_q":
            out = lstd_mu_q(source, policy, f, sa, gamma=GAMMA).n_transitions
        else:
            res = lspi(source, pendulum_reward, sa, gamma=GAMMA, eps=0.0, max_iter=LSPI_ITERATIONS)
            out = res.n_iterations
        seconds = time.perf_counter() - t0
    heap = tracemalloc.get_traced_memory()[1] if args.tracemalloc else None
    peak = peak_rss_kib()
    result = {"seconds": seconds, "peak_kib": peak, "setup_kib": setup, "anon_kib": anon.peak}
    print(json.dumps({**result, "heap": heap, "out": out}))


def _spawn(**kw) -> dict:
    cmd = [sys.executable, "-m", "benchmarks.streaming", "--child"]
    for k, v in kw.items():
        if v is True:
            cmd.append(f"--{k}")
        elif v not in (None, False):
            cmd += [f"--{k}", str(v)]
    root = Path(__file__).resolve().parent.parent
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=root, check=False)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def write_files(n: int, chunk: int, folder: Path) -> dict[str, Path]:
    """The synthetic stream of ``n`` transitions as Parquet (written chunk by chunk) and
    ``.npz`` (joined in memory by the writer: a subprocess, so the parent stays small)."""
    code = (
        "import sys; from benchmarks._common import SyntheticChunks; from lstdmu.io import save; "
        f"src = SyntheticChunks({n}, {chunk}, seed=3); save(src, sys.argv[1])"
    )
    out = {}
    root = Path(__file__).resolve().parent.parent
    for kind in ("parquet", "npz"):
        path = folder / f"pendulum_{n}.{kind}"
        subprocess.run([sys.executable, "-c", code, str(path)], check=True, cwd=root)
        out[kind] = path
    return out


def measure(
    source: str, estimator: str, n: int, chunk: int, runs: int, path: Path | None = None
) -> Point:
    import numpy as np

    results = [
        _spawn(source=source, estimator=estimator, n=n, chunk=chunk, path=path) for _ in range(runs)
    ]
    heap = _spawn(source=source, estimator=estimator, n=n, chunk=chunk, path=path, tracemalloc=True)
    return Point(
        source,
        estimator,
        n,
        chunk,
        float(np.median([r["seconds"] for r in results])),
        max(r["peak_kib"] for r in results) / 1024,
        max(r["setup_kib"] for r in results) / 1024,
        max(r["anon_kib"] for r in results) / 1024,
        heap["heap"] / 2**20,
        runs,
    )


def run(sizes: list[int], chunk: int, runs: int, files: bool = True) -> list[Point]:
    points = []
    for n in sizes:
        for est in ESTIMATORS:
            points.append(measure("synthetic", est, n, chunk, runs))
    if files:
        with tempfile.TemporaryDirectory(prefix="lstdmu-bench-") as tmp:
            for n in sizes:
                paths = write_files(n, chunk, Path(tmp))
                for kind, path in paths.items():
                    points.append(measure(kind, "lstd_mu", n, chunk, runs, path))
                for path in paths.values():
                    path.unlink()
    return points


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--child", action="store_true")
    p.add_argument("--source", default="synthetic")
    p.add_argument("--estimator", default="lstd_mu")
    p.add_argument("--n", type=int, default=10**6)
    p.add_argument("--chunk", type=int, default=1 << 16)
    p.add_argument("--path", default=None)
    p.add_argument("--tracemalloc", action="store_true")
    args = p.parse_args(argv)
    if args.child:
        _child(args)
    else:
        for pt in run([args.n], args.chunk, 1):
            print(pt)


if __name__ == "__main__":
    main()
