"""A newcomer's three cases, run as a new user would: the CLI only, the advice taken as given.

``python -m benchmarks.newcomer [--cases cartpole,taxi,acrobot] [--seed 0]
[--eval-episodes 100] [--eval-seed 1000] [--out out/newcomer] [--quick]``

Per case: the expert's episodes and random-action episodes are written to files (by
``lstdmu collect``, or logged by hand as numpy arrays), then

1. ``lstdmu learn`` with its defaults (plus what a first try needs: ``--env``, and the
   features its own error message names for vector observations);
2. ``lstdmu learn`` again with every ``try --OPTION VALUE`` of the warnings the first
   run printed, taken as given (:func:`advice`); no advice: no second run;
3. ``lstdmu evaluate`` of both policies, the expert and a random policy on the same
   ``--eval-episodes`` episode seeds.

The table gives, per run, the wall-clock time of ``learn`` (the whole command, Python's
start included), the mean return with its 95% bootstrap CI, the share of successful
episodes (CartPole: to the 500-step limit; Taxi: a delivery; Acrobot: the line
reached) and the advice printed. The cases:

- ``cartpole``: CartPole-v1, the PD expert of :mod:`benchmarks.quality.control` (10
  episodes, ``lstdmu collect --policy module:function``), 300 random episodes;
- ``taxi``: Taxi-v4, a shortest-path expert on the known map (:func:`taxi_expert`, 50
  episodes), 100 random episodes (20,000 transitions);
- ``acrobot``: Acrobot-v1, the energy-pumping expert logged by hand as numpy arrays
  (``obs``, ``action``, ``next_obs``, ``terminated``, ``truncated``: 10 episodes) beside
  10 random episodes; the same data also written as a local Minari dataset
  (:func:`lstdmu.io.to_minari`) and learnt from ``minari:ID`` with the defaults (the
  same policy is expected: the table says whether it is).
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks._common import ctrl_c_reaches_the_child

CASES = ("cartpole", "taxi", "acrobot")
ADVICE = re.compile(r"try ((?:--[a-z][a-z-]*(?: [^\s,;()]+)?(?: |$|(?=[,;()])))+)")


# ------------------------------------------------------------------ the Taxi expert
@functools.cache
def _taxi_actions() -> np.ndarray:
    """The first action of a shortest path to a delivery, for each of Taxi-v4's 500 states
    (breadth-first search backwards from the delivering transitions of the known map,
    ``env.unwrapped.P``; ties go to the lowest action). Delivered states (none left to
    deliver) get action 0."""
    import gymnasium as gym

    env = gym.make("Taxi-v4")
    table = env.unwrapped.P
    env.close()
    n = len(table)
    parents: list[list[tuple[int, int]]] = [[] for _ in range(n)]
    dist = np.full(n, np.iinfo(np.int64).max, dtype=np.int64)
    queue: deque[int] = deque()
    for s in range(n):
        for a, outcomes in table[s].items():
            ((_, s2, _, terminated),) = outcomes  # deterministic
            if terminated:
                dist[s] = 1
            elif s2 != s:
                parents[s2].append((s, a))
        if dist[s] == 1:
            queue.append(s)
    while queue:
        s2 = queue.popleft()
        for s, _ in parents[s2]:
            if dist[s] > dist[s2] + 1:
                dist[s] = dist[s2] + 1
                queue.append(s)
    best = np.zeros(n, dtype=np.int64)
    for s in range(n):
        options = []
        for a, ((_, s2, _, terminated),) in sorted(table[s].items()):
            steps = 1 if terminated else (dist[s2] + 1 if s2 != s else np.inf)
            options.append((steps, a))
        best[s] = min(options)[1]
    return best


def taxi_expert(obs: Any) -> Any:
    """Taxi-v4's shortest-path expert: one state -> one action, a batch -> ``(n,)``."""
    states = np.asarray(obs, dtype=np.int64)
    actions = _taxi_actions()[states]
    return int(actions) if actions.ndim == 0 else actions


# ------------------------------------------------------------------ running the CLI
def lstdmu_cli(*args: str, budget: float | None = None) -> subprocess.CompletedProcess:
    """``lstdmu ARGS`` as a new process (this interpreter), its output captured; past
    ``budget`` seconds it is interrupted as Ctrl-C would (return code 130)."""
    env = {**os.environ, "COLUMNS": "200"}
    with subprocess.Popen([sys.executable, "-m", "lstdmu.cli", *args], stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True, env=env,
                          preexec_fn=ctrl_c_reaches_the_child) as proc:  # fmt: skip
        try:
            out, err = proc.communicate(timeout=budget)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def _checked(proc: subprocess.CompletedProcess, what: str) -> subprocess.CompletedProcess:
    if proc.returncode != 0:
        raise RuntimeError(f"{what} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return proc


def advice(text: str) -> list[str]:
    """The options the warnings in ``text`` advise, as arguments (``try --gamma 0.99``
    -> ``["--gamma", "0.99"]``), in order; a later advice for an option replaces an
    earlier one."""
    joined = " ".join(text.split())  # rich wraps long warnings
    chosen: dict[str, list[str]] = {}
    for match in ADVICE.finditer(joined):
        for opt in re.finditer(r"(--[a-z][a-z-]*)(?: ([^\s,;()-][^\s,;()]*))?", match.group(1)):
            chosen[opt.group(1)] = [opt.group(1)] + ([opt.group(2)] if opt.group(2) else [])
    return [part for parts in chosen.values() for part in parts]


def with_advice(args: list[str], advised: list[str]) -> list[str]:
    """``args`` with every advised option set (replaced where given)."""
    out = list(args)
    i = 0
    while i < len(advised):
        opt = advised[i]
        value = advised[i + 1 : i + 2] if i + 1 < len(advised) and not advised[
            i + 1].startswith("--") else []  # fmt: skip
        if opt in out:
            j = out.index(opt)
            takes = j + 1 < len(out) and not out[j + 1].startswith("--")
            del out[j : j + 1 + takes]
        out += [opt, *value]
        i += 1 + len(value)
    return out


def _warnings(stderr: str) -> list[str]:
    """The warning paragraphs of ``lstdmu learn``'s stderr."""
    found, current = [], None
    for line in stderr.splitlines():
        if line.startswith("warning:"):
            current = [line.removeprefix("warning:").strip()]
            found.append(current)
        elif current is not None and line.startswith(" "):
            current.append(line.strip())
        else:
            current = None
    return [" ".join(w) for w in found]


# ------------------------------------------------------------------ the cases
@dataclass
class Case:
    name: str
    env_id: str
    expert: str  # module:function, for lstdmu evaluate
    learn_args: list[str]  # the files, --env and what a first try needs
    minari: str | None = None  # the same expert data as minari:ID
    notes: list[str] = field(default_factory=list)


def _collect(out: Path, env_id: str, policy: str, episodes: int, seed: int) -> None:
    if not out.exists():
        _checked(lstdmu_cli("collect", env_id, "--policy", policy, "--episodes", str(episodes),
                            "--seed", str(seed), "--out", str(out)), f"collect {out}")  # fmt: skip


def make_cartpole(folder: Path, seed: int, quick: bool) -> Case:
    expert, random = folder / "expert.npz", folder / "random.npz"
    _collect(expert, "CartPole-v1", "benchmarks.quality.control:cartpole_expert", 10, seed)
    _collect(random, "CartPole-v1", "random", 30 if quick else 300, seed + 1)
    return Case("cartpole", "CartPole-v1", "benchmarks.quality.control:cartpole_expert",
                [str(expert), "--other", str(random), "--env", "CartPole-v1",
                 "--features", "rbf:4"])  # fmt: skip


def make_taxi(folder: Path, seed: int, quick: bool) -> Case:
    expert, random = folder / "expert.npz", folder / "random.npz"
    _collect(expert, "Taxi-v4", "benchmarks.newcomer:taxi_expert", 10 if quick else 50, seed)
    _collect(random, "Taxi-v4", "random", 10 if quick else 100, seed + 1)
    return Case("taxi", "Taxi-v4", "benchmarks.newcomer:taxi_expert",
                [str(expert), "--other", str(random), "--env", "Taxi-v4"])  # fmt: skip


def log_by_hand(env_id: str, policy: Any, episodes: int, seed: int) -> dict[str, np.ndarray]:
    """Episodes logged as a user would: Gymnasium's step loop into numpy arrays."""
    import gymnasium as gym

    env = gym.make(env_id)
    rng = np.random.default_rng(seed)
    log: dict[str, list] = {k: [] for k in ("obs", "action", "next_obs", "terminated",
                                            "truncated")}  # fmt: skip
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        done = False
        while not done:
            action = int(rng.integers(env.action_space.n)) if policy is None else policy(obs)
            next_obs, _, terminated, truncated, _ = env.step(action)
            for k, v in zip(log, (obs, action, next_obs, terminated, truncated), strict=True):
                log[k].append(v)
            obs, done = next_obs, terminated or truncated
    env.close()
    return {k: np.asarray(v) for k, v in log.items()}


def make_acrobot(folder: Path, seed: int, quick: bool) -> Case:
    from benchmarks.quality.control import acrobot_expert

    def expert(obs: np.ndarray) -> int:
        return int(acrobot_expert(obs)[0])

    paths = {"expert": folder / "expert.npz", "random": folder / "random.npz"}
    arrays = {}
    for name, policy, n, s in (("expert", expert, 10, seed), ("random", None, 2 if quick else 10,
                                                                seed + 1000)):  # fmt: skip
        if not paths[name].exists():
            arrays[name] = log_by_hand("Acrobot-v1", policy, n, s)
            np.savez(paths[name], **arrays[name])
    dataset_id = f"newcomer/acrobot-expert-s{seed}{'q' if quick else ''}-v0"
    os.environ.setdefault("MINARI_DATASETS_PATH", str((folder / "minari").resolve()))
    from minari.storage.datasets_root_dir import get_dataset_path

    if not get_dataset_path(dataset_id).exists():
        from lstdmu import io as lio

        lio.to_minari(lio.load(paths["expert"]), dataset_id, env="Acrobot-v1")
    return Case("acrobot", "Acrobot-v1", "benchmarks.quality.control:acrobot_expert",
                [str(paths["expert"]), "--other", str(paths["random"]), "--env", "Acrobot-v1",
                 "--features", "rbf:3"], minari=f"minari:{dataset_id}")  # fmt: skip


MAKERS = {"cartpole": make_cartpole, "taxi": make_taxi, "acrobot": make_acrobot}


# ------------------------------------------------------------------ one case
@dataclass
class Run:
    case: str
    label: str
    args: list[str]
    seconds: float
    cpu_seconds: float  # user + system of the learn process: the wall time under a shared load
    advice: list[str]
    warnings: list[str]
    summary: dict[str, Any]
    policy_sha256: str
    finished: bool = True


def _children_cpu() -> float:
    import resource

    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def learn(case: Case, label: str, args: list[str], folder: Path, quick: bool,
          budget: float | None) -> Run:  # fmt: skip
    """One ``lstdmu learn`` run, in ``folder/label``; stopped (Ctrl-C) past ``budget``
    seconds, when ``Run.finished`` is False and there is no policy."""
    out = folder / label
    # --max-iter is abbeel-ng's: an advised --algorithm (scirl) refuses it
    loop = "--algorithm" not in args or args[args.index("--algorithm") + 1] == "abbeel-ng"
    extra = ["--max-iter", "2"] if quick and loop and "--max-iter" not in args else []
    start, cpu = time.perf_counter(), _children_cpu()
    proc = lstdmu_cli("learn", *args, *extra, "--out", str(out), "--fresh", "--no-progress",
                      budget=budget)  # fmt: skip
    seconds, cpu = time.perf_counter() - start, _children_cpu() - cpu
    finished = proc.returncode == 0
    if not finished and proc.returncode != 130:
        _checked(proc, f"learn {label}")
    warnings = _warnings(proc.stderr)
    summary = json.loads((out / "summary.json").read_text()) if finished else {}
    if not finished:
        done = json.loads((out / "checkpoint.json").read_text()) if (
            out / "checkpoint.json").exists() else {}  # fmt: skip
        summary["iterations"] = done.get("iterations", [])
    policy = out / "policy.json"
    sha = hashlib.sha256(policy.read_bytes()).hexdigest() if finished else ""
    return Run(case.name, label, args, seconds, cpu, advice(" ".join(warnings)), warnings, summary,
               sha, finished)  # fmt: skip


def run_case(case: Case, folder: Path, opts: argparse.Namespace, runs: list[Run]) -> dict:
    """The learn runs of ``case`` (appended to ``runs``) and the evaluation's scores."""
    quick, budget = opts.quick, opts.budget
    default = learn(case, "default", case.learn_args, folder, quick, budget)
    runs.append(default)
    if default.advice:
        args = with_advice(case.learn_args, default.advice)
        runs.append(learn(case, "advised", args, folder, quick, budget))
    if case.minari is not None:
        files = [case.minari, *case.learn_args[1:]]
        via = learn(case, "minari", files, folder, quick, budget)
        runs.append(via)
        same = "the same policy" if via.policy_sha256 == default.policy_sha256 else "ANOTHER policy"
        case.notes.append(f"learn {case.minari} (defaults): {same} as from the .npz")
    policies = {r.label: folder / r.label / "policy.json" for r in runs
                if r.finished and r.label != "minari"}  # fmt: skip
    results_path = folder / "evaluation.json"
    specs = [f"{k}={v}" for k, v in policies.items()] + [f"expert={case.expert}"]
    args = [specs[0], case.env_id, *sum((["--compare", s] for s in specs[1:]), []), "--random",
            "--episodes", str(opts.eval_episodes), "--seed", str(opts.eval_seed), "--out",
            str(results_path)]  # fmt: skip
    _checked(lstdmu_cli("evaluate", *args), f"evaluate {case.name}")
    from lstdmu.cli.evaluate import success_rule, success_share
    from lstdmu.interaction.evaluation import load_results

    results = load_results(results_path)
    rule = success_rule(case.env_id, "auto")
    return {name: {"mean": ev.mean, "ci": ev.ci, "success": success_share(ev, rule)}
            for name, ev in results.items()}  # fmt: skip


# ------------------------------------------------------------------ the command
def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.newcomer",
                                     description=__doc__.splitlines()[0])  # fmt: skip
    parser.add_argument("--cases", default=",".join(CASES),
                        help=f"comma-separated, of {', '.join(CASES)}")  # fmt: skip
    parser.add_argument("--seed", type=int, default=0, help="seeds the data")
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--eval-seed", type=int, default=1000, help="lstdmu evaluate --seed")
    parser.add_argument("--out", type=Path, default=Path("out/newcomer"))
    parser.add_argument(
        "--budget",
        type=float,
        default=900.0,
        help="seconds of one learn run before it is interrupted (Ctrl-C)",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="small data and 2 iterations: checks the script, not the numbers",
    )
    args = parser.parse_args(argv)
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    unknown = [c for c in cases if c not in CASES]
    if unknown or not cases:
        parser.error(f"--cases: expected some of {', '.join(CASES)}, got {args.cases!r}")
    if args.eval_episodes < 1:
        parser.error(f"--eval-episodes: expected an integer >= 1, got {args.eval_episodes}")
    if args.seed < 0 or args.eval_seed < 0:
        parser.error("--seed, --eval-seed: expected integers >= 0")
    args.cases = cases
    return args


def _fmt_args(run: Run, default: Run | None) -> str:
    if run.label == "advised" and default is not None:
        return shlex.join(default.advice)
    return run.args[0] if run.label == "minari" else "(defaults)"


def main(argv: list[str] | None = None) -> None:
    from rich.console import Console
    from rich.table import Table

    args = parse_args(argv)
    table = Table(title=f"newcomer's cases: data seed {args.seed}, {args.eval_episodes} "
                  f"evaluation episodes, lstdmu evaluate --seed {args.eval_seed}")  # fmt: skip
    for col in ("case", "run", "options", "learn s", "CPU s", "mean return", "95% CI", "success %",
                "advice printed"):  # fmt: skip
        table.add_column(col, overflow="fold")
    notes = []
    record: dict[str, Any] = {"args": {k: str(v) for k, v in vars(args).items()}, "cases": {}}
    for name in args.cases:
        folder = args.out / name
        folder.mkdir(parents=True, exist_ok=True)
        case = MAKERS[name](folder, args.seed, args.quick)
        runs: list[Run] = []
        scores = run_case(case, folder, args, runs)
        by_label = {r.label: r for r in runs}
        rows = {**{r.label: None for r in runs if r.label != "minari"}, **scores}
        for label, score in rows.items():
            run = by_label.get(label)
            if score is None:  # stopped past --budget
                done = max(len(run.summary["iterations"]) - 1, 0)
                table.add_row(name, label, _fmt_args(run, by_label.get("default")),
                              f"> {run.seconds:.0f}", f"{run.cpu_seconds:.0f}",
                              f"stopped: {done} iterations", "", "",
                              shlex.join(run.advice) if label == "default" else "")  # fmt: skip
                continue
            lo, hi = score["ci"]
            share = "" if score["success"] is None else f"{100 * score['success']:.0f}"
            table.add_row(
                name, label, "" if run is None else _fmt_args(run, by_label.get("default")),
                "" if run is None else f"{run.seconds:.0f}",
                "" if run is None else f"{run.cpu_seconds:.0f}", f"{score['mean']:.1f}",
                f"[{lo:.1f}, {hi:.1f}]", share,
                "" if run is None or run.label != "default" else shlex.join(run.advice) or "none",
            )  # fmt: skip
        notes += [f"{name}: {n}" for n in case.notes]
        notes += [f"{name} {r.label}: warning: {w}" for r in runs for w in r.warnings]
        record["cases"][name] = {
            "scores": scores,
            "runs": [
                {
                    "label": r.label,
                    "args": r.args,
                    "seconds": r.seconds,
                    "cpu_seconds": r.cpu_seconds,
                    "advice": r.advice,
                    "warnings": r.warnings,
                    "iterations": len(r.summary.get("iterations", [])),
                    "finished": r.finished,
                    "converged": r.summary.get("converged"),
                    "chosen_iteration": r.summary.get("chosen_iteration"),
                }
                for r in runs
            ],  # fmt: skip
            "notes": case.notes,
        }
        (args.out / "newcomer.json").write_text(json.dumps(record, indent=2, default=str) + "\n")
    console = Console(width=200)
    console.print(table)
    for n in notes:
        console.print(n, highlight=False, markup=False)


if __name__ == "__main__":
    main()
