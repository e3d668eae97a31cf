"""Fuzz every file lstdmu reads: mutated files and size bombs, counted by outcome.

``python -m benchmarks.fuzz_io [--cases 3000] [--seed 0] [--timeout 30]``

Valid files are written by lstdmu itself: transitions (an uncompressed ``.npz``, a
Parquet file and an ``np.savez_compressed`` archive), a saved policy and a saved
reward (JSON and arrays, each mutated on its own), a sweep's run file, and
``lstdmu learn``'s ``checkpoint.json``. Each case mutates one of them with a seeded
``numpy.random.Generator`` (1 to 4 flipped bits, 1 to 8 random bytes, or, in the
JSON files, one number changed to another value) and reads it in a child process with a timeout:
transitions with :func:`lstdmu.io.load` and :func:`lstdmu.io.read_chunks`, a
policy / reward with ``load_policy`` / ``load_reward``, a run file by rerunning the
sweep (:func:`lstdmu.experiments.sweep.run_sweep`), a checkpoint by rerunning ``lstdmu learn``
on its folder. Every read is counted:

- ``identical``: loaded to exactly the original content (a byte that carries no
  data: a zip timestamp, Parquet statistics, JSON whitespace; or a bad run file
  recomputed, a bad checkpoint refused by learn's own rerun);
- ``refused``: the project's documented errors: ``DataError``, or ``error:`` and
  exit 2 for the command line;
- ``altered``: loaded without error to other content (target 0: every one of
  these formats is checksummed);
- ``crash``: any other exception, or the child process dying (target 0);
- ``hang``: no answer within the timeout (target 0; the child is replaced).

Then the size bombs of :mod:`benchmarks.bombs` are loaded the same way. The peak
memory is the children's largest ``ru_maxrss``, against a bound of the child's
resident size after its imports plus :data:`MEMORY_MARGIN_MB`.
"""

from __future__ import annotations

import argparse
import functools
import json
import multiprocessing as mp
import os
import re
import resource
import shutil
import sys
import tempfile
import warnings
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

import numpy as np

KINDS = (
    "npz", "parquet", "npz_compressed", "policy_json", "policy_npz", "reward_json",
    "reward_npz", "run_file", "checkpoint",
)  # fmt: skip
# learn reruns are the slowest cases: at most this share of them
CHECKPOINT_SHARE = 0.05
# Above the child's resident size after its imports: the loaders' free allowance
# (lstdmu._limits.FREE_BYTES, 64 MiB) and the working memory of one small case.
MEMORY_MARGIN_MB = 128
_FIELDS = (
    "observations", "actions", "next_observations", "terminations", "truncations",
    "episode_starts", "rewards", "weights",
)  # fmt: skip
_LEARN = ("--env", "lstdmu/GridWorld-v0", "--max-iter", "3", "--no-progress")


@functools.lru_cache(maxsize=1)
def valid_transitions() -> Any:
    """Pendulum transitions (2-d float observations) with rewards, weights and ends."""
    import lstdmu

    t = lstdmu.collect("lstdmu/InvertedPendulum-v0", "random", n_transitions=40, seed=0)
    trunc = np.zeros(len(t), dtype=bool)
    trunc[17] = True
    return t.replace(weights=np.linspace(0.5, 1.5, len(t)), truncations=trunc)


def _policy_and_reward() -> tuple[Any, Any]:
    from lstdmu.features import RBF, StateAction
    from lstdmu.policies import GreedyPolicy
    from lstdmu.policies.rewards import LinearReward

    rbf = RBF.from_bounds([-1.0, -2.0], [1.0, 2.0], 3)
    w = np.linspace(-1.0, 1.0, rbf.n_features * 3)
    return GreedyPolicy(w, StateAction(rbf, 3)), LinearReward(w[: rbf.n_features], rbf)


def _sweep_tasks() -> list[Any]:
    from lstdmu.experiments.sweep import Task

    params = {"figure": "demo", "variant": "v", "x": 1, "n": 25}
    return [
        Task(key=f"demo/v/x=1/run={r:03d}", fn="lstdmu.experiments.sweep.demo:demo_task",
             params={**params, "run": r}, seed=r)
        for r in range(2)
    ]  # fmt: skip


def write_valid(folder: Path) -> dict[str, tuple[Path, Path]]:
    """Per kind: (template folder, the file in it that the cases mutate)."""
    import lstdmu
    from lstdmu import io as lio
    from lstdmu.experiments.sweep import run_path, run_sweep
    from lstdmu.policies.serialize import save_policy, save_reward

    out: dict[str, tuple[Path, Path]] = {}

    def fresh(kind: str) -> Path:
        (folder / kind).mkdir(parents=True)
        return folder / kind

    t = valid_transitions()
    out["npz"] = (fresh("npz"), lio.save(t, folder / "npz" / "v.npz"))
    out["parquet"] = (fresh("parquet"), lio.save(t, folder / "parquet" / "v.parquet"))
    path = fresh("npz_compressed") / "c.npz"
    np.savez_compressed(path, **{k: getattr(t, k) for k in _FIELDS})
    out["npz_compressed"] = (path.parent, path)
    policy, reward = _policy_and_reward()
    for kind, save, obj in (("policy", save_policy, policy), ("reward", save_reward, reward)):
        d = fresh(kind + "_json")
        json_path = save(obj, d / kind)
        out[kind + "_json"] = (d, json_path)
        d2 = folder / (kind + "_npz")
        shutil.copytree(d, d2)
        out[kind + "_npz"] = (d2, next(d2.glob("*.npz")))
    d = fresh("run_file")
    tasks = _sweep_tasks()
    run_sweep(tasks, d, progress=False)
    out["run_file"] = (d, run_path(d, tasks[1].key))
    d = fresh("checkpoint")
    data = lstdmu.collect("lstdmu/GridWorld-v0", "random", n_transitions=300, seed=0)
    lio.save(data, d / "expert.npz")
    res = _invoke_learn(d)
    if res[0] != 0:
        raise RuntimeError(f"lstdmu learn failed on the template: {res[1]}")
    out["checkpoint"] = (d, d / "out" / "checkpoint.json")
    return out


_NUMBER = re.compile(rb"(?<![\w.\"-])-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?(?![\w.\"])")


def mutate(blob: bytes, rng: np.random.Generator, text: bool = False) -> tuple[bytes, str]:
    b = bytearray(blob)
    u = rng.random()
    numbers = list(_NUMBER.finditer(blob)) if text else []
    if numbers and u < 1 / 3:  # a number that means another value (not a last-bit change)
        m = numbers[int(rng.integers(len(numbers)))]
        value = float(m.group())
        new = str(int(value) + 1) if m.group().lstrip(b"-").isdigit() else repr(2 * value + 1)
        return blob[: m.start()] + new.encode() + blob[m.end() :], "1 number"
    if u < 2 / 3 if text else u < 0.5:
        k = int(rng.integers(1, 5))
        for i in rng.integers(0, len(b) * 8, size=k):
            b[i // 8] ^= 1 << (i % 8)
        return bytes(b), f"{k} bit(s)"
    k = int(rng.integers(1, 9))
    for i in rng.integers(0, len(b), size=k):
        b[i] = int(rng.integers(0, 256))
    return bytes(b), f"{k} byte(s)"


# ----------------------------------------------------------------- child side
def _same(a: Any, b: Any) -> bool:
    for name in _FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        if (x is None) != (y is None):
            return False
        if x is None:
            continue
        if x.dtype != y.dtype or x.shape != y.shape or not np.array_equal(x, y):
            return False
    return True


def _invoke_learn(folder: Path) -> tuple[int, str]:
    from typer.testing import CliRunner

    from lstdmu.cli import app

    # relative paths: a copied case is the same run (learn's settings digest names them)
    args = ["learn", "expert.npz", *_LEARN, "--out", "out"]
    here = os.getcwd()
    os.chdir(folder)
    try:
        res = CliRunner().invoke(app, args)
    finally:
        os.chdir(here)
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        raise res.exception
    return res.exit_code, res.output


def _saved_text(obj: Any, folder: Path, save: Any) -> str:
    """The JSON lstdmu writes for ``obj``: equal texts, equal content (arrays by SHA)."""
    folder.mkdir(exist_ok=True)
    return save(obj, folder / "x").read_text()


def _reads(kind: str, d: Path, reference: str) -> list[Any]:
    """The ways of reading the case in ``d``: callables giving what was read."""
    from lstdmu import DataError
    from lstdmu import io as lio
    from lstdmu.data import concatenate
    from lstdmu.policies.serialize import load_policy, load_reward, save_policy, save_reward

    if kind in ("npz", "parquet", "npz_compressed"):
        path = next(p for p in d.iterdir() if p.suffix in (".npz", ".parquet"))
        return [lambda: lio.load(path), lambda: concatenate(list(lio.read_chunks(path, 7)))]
    if kind.startswith(("policy", "reward")):
        load, save = (load_policy, save_policy) if kind[0] == "p" else (load_reward, save_reward)
        path = next(d.glob("*.json"))
        return [lambda: _saved_text(load(path), d / "resaved", save)]
    if kind == "run_file":
        from lstdmu.experiments.sweep import run_sweep

        def rerun() -> str:
            notes: list[str] = []
            rows = run_sweep(_sweep_tasks(), d, progress=False, notify=notes.append)
            got = json.dumps(rows, sort_keys=True)
            if notes and got == reference:  # set aside and recomputed
                raise DataError(notes[0])
            return got

        return [rerun]

    def relearn() -> str:
        code, output = _invoke_learn(d)
        if code == 2 and "error:" in output:
            raise DataError(output)
        if code != 0:
            raise RuntimeError(f"exit {code}: {output[-200:]}")
        return _learn_outputs(d)

    return [relearn]


def _learn_outputs(d: Path) -> str:
    """Everything learn wrote but the checkpoint, the case's folder name taken out."""
    names = ("policy.json", "reward.json", "mixture.json", "summary.json")
    return "".join((d / "out" / f).read_text().replace(str(d), "<case>") for f in names)


def _read_case(kind: str, folder: str, reference: str) -> list[str]:
    """Outcomes of reading the case in ``folder`` (one per way of reading it)."""
    from lstdmu import DataError

    outcomes = []
    for read in _reads(kind, Path(folder), reference):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                got = read()
            if kind in ("npz", "parquet", "npz_compressed"):
                same = _same(got, valid_transitions())
            else:
                same = got == reference
            outcomes.append("identical" if same else "altered")
        except DataError:
            outcomes.append("refused")
        except Exception as exc:  # counted, not raised: the fuzz goes on
            outcomes.append(f"crash:{type(exc).__name__}: {exc}"[:200])
    return outcomes


def _child_reference(kind: str, folder: str) -> str:
    """What reading the unmutated template gives (an ``identical`` case gives the same)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return _reads(kind, Path(folder), "")[0]()


def _child_case(kind: str, folder: str, reference: str) -> tuple[list[str], float]:
    outcomes = _read_case(kind, folder, reference)
    return outcomes, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _child_bomb(path: str) -> tuple[str, float, float]:
    """Load a bomb: outcome, ru_maxrss before and after (MB)."""
    from lstdmu import DataError
    from lstdmu import io as lio
    from lstdmu.policies.serialize import load_policy

    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            (load_policy if path.endswith(".json") else lio.load)(path)
        outcome = "loaded"
    except DataError:
        outcome = "refused"
    except Exception as exc:
        outcome = f"crash:{type(exc).__name__}: {exc}"[:200]
    return outcome, before, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _child_warm() -> float:
    """Import everything a case uses; the resident size then (MB) is the baseline."""
    import pyarrow.parquet  # noqa: F401

    import lstdmu.cli  # noqa: F401
    import lstdmu.experiments.sweep  # noqa: F401

    valid_transitions()
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


class _Child:
    """One worker process, replaced when a case hangs or kills it."""

    DIED = "died"

    def __init__(self) -> None:
        self._start()

    def _start(self) -> None:
        self.pool = ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"))

    def _replace(self) -> None:
        for proc in list(getattr(self.pool, "_processes", {}).values()):
            proc.kill()
        self.pool.shutdown(wait=False, cancel_futures=True)
        self._start()

    def run(self, fn: Any, args: tuple, timeout: float) -> Any:
        """``fn(*args)`` in the child; None if it hangs, :attr:`DIED` if the child dies."""
        job = self.pool.submit(fn, *args)
        try:
            return job.result(timeout)
        except FutureTimeout:
            self._replace()
            return None
        except BrokenProcessPool:  # an abort or a segfault in the loader
            self._replace()
            return self.DIED

    def close(self) -> None:
        self._replace()
        self.pool.shutdown(wait=False)


# ---------------------------------------------------------------- parent side
def _plan(cases: int, kinds: tuple[str, ...] = KINDS) -> list[str]:
    """The kind of every case: round robin, learn reruns capped at their share."""
    others = [k for k in kinds if k != "checkpoint"]
    if not others:
        return ["checkpoint"] * cases
    n_ckpt = max(1, int(cases * CHECKPOINT_SHARE)) if "checkpoint" in kinds else 0
    plan = [others[i % len(others)] for i in range(cases - n_ckpt)]
    step = len(plan) // max(n_ckpt, 1) + 1
    for j in range(n_ckpt):
        plan.insert(j * step, "checkpoint")
    return plan


def run(
    cases: int, seed: int, timeout: float, bombs: bool = True, kinds: tuple[str, ...] = KINDS
) -> dict[str, Any]:
    from benchmarks import bombs as bomb_builders

    rng = np.random.default_rng(seed)
    counts: dict[str, Counter] = {k: Counter() for k in kinds}
    examples: list[str] = []
    peak, bomb_rows = 0.0, []
    child = _Child()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            root = Path(tmp)
            templates = write_valid(root / "valid")
            baseline = child.run(_child_warm, (), 600)
            references = {}
            for kind, (d, _f) in templates.items():
                if kind not in kinds or kind in ("npz", "parquet", "npz_compressed"):
                    references[kind] = ""
                    continue
                scratch = root / f"ref-{kind}"
                shutil.copytree(d, scratch)
                got = child.run(_child_reference, (kind, str(scratch)), 600)
                references[kind] = got
                shutil.rmtree(scratch)
            for i, kind in enumerate(_plan(cases, kinds)):
                d, target = templates[kind]
                case = root / f"case-{i}"
                shutil.copytree(d, case)
                mutated = case / target.relative_to(d)
                blob, what = mutate(target.read_bytes(), rng, text=target.suffix == ".json")
                mutated.write_bytes(blob)
                got = child.run(_child_case, (kind, str(case), references[kind]), timeout)
                if got is None or got == child.DIED:
                    outcomes, rss = (["hang"] if got is None else ["crash:the process died"]), 0.0
                else:
                    outcomes, rss = got
                peak = max(peak, rss)
                for outcome in outcomes:
                    key = outcome.split(":", 1)[0]
                    counts[kind][key] += 1
                    if key in ("altered", "crash", "hang") and len(examples) < 30:
                        examples.append(f"case {i} ({kind}, {what}): {outcome}")
                shutil.rmtree(case, ignore_errors=True)
            if bombs:
                for name, build in bomb_builders.BUILDERS.items():
                    d = root / f"bomb-{len(bomb_rows)}"
                    d.mkdir()
                    got = child.run(_child_bomb, (str(build(d)),), timeout)
                    if got is None or got == child.DIED:
                        outcome, before, after = ("hang" if got is None else "died"), 0.0, 0.0
                    else:
                        outcome, before, after = got
                    peak = max(peak, after)
                    bomb_rows.append((name, outcome, after - before))
                    shutil.rmtree(d)
    finally:
        child.close()
    return {
        "counts": counts,
        "examples": examples,
        "bombs": bomb_rows,
        "peak_mb": peak,
        "bound_mb": baseline + MEMORY_MARGIN_MB,
        "baseline_mb": baseline,
    }


COLS = ("identical", "refused", "altered", "crash", "hang")


def report(result: dict[str, Any], cases: int, seed: int) -> list[str]:
    lines = [f"{cases} mutated files (seed {seed}); transitions read whole and in chunks:"]
    lines.append(f"{'kind':<16}" + "".join(f"{c:>11}" for c in COLS))
    total: Counter = Counter()
    for kind, c in result["counts"].items():
        total.update(c)
        lines.append(f"{kind:<16}" + "".join(f"{c[k]:>11}" for k in COLS))
    lines.append(f"{'all':<16}" + "".join(f"{total[k]:>11}" for k in COLS))
    for name, outcome, growth in result["bombs"]:
        lines.append(f"bomb {name:<32} {outcome:<10} ru_maxrss growth {growth:7.1f} MB")
    lines.append(
        f"peak child ru_maxrss {result['peak_mb']:.0f} MB; bound {result['bound_mb']:.0f} MB "
        f"(after imports {result['baseline_mb']:.0f} MB + {MEMORY_MARGIN_MB} MB)"
    )
    return lines


def failures(result: dict[str, Any]) -> int:
    total: Counter = Counter()
    for c in result["counts"].values():
        total.update(c)
    bad = total["altered"] + total["crash"] + total["hang"]
    bad += sum(outcome != "refused" for _, outcome, _ in result["bombs"])
    return bad + int(result["peak_mb"] > result["bound_mb"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=3000, help="mutated files in all")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=30.0, help="seconds per file")
    parser.add_argument("--only", help=f"comma-separated kinds among {', '.join(KINDS)}")
    parser.add_argument("--no-bombs", action="store_true", help="skip the size bombs")
    args = parser.parse_args(argv)
    kinds = KINDS if args.only is None else tuple(args.only.split(","))
    unknown = set(kinds) - set(KINDS)
    if unknown:
        parser.error(f"--only: expected kinds among {', '.join(KINDS)}, got {sorted(unknown)}")
    result = run(args.cases, args.seed, args.timeout, bombs=not args.no_bombs, kinds=kinds)
    for line in result["examples"]:
        print(line)
    for line in report(result, args.cases, args.seed):
        print(line)
    return 0 if failures(result) == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
