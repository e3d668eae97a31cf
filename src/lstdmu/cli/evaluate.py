"""``lstdmu evaluate``: run saved policies in a Gymnasium environment on the same seeds."""

from __future__ import annotations

import sys
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from . import app
from ._common import check_output_file, console, describe_os_error, fail, make_env

FIGURE_SUFFIXES = (".png", ".pdf", ".svg")
# how an episode succeeds, where the task says it: reaching the goal ends it (terminated),
# or surviving to the time limit (not terminated)
SUCCESS = {"CartPole": "truncated", "MountainCar": "terminated", "Acrobot": "terminated",
           "Taxi": "terminated"}  # fmt: skip


class Success(StrEnum):
    auto = "auto"
    terminated = "terminated"
    truncated = "truncated"
    none = "none"


def success_rule(env_id: str, success: str) -> str | None:
    """``"terminated"``, ``"truncated"`` or None (no success share) for ``env_id``."""
    if success != "auto":
        return None if success == "none" else success
    base = env_id.rsplit("/", 1)[-1].split("-v")[0]
    return SUCCESS.get(base)


def success_share(ev: Any, rule: str | None) -> float | None:
    import numpy as np

    if rule is None:
        return None
    ok = ev.terminated if rule == "terminated" else ~ev.terminated
    return float(np.mean(ok))

# the 95% bootstrap CI resamples every episode's return 9999 times, in memory: 10,000
# episodes take about 2 GB and half a minute per policy, memory and time grow linearly
MAX_EPISODES = 10_000


class Vectorization(StrEnum):
    sync = "sync"
    async_ = "async"


def _named(spec: str) -> tuple[str, str]:
    """``NAME=PATH`` or ``PATH`` (named by its stem), ``module:function`` (named by the
    function) or ``random``."""
    from ._policies import is_entry_point

    head, sep, tail = spec.partition("=")
    if sep and head and tail and "/" not in head and "\\" not in head:
        return head, tail
    if spec == "random":
        return "random", spec
    if is_entry_point(spec):
        return spec.rpartition(":")[2], spec
    p = Path(spec)
    return (p.stem if p.suffix == ".json" else p.name) or spec, spec


def _unique(pairs: list[tuple[str, str]]) -> list[tuple[str, str]]:
    """Names made unique: the spec itself where two share one."""
    seen: dict[str, int] = {}
    for name, _ in pairs:
        seen[name] = seen.get(name, 0) + 1
    out, used = [], set()
    for name, spec in pairs:
        label = spec if seen[name] > 1 else name
        while label in used:
            label += "'"
        used.add(label)
        out.append((label, spec))
    return out


def _table(title: str, results: dict[str, Any], rule: str | None = None) -> Table:
    table = Table(title=title)
    for col in ("policy", "mean", "std", "95% CI", "min", "max", "mean length"):
        table.add_column(col, justify="left" if col == "policy" else "right")
    table.add_column("% terminated", justify="right")
    table.add_column("% truncated", justify="right")
    if rule is not None:
        table.add_column(f"% success ({rule})", justify="right")
    for name, ev in results.items():
        lo, hi = ev.ci
        share = success_share(ev, rule)
        extra = [] if share is None else [f"{100 * share:.1f}"]
        table.add_row(
            name,
            f"{ev.mean:.4g}",
            f"{ev.std:.4g}",
            f"[{lo:.4g}, {hi:.4g}]",
            f"{ev.min:.4g}",
            f"{ev.max:.4g}",
            f"{ev.mean_length:.1f}",
            f"{100 * ev.share_terminated:.1f}",
            f"{100 * ev.share_truncated:.1f}",
            *extra,
        )
    return table


def _figure(results: dict[str, Any], path: Path, title: str, rule: str | None = None) -> None:
    """Mean return per policy, bars with their 95% bootstrap CI (and the success share
    above each bar where defined), written atomically."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .._atomic import atomic_open

    names = list(results)
    means = np.array([results[k].mean for k in names])
    ci = np.array([results[k].ci for k in names])
    fig = Figure(figsize=(max(4.0, 1.1 * len(names) + 2), 3.6), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    x = np.arange(len(names))
    ax.bar(x, means, color="tab:blue", alpha=0.8)
    ax.errorbar(x, means, yerr=[means - ci[:, 0], ci[:, 1] - means], fmt="none", ecolor="black",
                capsize=5, linewidth=1.2)  # fmt: skip
    if rule is not None:
        for xi, k in zip(x, names, strict=True):
            share = success_share(results[k], rule)
            top = max(ci[xi, 1], means[xi])
            ax.annotate(f"{100 * share:.0f}% success", (xi, top), xytext=(0, 3),
                        textcoords="offset points", ha="center", fontsize=8)  # fmt: skip
    ax.set_xticks(x, names, rotation=20 if len(names) > 4 else 0)
    ax.set_ylabel("mean return (95% CI)")
    ax.set_title(title, fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format=path.suffix[1:], dpi=120)


@app.command("evaluate")
def evaluate_command(
    policy: Annotated[
        str,
        typer.Argument(
            metavar="POLICY",
            help="A saved policy (policy.json, NAME=PATH), module:function (NAME=module:function;"
            " a callable obs -> action, or a factory of a policy) or 'random'.",
        ),
    ],
    env_id: Annotated[
        str, typer.Argument(metavar="ENV", help="A Gymnasium id with a Discrete action space.")
    ],
    episodes: Annotated[
        int,
        typer.Option(
            help=f"Episodes per policy (at most {MAX_EPISODES}: the bootstrap CI holds 9999 "
            "resamples of them in memory, about 2 GB at the maximum)."
        ),
    ] = 100,
    seed: Annotated[
        int, typer.Option(help="Episode i is reset with a seed of (SEED, i): same for all.")
    ] = 0,
    compare: Annotated[
        list[str] | None,
        typer.Option(
            help="Another policy (PATH, NAME=PATH, module:function, NAME=module:function); "
            "repeat for more: one table, one figure, the same seeds."
        ),
    ] = None,
    random: Annotated[
        bool, typer.Option("--random", help="Add a uniform-random baseline.")
    ] = False,
    out: Annotated[
        Path | None, typer.Option(help="Write the results to FILE.json and FILE.csv beside it.")
    ] = None,
    figure: Annotated[
        Path | None, typer.Option(help="A bar plot of mean returns with 95% CIs (.png/.pdf/.svg).")
    ] = None,
    num_envs: Annotated[int, typer.Option(help="Sub-environments of a vector env.")] = 1,
    vectorization: Annotated[
        Vectorization, typer.Option(help="Vector env kind when --num-envs > 1.")
    ] = Vectorization.sync,
    max_steps: Annotated[
        int | None, typer.Option(help="Cut episodes after this many steps (truncated).")
    ] = None,
    gamma: Annotated[
        float, typer.Option(help="Discount of the returns (1: sum of rewards).")
    ] = 1.0,
    success: Annotated[
        Success,
        typer.Option(
            help="What a successful episode is, for a '% success' column: terminated (reached "
            "the goal), truncated (survived to the limit), none; auto: CartPole truncated, "
            "MountainCar, Acrobot and Taxi terminated, others none."
        ),
    ] = Success.auto,
) -> None:
    """Run POLICY (and every --compare) for --episodes episodes of ENV on the same seeds.

    Prints mean, std, a 95% bootstrap CI of the mean return, min, max, the mean
    episode length, the shares of terminated and truncated episodes and, where defined
    (--success), the share of successful ones.
    """
    import gymnasium as gym

    from ..errors import LstdmuError
    from ..interaction.evaluation import check_policy, resolve_policy, save_results
    from ..interaction.evaluation import compare as run_compare
    from ._policies import import_policy, is_entry_point

    # every check before any work: output paths, numbers, environment, policies
    if out is not None:
        check_output_file(out, "--out")
        if out.suffix != ".json":
            fail(f"--out: expected a FILE.json path (the CSV goes beside it), got {out}")
    if figure is not None:
        check_output_file(figure, "--figure")
        if figure.suffix not in FIGURE_SUFFIXES:
            fail(f"--figure: expected a {', '.join(FIGURE_SUFFIXES)} path, got {figure}")
    if episodes < 1:
        fail(f"--episodes: expected a positive number of episodes, got {episodes}")
    if episodes > MAX_EPISODES:
        fail(
            f"--episodes: expected at most {MAX_EPISODES} episodes per policy (the bootstrap "
            f"CI keeps 9999 resamples of them in memory), got {episodes}"
        )
    if seed < 0:
        fail(f"--seed: expected a non-negative integer, got {seed}")
    if num_envs < 1:
        fail(f"--num-envs: expected at least 1 sub-environment, got {num_envs}")
    if max_steps is not None and max_steps < 1:
        fail(f"--max-steps: expected a positive number of steps, got {max_steps}")
    if not 0.0 <= gamma <= 1.0:
        fail(f"--gamma: expected a discount in [0, 1], got {gamma}")
    specs = [_named(policy)] + [_named(s) for s in compare or []]
    if random and all(spec != "random" for _, spec in specs):
        specs.append(("random", "random"))
    specs = _unique(specs)

    env = make_env(env_id, "ENV", num_envs, vectorization.value)
    space = getattr(env, "single_action_space", env.action_space)
    if not isinstance(space, gym.spaces.Discrete):
        env.close()
        fail(f"ENV: expected a Discrete action space, got {space} ({env_id})")
    try:
        policies: dict[str, Any] = {}
        for name, spec in specs:
            try:
                policies[name] = (
                    import_policy(spec) if is_entry_point(spec) else resolve_policy(spec)
                )
                check_policy(policies[name], env, seed)
            except LstdmuError as exc:
                fail(f"{spec}: {exc}" if spec not in str(exc) else exc)
        results = _run(run_compare, policies, env, episodes, seed, gamma, max_steps)
    finally:
        env.close()

    title = f"{env_id}: {episodes} episodes, seed {seed}"
    stdout = Console(width=None if sys.stdout.isatty() else 160, markup=False)
    rule = success_rule(env_id, success.value)
    stdout.print(_table(title, results, rule))
    try:
        if out is not None:
            json_path, csv_path = save_results(results, out)
            stdout.print(f"results -> {json_path}, {csv_path}")
        if figure is not None:
            _figure(results, figure, title, rule)
            stdout.print(f"figure -> {figure}")
    except OSError as exc:  # the table above keeps the numbers
        fail(f"could not write {describe_os_error(exc, out)}")


def _run(run_compare, policies, env, episodes, seed, gamma, max_steps) -> dict[str, Any]:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    from ..errors import LstdmuError

    total = episodes * len(policies)
    columns = ("{task.description}", BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with Progress(
        *columns, console=console, transient=True, disable=not console.is_terminal
    ) as bar:
        task = bar.add_task("episodes", total=total)
        try:
            return run_compare(
                policies, env, episodes, seed, gamma=gamma, max_steps=max_steps,
                progress=lambda k: bar.advance(task, k),
            )  # fmt: skip
        except LstdmuError as exc:
            fail(exc)
