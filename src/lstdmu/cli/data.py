"""``lstdmu collect``, ``lstdmu info`` and ``lstdmu convert``: datasets on the command line."""

from __future__ import annotations

import json
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from . import app

console = Console()
errors = Console(stderr=True)


class Vectorization(StrEnum):
    sync = "sync"
    async_ = "async"


def _fail(exc: Exception, code: int = 1) -> None:
    errors.print(f"[red]error:[/red] {exc}")
    raise typer.Exit(code)


def _policy(spec: str) -> Any:
    if spec == "random":
        return "random"
    from ..serialize import load_policy

    return load_policy(spec)


@app.command()
def collect(
    env_id: Annotated[str, typer.Argument(help="A Gymnasium id with a Discrete action space.")],
    out: Annotated[str, typer.Option(help="Output: .npz, .parquet or minari:DATASET_ID.")],
    policy: Annotated[
        str, typer.Option(help="'random' or the path of a policy saved by save_policy.")
    ] = "random",
    episodes: Annotated[int | None, typer.Option(help="Number of episodes to record.")] = None,
    transitions: Annotated[
        int | None, typer.Option(help="Number of transitions instead (the last episode is cut).")
    ] = None,
    seed: Annotated[int, typer.Option(help="Seeds the resets and the random actions.")] = 0,
    num_envs: Annotated[int, typer.Option(help="Sub-environments of a vector env.")] = 1,
    vectorization: Annotated[
        Vectorization, typer.Option(help="Vector env kind when --num-envs > 1.")
    ] = Vectorization.sync,
) -> None:
    """Record transitions from ENV_ID with a policy and save them to OUT."""
    import gymnasium as gym

    from .. import collect as run
    from .. import io as lio
    from ..errors import LstdmuError

    if episodes is None and transitions is None:
        episodes = 10
    try:
        pol = _policy(policy)
        if num_envs > 1:
            env = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode=vectorization.value)
        else:
            env = gym.make(env_id)
    except gym.error.Error as exc:
        _fail(exc, 2)
    except (LstdmuError, FileNotFoundError) as exc:
        _fail(exc)
    try:
        data = run(env, pol, n_episodes=episodes, n_transitions=transitions, seed=seed)
        lio.save(data, out)
    except (LstdmuError, FileExistsError) as exc:
        _fail(exc)
    finally:
        env.close()
    console.print(f"{data} -> {out}")


def _summary_table(title: str, s: dict[str, Any]) -> Table:
    table = Table(title=title, show_header=False)
    table.add_column("", style="bold")
    table.add_column("")
    lengths = s["episode_lengths"]
    n = s["n_transitions"]
    table.add_row("transitions", str(n))
    table.add_row("episodes", str(s["n_episodes"]))
    table.add_row(
        "episode length", f"min {lengths['min']}, mean {lengths['mean']:.2f}, max {lengths['max']}"
    )
    counts = s["action_counts"]
    table.add_row(
        "actions", ", ".join(f"{a}: {c} ({100 * c / n:.1f}%)" for a, c in enumerate(counts))
    )
    table.add_row("terminated", f"{s['terminated']} transitions")
    table.add_row("truncated", f"{s['truncated']} transitions")
    table.add_row("episodes cut", f"{s['cut']} (ending neither terminated nor truncated)")
    table.add_row("observations", f"shape {tuple(s['obs_shape'])}, {s['obs_dtype']}")
    if "states" in s:
        st = s["states"]
        of = f"{st['of']}{' (largest + 1)' if st['inferred'] else ''}"
        table.add_row(
            "state coverage",
            f"{st['distinct']} distinct states of {of} = {100 * st['distinct'] / st['of']:.1f}%",
        )
    else:
        lo = ", ".join(f"{v:.4g}" for v in s["obs_min"])
        hi = ", ".join(f"{v:.4g}" for v in s["obs_max"])
        table.add_row("obs range", f"min [{lo}]\nmax [{hi}]")
    table.add_row("rewards", f"sum {s['reward_sum']:.6g}" if s["has_rewards"] else "none")
    table.add_row("weights", "yes" if s["has_weights"] else "no")
    return table


@app.command()
def info(
    path: Annotated[str, typer.Argument(help="A .npz, .parquet or minari:DATASET_ID.")],
    n_states: Annotated[
        int | None, typer.Option(help="Size of a finite state space, for the coverage.")
    ] = None,
    chunk_size: Annotated[int, typer.Option(help="Transitions read at a time.")] = 1_000_000,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Summarise a dataset: transitions, episodes, lengths, actions, ends, coverage."""
    from .. import io as lio
    from ..errors import LstdmuError

    try:
        if path.startswith("minari:"):
            source: Any = lio.load(path)
        else:
            source = lio.read_chunks(path, chunk_size)
        summary = lio.summarize(source, n_states=n_states)
    except (LstdmuError, FileNotFoundError) as exc:
        _fail(exc)
    if as_json:
        console.print_json(json.dumps(summary))
    else:
        console.print(_summary_table(path, summary))


@app.command()
def convert(
    source: Annotated[str, typer.Argument(help="Input: .npz, .parquet or minari:DATASET_ID.")],
    target: Annotated[str, typer.Argument(help="Output: .npz, .parquet or minari:DATASET_ID.")],
    chunk_size: Annotated[int, typer.Option(help="Transitions read at a time.")] = 1_000_000,
) -> None:
    """Convert a dataset between formats (Parquet output is streamed chunk by chunk)."""
    from .. import io as lio
    from ..errors import LstdmuError

    try:
        if source.startswith("minari:"):
            data: Any = lio.load(source)
        elif Path(target).suffix.lower() in (".parquet", ".pq"):
            data = lio.read_chunks(source, chunk_size)
        else:
            data = lio.load(source)
        lio.save(data, target)
    except (LstdmuError, FileNotFoundError, FileExistsError) as exc:
        _fail(exc)
    console.print(f"{source} -> {target}")
